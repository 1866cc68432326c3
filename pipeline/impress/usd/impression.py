"""Access to the project's codeless applied API schemas (schemas/): ImpressionAPI and CaptureAPI.

ImpressionAPI records how a synthesised motion was made (impression names and weights, the inputs'
asset paths, the selected frame ranges, fundamental frequencies in and out, cycles, harmonics kept,
samples clamped, periodicity); CaptureAPI records the capture device, sensor count and calibration
residuals. Both are applied to a prim (a capture layer's SkelAnimation) with `prim.ApplyAPI`, and
their attributes are authored with the types the schema declares, so `Usd.SchemaRegistry` and any
USD tool see them as ordinary schema properties.

    apply_impression(anim_prim, names=["sad"], weights=[0.5], standard="normal.bvh", ...)
    read_impression(anim_prim) -> {"names": ["sad"], "weights": [0.5], ...}
    apply_capture(anim_prim, device="MotionStar Wireless", sensor_count=16, residuals=[...])
    write_blend_layer(motion, info, "out.usdc")   # capture layer + ImpressionAPI on its SkelAnimation

Keys are the attribute names without their namespace, in snake_case. Fields left out are not authored.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

import impress  # noqa: F401  (registers the schemas)
from impress._schemas import require_schema
from impress.errors import InputError

IMPRESSION_API = "ImpressionAPI"
CAPTURE_API = "CaptureAPI"

# python key -> attribute name, per schema (the order is the order of read_* dicts).
IMPRESSION_FIELDS: dict[str, str] = {
    "names": "impression:names",
    "weights": "impression:weights",
    "standard": "impression:standard",
    "comparisons": "impression:comparisons",
    "standard_range": "impression:standardRange",
    "comparison_ranges": "impression:comparisonRanges",
    "standard_frequency": "impression:standardFrequency",
    "comparison_frequencies": "impression:comparisonFrequencies",
    "frequency": "impression:frequency",
    "cycles": "impression:cycles",
    "output_cycles": "impression:outputCycles",
    "harmonics": "impression:harmonics",
    "clamped_samples": "impression:clampedSamples",
    "periodicity": "impression:periodicity",
}
CAPTURE_FIELDS: dict[str, str] = {
    "device": "capture:device",
    "sensor_count": "capture:sensorCount",
    "residuals": "capture:calibrationResiduals",
    "residual_joints": "capture:calibrationJoints",
    "take": "capture:take",
}


def _schema_types(api: str) -> dict[str, Any]:
    """Attribute name -> Sdf.ValueTypeName as the registered schema declares it.

    USD builds its schema registry once, on first use: `import impress` (which registers
    schemas/plugInfo.json) must come before any stage is opened, or the registry never learns these."""
    from pxr import Usd

    prim_def = Usd.SchemaRegistry().FindAppliedAPIPrimDefinition(api)
    if prim_def is None:
        require_schema(api)  # raises the one-line InputError saying why, and what to do
    out = {}
    for name in prim_def.GetPropertyNames():
        spec = prim_def.GetSchemaAttributeSpec(name)
        if spec is not None:
            out[name] = spec.typeName
    return out


def _to_usd(value: Any, type_name: Any) -> Any:
    """A plain Python/numpy value as the Vt/Gf value of an attribute of `type_name`."""
    from pxr import Gf, Sdf, Vt

    t = str(type_name)
    if t == "asset":
        return Sdf.AssetPath(os.fspath(value))
    if t == "asset[]":
        return Sdf.AssetPathArray([Sdf.AssetPath(os.fspath(v)) for v in value])
    if t == "string":
        return str(value)
    if t == "string[]":
        return Vt.StringArray([str(v) for v in value])
    if t == "int":
        return int(value)
    if t == "double":
        return float(value)
    if t == "double[]":
        return Vt.DoubleArray([float(v) for v in np.asarray(value, dtype=np.float64).reshape(-1)])
    if t == "int2":
        a, b = (int(v) for v in value)
        return Gf.Vec2i(a, b)
    if t == "int2[]":
        pairs = np.asarray(value, dtype=np.int64).reshape(-1, 2)
        return Vt.Vec2iArray([Gf.Vec2i(int(a), int(b)) for a, b in pairs])
    raise TypeError(f"no conversion for USD type {t}")


def _from_usd(value: Any, type_name: Any) -> Any:
    """The Vt/Gf value of an attribute as plain Python (lists, ints, floats, strings)."""
    t = str(type_name)
    if value is None:
        return None
    if t == "asset":
        return value.path
    if t == "asset[]":
        return [v.path for v in value]
    if t in ("string[]", "double[]"):
        return list(value)
    if t == "int2":
        return [int(value[0]), int(value[1])]
    if t == "int2[]":
        return [[int(v[0]), int(v[1])] for v in value]
    return value


def _apply(prim: Any, api: str, fields: Mapping[str, str], values: Mapping[str, Any]) -> None:
    unknown = sorted(set(values) - set(fields))
    if unknown:
        raise TypeError(f"{api} has no field {', '.join(unknown)} (known: {', '.join(fields)})")
    types = _schema_types(api)  # first: it explains a registry that does not know the schema
    if not prim.ApplyAPI(api):
        raise RuntimeError(f"cannot apply {api} to {prim.GetPath()}")
    for key, value in values.items():
        if value is None:
            continue
        name = fields[key]
        attr = prim.GetAttribute(name)
        if not attr:
            attr = prim.CreateAttribute(name, types[name])
        attr.Set(_to_usd(value, types[name]))


def _read(prim: Any, api: str, fields: Mapping[str, str]) -> dict[str, Any]:
    types = _schema_types(api)
    if not prim.HasAPI(api):
        raise InputError(f"prim {prim.GetPath()} has no {api} applied")
    out = {}
    for key, name in fields.items():
        attr = prim.GetAttribute(name)
        if attr and attr.HasAuthoredValue():
            out[key] = _from_usd(attr.Get(), types[name])
    return out


def apply_impression(prim: Any, **fields: Any) -> None:
    """Apply ImpressionAPI to `prim` and author the given fields (keys of IMPRESSION_FIELDS):
    names [str], weights [float], standard path, comparisons [path], standard_range (start, end),
    comparison_ranges [(start, end)], standard_frequency Hz, comparison_frequencies [Hz], frequency Hz,
    cycles int, output_cycles float, harmonics int, clamped_samples int, periodicity [deg RMS]."""
    _apply(prim, IMPRESSION_API, IMPRESSION_FIELDS, fields)


def read_impression(prim: Any) -> dict[str, Any]:
    """The authored ImpressionAPI fields of `prim` as plain Python values (InputError if not applied)."""
    return _read(prim, IMPRESSION_API, IMPRESSION_FIELDS)


def apply_capture(
    prim: Any,
    *,
    device: str | None = None,
    sensor_count: int | None = None,
    residuals: Sequence[float] | np.ndarray | None = None,
    residual_joints: Sequence[str] | None = None,
    take: str | os.PathLike | None = None,
) -> None:
    """Apply CaptureAPI to `prim`: the capture device, its sensor count, the calibration residual of
    each solved joint centre (metres RMS) with the joint names they belong to, and the take folder."""
    _apply(
        prim,
        CAPTURE_API,
        CAPTURE_FIELDS,
        {"device": device, "sensor_count": sensor_count, "residuals": residuals,
         "residual_joints": residual_joints, "take": take},
    )


def read_capture(prim: Any) -> dict[str, Any]:
    """The authored CaptureAPI fields of `prim` as plain Python values (InputError if not applied)."""
    return _read(prim, CAPTURE_API, CAPTURE_FIELDS)


def impression_fields(info: Mapping[str, Any]) -> dict[str, Any]:
    """The ImpressionAPI fields out of a blend's info dict (impress.spectral BlendResult.info)."""
    return {k: info[k] for k in IMPRESSION_FIELDS if k in info and info[k] is not None}


def write_blend_layer(
    motion: Any, info: Mapping[str, Any], path: str | os.PathLike, name: str | None = None, contacts: Any = None
) -> Path:
    """Write a blend's output as a capture layer (impress.usd.skel) whose SkelAnimation carries
    ImpressionAPI filled from `info` and, given the blend's `contacts` (impress.spectral.feet), ContactsAPI
    (what was done with them: info's 'feet', or 'capture' for a variant that is a recording), written in
    the layer's one save. Atomic: nothing is left under `path` on failure."""
    from impress.usd import skel
    from impress.usd.contacts import author_contacts

    fields = impression_fields(info)

    def annotate(stage: Any, skel_prim: Any, anim_prim: Any) -> None:
        apply_impression(anim_prim, **fields)
        if contacts is not None:
            author_contacts(stage, anim_prim, contacts, str(info.get("feet") or "capture"))

    return skel.write_capture_layer(motion, path, name=name, annotate=annotate)

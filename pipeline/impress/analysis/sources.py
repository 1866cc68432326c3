"""Rows of features from what a user points at: a BVH file, a USD capture or impression layer, an asset
root (one row per variant of its "impression" variant set, read from the composed stage), or a library
folder (its asset root's variants, plus the original captures it was made from).

A row is a dict: identity columns (ROW_META: input, variant, kind, impressions, weights, frames, fps,
duration_s, fundamental_hz_recorded), one `weight:<impression>` column per impression it carries, then
the features of impress.analysis.features in their order.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import impress.batch.manifest as manifest
from impress.analysis.features import features_of
from impress.errors import InputError
from impress.motion import Motion

ROW_META = ("input", "variant", "kind", "impressions", "weights", "frames", "fps", "duration_s",
            "fundamental_hz_recorded")
STANDARD = "standard"


def make_row(
    motion: Motion,
    *,
    input: str,
    variant: str = "",
    kind: str | None = None,
    impressions: Iterable[str] = (),
    weights: Iterable[float] = (),
    recorded_hz: float | None = None,
    contacts: Any = None,
) -> dict[str, Any]:
    """One table row: identity columns, weight:<impression> columns, then features_of(motion) (with the
    foot contacts its layer records, when given; else detected on it)."""
    names = [str(n) for n in impressions]
    ws = [float(w) for w in weights]
    if len(names) != len(ws):
        raise InputError(f"{len(names)} impression names but {len(ws)} weights", input, variant or None)
    if kind is None:
        kind = _kind(variant, names, ws)
    rec = float(recorded_hz) if recorded_hz is not None else math.nan
    row: dict[str, Any] = {
        "input": input,
        "variant": variant,
        "kind": kind,
        "impressions": names,
        "weights": ws,
        "frames": motion.num_frames,
        "fps": motion.fps,
        "duration_s": motion.duration,
        "fundamental_hz_recorded": rec,
    }
    for n, w in zip(names, ws, strict=True):
        row[f"weight:{n}"] = w
    row.update(features_of(motion, fundamental_hz=rec if math.isfinite(rec) else None, contacts=contacts))
    return row


def _kind(variant: str, names: list[str], weights: list[float]) -> str:
    if variant == STANDARD:
        return "standard"
    if not names:
        return "motion"
    if all(w == 0 for w in weights):
        return "standard"
    return "impression" if len(names) == 1 else "mix"


def analyze_paths(paths: Iterable[str | os.PathLike], units: str = "cm") -> list[dict[str, Any]]:
    """Feature rows for every input: one per BVH or capture/impression layer, one per variant of an
    asset root, and for a library folder (holding library.json) one per variant plus one per original
    capture (kind "original"). `units` is the length unit of BVH files."""
    rows: list[dict[str, Any]] = []
    for p in paths:
        rows.extend(analyze_path(p, units=units))
    return rows


def analyze_path(path: str | os.PathLike, units: str = "cm") -> list[dict[str, Any]]:
    """Feature rows of one input (see analyze_paths)."""
    path = Path(path)
    if path.is_dir():
        if manifest.is_library(path):
            return analyze_library(path)
        raise InputError(f"is a folder without {manifest.FILE} (give a .bvh, a USD layer or a library folder)", path)
    if not path.exists():
        raise InputError("no such file", path)
    suffix = path.suffix.lower()
    if suffix == ".bvh":
        from impress.usd.load import load_motion

        return [make_row(load_motion(path, units=units), input=str(path))]
    from impress.usd.skel import is_usd_path

    if not is_usd_path(path):
        raise InputError(f"unknown input type {suffix or '(no suffix)'} (expected .bvh, .usd, .usda, .usdc)", path)
    from impress.usd import skel

    stage = skel.open_stage(path)
    if _variant_prim(stage) is not None:
        return analyze_asset_root(path, stage=stage)
    motion = skel.read_capture_layer(stage)
    info = _impression_info(stage)
    return [_row_from_info(motion, str(path), "", info, _contacts(stage, motion))]


# ---- asset roots and libraries --------------------------------------------------------------------------
def analyze_asset_root(
    root: str | os.PathLike, stage: Any = None, library: manifest.Library | None = None
) -> list[dict[str, Any]]:
    """One row per variant of the root's "impression" variant set: each variant is selected in the
    session layer and its composed SkelAnimation read. Impression names and weights come from the
    library's variant records when given (else from library.json beside the root, else from the
    variant's ImpressionAPI)."""
    from impress.usd import skel
    from impress.usd.variants import list_variants, select_variant

    root = Path(root)
    stage = stage if stage is not None else skel.open_stage(root)
    if library is None and manifest.is_library(root.parent):
        library = manifest.read_library(root.parent)
    records = {v.name: v.info for v in library.variants} if library is not None else {}
    rows = []
    for name in list_variants(stage):
        select_variant(stage, name)
        motion = skel.read_capture_layer(stage)
        info = _impression_info(stage)
        rec = records.get(name)
        if rec is not None:
            info = {
                **info,
                "names": rec.get("impressions", info.get("names", [])),
                "weights": rec.get("weights", info.get("weights", [])),
                "kind": rec.get("kind"),
                "frequency": info.get("frequency", rec.get("fundamental_hz")),
            }
        rows.append(_row_from_info(motion, str(root), name, info, _contacts(stage, motion)))
    return rows


def analyze_library(library_dir: str | os.PathLike, originals: bool = True) -> list[dict[str, Any]]:
    """Rows for a library folder (LIBRARY_DIR/library.json, impress.batch.manifest): every variant of
    its asset root and, when `originals`, each input capture it was made from (kind "original", weight 1
    for an impression's capture, none for the standard's) so plots can mark where the originals lie."""
    from impress.usd.load import load_motion

    library_dir = Path(library_dir)
    lib = manifest.read_library(library_dir)
    rows = analyze_asset_root(lib.root_path, library=lib)
    if originals:
        units = lib.units
        for imp, entry in lib.inputs.items():
            src = _resolve_input(library_dir, lib.doc, entry.get("path") if isinstance(entry, Mapping) else entry)
            if src is None:
                continue
            names, ws = ([], []) if imp == STANDARD else ([imp], [1.0])
            rows.append(make_row(load_motion(src, units=units), input=str(src), variant=f"original:{imp}",
                                 kind="original", impressions=names, weights=ws))
    # The library's own files are named relative to it, so a library's table does not depend on where it
    # was built (a LocalCluster run and a farm run give the same bytes) and survives a move.
    here = library_dir.resolve()
    for row in rows:
        path = Path(str(row.get("input", ""))).resolve()
        if here == path or here in path.parents:
            row["input"] = path.relative_to(here).as_posix()
    return rows


def _resolve_input(library_dir: Path, lib: Mapping[str, Any], rel: Any) -> Path | None:
    """An input capture's path as library.json records it: absolute, or relative to the library folder,
    the spec's folder or the working directory; None when none of those holds it."""
    if not rel:
        return None
    p = Path(str(rel))
    cands = [p] if p.is_absolute() else [library_dir / p]
    if lib.get("spec") and not p.is_absolute():
        spec = Path(str(lib["spec"]))
        cands.append((spec if spec.is_absolute() else library_dir / spec).parent / p)
        cands.append(spec.parent / p)
    cands.append(p)
    return next((c for c in cands if c.is_file()), None)


def _variant_prim(stage: Any) -> Any:
    from impress.usd.variants import VARIANT_SET

    prim = stage.GetDefaultPrim()
    cands = [prim] if prim else []
    cands += list(stage.GetPseudoRoot().GetChildren())
    for p in cands:
        if p and p.GetVariantSets().HasVariantSet(VARIANT_SET):
            return p
    return None


def _impression_info(stage: Any) -> dict[str, Any]:
    """ImpressionAPI fields of the composed SkelAnimation bound to the stage's Skeleton ({} if none)."""
    from pxr import UsdSkel

    from impress.usd import skel
    from impress.usd.impression import IMPRESSION_API, read_impression

    sk = skel.find_skeleton(stage)
    anim = UsdSkel.BindingAPI(sk.GetPrim()).GetInheritedAnimationSource()
    if not anim or not anim.HasAPI(IMPRESSION_API):
        return {}
    return read_impression(anim)


def _contacts(stage: Any, motion: Motion) -> Any:
    """The foot contacts the stage's SkelAnimation records (ContactsAPI), None where it has none."""
    from impress.usd.contacts import stage_contacts

    return stage_contacts(stage, motion.num_frames)


def _row_from_info(motion: Motion, input: str, variant: str, info: Mapping[str, Any], contacts: Any = None
                   ) -> dict[str, Any]:
    freq = info.get("frequency")
    kind = info.get("kind")
    if kind is None and info and not info.get("names"):
        kind = "standard"  # a blend's output that carries no impression: the standard's resynthesis
    return make_row(
        motion,
        input=input,
        variant=variant,
        kind=kind,
        impressions=info.get("names") or [],
        weights=info.get("weights") or [],
        recorded_hz=float(freq) if freq is not None else None,
        contacts=contacts,
    )

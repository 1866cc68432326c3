"""Ingest and inspect: any motion source (BVH file, USD capture layer, take folder) to a Motion, and a
Motion to a USD capture layer. USD is a first-class input: every stage that takes a motion takes either.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from impress.errors import InputError
from impress.motion import Motion
from impress.usd.load import load_motion

PERSON_HEIGHT_M = (0.5, 3.0)  # outside this, a BVH's unit is almost surely wrong for a human performer


class ImplausibleHeight(UserWarning):
    """A BVH figure whose height, in the unit it was read with, does not fit a person."""


def figure_height(motion: Motion, samples: int = 64) -> float:
    """The figure's height in metres: the largest extent of its body's joints along any axis, median
    over up to `samples` frames spread over the take (the rest pose may lie on its side, as Bandai's
    does; a frame of the performance stands). The body is the subtree of the first joint whose
    translation moves, so a fixed parent above it (Bandai's `joint_Root` at the origin) is left out."""
    import numpy as np

    frames = _height_frames(motion.num_frames, samples)
    pos = motion.with_arrays(motion.translations[frames], motion.rotations[frames]).world_positions()
    moving = np.flatnonzero(np.ptp(motion.translations[frames], axis=0).max(axis=1) > 1e-9)
    top = int(moving[0]) if moving.size else 0
    body = np.zeros(motion.skeleton.num_joints, bool)
    body[top] = True
    for j, p in enumerate(motion.skeleton.parents):  # parents come first
        body[j] |= p >= 0 and body[p]
    extent = pos[:, body].max(axis=1) - pos[:, body].min(axis=1)  # [K, 3]
    return float(np.median(extent.max(axis=1)))


def _height_frames(num_frames: int, samples: int = 64):
    """The frames figure_height looks at: up to `samples` spread over the take."""
    import numpy as np

    return np.unique(np.linspace(0, num_frames - 1, min(samples, num_frames)).astype(int))


def check_height(motion: Motion, units: str, source: str | os.PathLike) -> float:
    """Warn (ImplausibleHeight, one line naming the file and the factor that would give a 1.7 m figure)
    when a BVH figure read in `units` is under 0.5 m or over 3 m tall. Returns the height."""
    import warnings

    from impress.units import describe, suggest

    height = figure_height(motion)
    low, high = PERSON_HEIGHT_M
    if motion.skeleton.num_joints > 1 and not low <= height <= high:
        warnings.warn(ImplausibleHeight(
            f"{source}: the figure is {height:.3g} m tall read in {describe(units)}, implausible for a person "
            f"({low:g}-{high:g} m); {suggest(height, units)}"), stacklevel=2)
    return height


def ingest(
    source: str | os.PathLike,
    output: str | os.PathLike,
    units: str = "cm",
    name: str | None = None,
    calibration: str | os.PathLike | None = None,
) -> str:
    """Write `source` (BVH, USD, or a take folder with its calibration) as a capture layer; returns the
    summary line of what was written."""
    from impress.usd.contacts import capture_annotation  # USD loads when a layer is written, not for inspect
    from impress.usd.skel import write_capture_layer

    source, output = Path(source), Path(output)
    if output.suffix not in (".usdc", ".usda"):
        raise InputError(f"output must end in .usdc or .usda, not {output.suffix or 'nothing'!r}", output)
    if source.is_dir():
        if calibration is None:
            raise InputError("a take folder needs --calibration CAL.json (from impress calibrate)", source)
        from impress.solve import take_to_motion  # the solve stage: take + calibration -> Motion

        motion = take_to_motion(source, calibration)
        write_capture_layer(motion, output, name=name or source.name,
                            annotate=capture_annotation(motion, then=_capture_annotation(motion)))
    else:
        if calibration is not None:
            raise InputError("--calibration applies to a take folder only", source)
        if source.suffix.lower() == ".bvh" and source.is_file():
            sampled, frames = _ingest_bvh(source, output, units, name or source.stem)
            return f"{output}: " + summary_line(sampled, frames)
        motion = load_motion(source, units=units)
        if source.suffix.lower() == ".bvh":
            check_height(motion, units, source)
        write_capture_layer(motion, output, name=name or source.stem, annotate=capture_annotation(motion))
    return f"{output}: " + summary_line(motion)


def _ingest_bvh(source: Path, output: Path, units: str, name: str) -> tuple[Motion, int]:
    """A BVH file to a capture layer a block of frames at a time (impress.formats.bvh.iter_bvh): a long
    take is never in memory as a whole Motion beside its layer (its foot contacts are detected from the
    feet's positions, kept on the way). The frames the height check samples are
    kept on the way; returns them as a Motion, and the take's frame count."""
    import numpy as np

    from impress.formats.bvh import iter_bvh
    from impress.usd.contacts import StreamedContacts
    from impress.usd.skel import write_capture_blocks

    header, blocks = iter_bvh(source, units=units)
    f = header.num_frames
    picks = _height_frames(f)
    sk = header.skeleton
    contacts = StreamedContacts(sk, header.fps)  # (the feet's positions only, for the plants)
    kept_t, kept_r = np.empty((len(picks), sk.num_joints, 3)), np.empty((len(picks), sk.num_joints, 4))

    def keeping() -> object:
        for start, tr, rot in blocks:
            sel = (picks >= start) & (picks < start + len(tr))
            kept_t[sel], kept_r[sel] = tr[picks[sel] - start], rot[picks[sel] - start]
            contacts.add(tr, rot)
            yield start, tr, rot

    write_capture_blocks(sk, header.fps, f, keeping(), output, name=name, metadata=header.metadata,
                         annotate=contacts.annotate)
    sampled = Motion(sk, header.fps, kept_t, kept_r, metadata=header.metadata)
    check_height(sampled, units, source)
    return sampled, f


def _capture_annotation(motion: Motion):
    """An annotate hook for write_capture_layer that fills CaptureAPI (device, sensor count, calibration
    residuals) on the SkelAnimation from the solved motion's metadata."""
    from impress.usd import impression

    meta = motion.metadata
    residuals = meta.get("residuals") or {}

    def annotate(stage, skel_prim, anim_prim) -> None:
        impression.apply_capture(
            anim_prim,
            device=meta.get("device"),
            sensor_count=meta.get("sensor_count"),
            residuals=[float(v) for v in residuals.values()] if residuals else None,
            residual_joints=list(residuals) if residuals else None,
            take=meta.get("take"),
        )

    return annotate


def summary(motion: Motion, frames: int | None = None) -> dict:
    """Joints, frames, fps, duration and units of a Motion (of `frames` frames, when it holds a sample
    of a longer take's), as plain data."""
    meta = motion.metadata
    frames = motion.num_frames if frames is None else frames
    return {
        "source": meta.get("source"),
        "format": meta.get("format"),
        "joints": motion.skeleton.num_joints,
        "joint_names": list(motion.skeleton.names),
        "frames": frames,
        "fps": motion.fps,
        "duration_s": max(frames - 1, 0) / motion.fps,
        "units": meta.get("units"),
    }


def summary_line(motion: Motion, frames: int | None = None) -> str:
    s = summary(motion, frames)
    return (f"{s['joints']} joints, {s['frames']} frames at {s['fps']:g} fps ({s['duration_s']:.2f} s), "
            f"source units {_units_text(s['units'])}")


def _units_text(units: str | None) -> str:
    """`cm`, `0.0254 m per unit`, or what a layer recorded as it recorded it."""
    from impress.units import describe

    try:
        return describe(units) if units is not None else "unknown"
    except InputError:
        return str(units)


def inspect_file(path: str | os.PathLike, units: str = "cm", as_json: bool = False) -> str:
    """A human summary (or JSON) of a BVH or USD motion file."""
    motion = load_motion(path, units=units)
    s = summary(motion)
    s["height_m"] = check_height(motion, units, path) if Path(path).suffix.lower() == ".bvh" else figure_height(motion)
    if as_json:
        return json.dumps(s, indent=2)
    lines = [
        f"{path}",
        f"  format    {s['format']}",
        f"  joints    {s['joints']}",
        f"  frames    {s['frames']}",
        f"  fps       {s['fps']:g}",
        f"  duration  {s['duration_s']:.3f} s",
        f"  units     {_units_text(s['units'])} (stored in metres)",
        f"  height    {s['height_m']:.3f} m",
        f"  hierarchy {', '.join(motion.skeleton.names)}",
    ]
    return "\n".join(lines)

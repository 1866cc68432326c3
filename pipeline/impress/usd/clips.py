"""Value clips for long takes: split a capture layer's time samples into clip layers of N frames and
stitch them with `UsdUtils.StitchClips` (clip metadata, a topology layer and a manifest), so that a
stage reads exactly the values of the monolithic layer while each clip file stays small and a reader
opens only the clips it needs.

Clip i holds frames [i*N, (i+1)*N] inclusive: consecutive clips share their boundary frame, so a
value between two frames (t in (k*N-1, k*N)) interpolates inside one clip exactly as the monolithic
layer does, and the value at every frame is the authored sample itself.

A clipped variant is one folder, written under a temporary name and renamed into place whole:

    <dir>/<stem>.clips-<tag>/<stem>.usdc            stitched layer: clip metadata, sublayers the topology
    <dir>/<stem>.clips-<tag>/<stem>.topology.usdc   everything that does not vary in time
    <dir>/<stem>.clips-<tag>/<stem>.manifest.usdc   which attributes the clips animate
    <dir>/<stem>.clips-<tag>/clips/<stem>.NNN.usdc  the time samples, N+1 frames each

and the entry layer `<dir>/<stem>.usdc` (written last, atomically) sublayers the stitched layer: it
is the one path the asset root payloads, whether a variant is clipped or not.
"""

from __future__ import annotations

import contextlib
import os
import shutil
from pathlib import Path

import numpy as np
from pxr import Sdf, UsdUtils, Vt

from impress.atomic import atomic_path, make_temp_folder
from impress.usd.skel import save_layer


def split_time_samples(layer: Sdf.Layer, start: float, end: float) -> Sdf.Layer:
    """An anonymous copy of `layer` keeping only the time samples in [start, end] (all specs kept)."""
    out = Sdf.Layer.CreateAnonymous(".usdc")
    out.TransferContent(layer)
    paths: list[Sdf.Path] = []
    out.Traverse(Sdf.Path.absoluteRootPath, lambda p: paths.append(p) if p.IsPropertyPath() else None)
    with Sdf.ChangeBlock():
        for p in paths:
            for t in out.ListTimeSamplesForPath(p):
                if t < start or t > end:
                    out.EraseTimeSample(p, t)
    out.startTimeCode, out.endTimeCode = start, end
    return out


def sample_range(layer: Sdf.Layer) -> tuple[float, float]:
    """First and last time sample in `layer` (over all attributes)."""
    paths: list[Sdf.Path] = []
    layer.Traverse(Sdf.Path.absoluteRootPath, lambda p: paths.append(p) if p.IsPropertyPath() else None)
    times = [t for p in paths for t in layer.ListTimeSamplesForPath(p)]
    if not times:
        raise ValueError(f"{layer.identifier} has no time samples to split into clips")
    return float(min(times)), float(max(times))


def clip_bounds(start: float, end: float, clip_frames: int) -> list[tuple[float, float]]:
    """[(a, b)] clip ranges of `clip_frames` frames covering [start, end], sharing boundary frames."""
    if clip_frames < 1:
        raise ValueError("clip_frames must be at least 1")
    edges = list(np.arange(start, end, clip_frames, dtype=np.float64)) + [end]
    if len(edges) >= 3 and edges[-1] - edges[-2] < 1:  # a last clip of a single frame: fold it in
        edges.pop(-2)
    return [(float(a), float(b)) for a, b in zip(edges[:-1], edges[1:], strict=True)] or [(start, end)]


def write_clipped(
    monolithic: str | os.PathLike | Sdf.Layer,
    entry: str | os.PathLike,
    clip_prim: str,
    clip_frames: int,
    tag: str,
) -> list[Path]:
    """Author `monolithic`'s content at `entry` as value clips of `clip_frames` frames on `clip_prim`
    (the SkelAnimation; its descendants share the clips). Returns every file written, entry last.
    Atomic: the bundle folder appears whole under its final name, then the entry layer is renamed in;
    older bundles of the same stem are removed after."""
    entry = Path(entry)
    src = monolithic if isinstance(monolithic, Sdf.Layer) else Sdf.Layer.FindOrOpen(os.fspath(monolithic))
    if src is None:
        raise ValueError(f"cannot open {monolithic}")
    stem, ext = entry.stem, entry.suffix
    bundle_name = f"{stem}.clips-{tag}"
    bundle = entry.parent / bundle_name
    entry.parent.mkdir(parents=True, exist_ok=True)
    tmp = make_temp_folder(entry.parent, bundle_name)
    try:
        (tmp / "clips").mkdir()
        start, end = sample_range(src)
        clip_files = []
        for i, (a, b) in enumerate(clip_bounds(start, end, clip_frames)):
            path = tmp / "clips" / f"{stem}.{i:03d}{ext}"
            save_layer(split_time_samples(src, a, b), entry, export_to=path)
            clip_files.append(os.fspath(path))
        stitched = Sdf.Layer.CreateNew(os.fspath(tmp / f"{stem}{ext}"))
        UsdUtils.StitchClips(stitched, clip_files, Sdf.Path(clip_prim), start, end)
        _drop_repeated_times(stitched, clip_prim)
        # Stage-level facts of the source (units, axis, rate) on the stitched layer too.
        for key in ("metersPerUnit", "upAxis"):
            if src.pseudoRoot.HasInfo(key):
                stitched.pseudoRoot.SetInfo(key, src.pseudoRoot.GetInfo(key))
        stitched.timeCodesPerSecond, stitched.framesPerSecond = src.timeCodesPerSecond, src.framesPerSecond
        stitched.defaultPrim = src.defaultPrim
        save_layer(stitched, entry)
        if bundle.exists():  # an interrupted earlier run of the very same content: replace it
            shutil.rmtree(bundle)
        os.replace(tmp, bundle)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    entry_layer = Sdf.Layer.CreateAnonymous(ext)
    entry_layer.subLayerPaths.append(f"./{bundle_name}/{stem}{ext}")
    for key in ("metersPerUnit", "upAxis"):
        if src.pseudoRoot.HasInfo(key):
            entry_layer.pseudoRoot.SetInfo(key, src.pseudoRoot.GetInfo(key))
    entry_layer.timeCodesPerSecond, entry_layer.framesPerSecond = src.timeCodesPerSecond, src.framesPerSecond
    entry_layer.startTimeCode, entry_layer.endTimeCode = start, end
    entry_layer.defaultPrim = src.defaultPrim
    with atomic_path(entry) as t:
        save_layer(entry_layer, entry, export_to=t)
    remove_stale_bundles(entry, keep=bundle_name)
    return sorted(p for p in bundle.rglob("*") if p.is_file()) + [entry]


def _drop_repeated_times(layer: Sdf.Layer, clip_prim: str) -> None:
    """StitchClips maps each clip's range with its own pair of clipTimes, so a shared boundary frame
    appears twice ((100, 100), (100, 100)): a jump discontinuity, for which USD reports an extra time
    sample just before the boundary. The mapping is the identity throughout: keep each pair once."""
    prim = layer.GetPrimAtPath(clip_prim)
    info = dict(prim.GetInfo("clips"))
    for name, clip_set in info.items():
        clip_set = dict(clip_set)
        times, kept = list(clip_set.get("times", [])), []
        for t in times:
            if not kept or tuple(t) != tuple(kept[-1]):
                kept.append(t)
        clip_set["times"] = Vt.Vec2dArray(kept)
        info[name] = clip_set
    prim.SetInfo("clips", info)


def bundle_of(entry: str | os.PathLike) -> Path | None:
    """The clip bundle folder an entry layer sublayers, or None for a monolithic layer."""
    layer = Sdf.Layer.FindOrOpen(os.fspath(entry))
    if layer is None:
        return None
    for sub in layer.subLayerPaths:
        p = (Path(entry).parent / sub).parent
        if p.name.startswith(f"{Path(entry).stem}.clips-"):
            return p
    return None


def remove_stale_bundles(entry: str | os.PathLike, keep: str | None = None) -> None:
    """Delete clip bundles of `entry`'s stem other than `keep` (left by content that changed)."""
    entry = Path(entry)
    for p in entry.parent.glob(f"{entry.stem}.clips-*"):
        if p.name != keep and _is_bundle(p, entry.stem):
            with contextlib.suppress(OSError):
                shutil.rmtree(p)


def _is_bundle(folder: Path, stem: str) -> bool:
    """Whether `folder` holds a clip bundle as write_clipped makes it, and nothing else (so a folder of
    someone else's that happens to be named like one is never removed)."""
    if folder.is_symlink() or not folder.is_dir():
        return False
    for p in folder.rglob("*"):
        rel = p.relative_to(folder)
        if p.is_symlink():
            return False
        if p.is_dir():
            if rel.as_posix() != "clips":
                return False
        elif not (len(rel.parts) == 1 and rel.name.startswith(f"{stem}.") or
                  len(rel.parts) == 2 and rel.parts[0] == "clips" and rel.name.startswith(f"{stem}.")):
            return False
    return True

"""What to render: a capture or impression layer, a BVH file, or an asset root with a variant selected.

`load_render_input(path, variant="impression=sad_p050")` opens the asset root as a composed stage,
selects the variant in the stage's session layer (the file is never touched), and reads the
SkelAnimation the selection brings in through the composed stage; the facts that go into image
metadata (source, variant, impression weight) come back beside the Motion.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from impress.errors import InputError
from impress.motion import Motion


def parse_variant(text: str) -> tuple[str, str]:
    """'SET=NAME' -> (set, name); InputError when it is not of that shape."""
    vset, sep, name = str(text).partition("=")
    if not sep or not vset.strip() or not name.strip():
        raise InputError(f"--variant {text!r} must be SET=NAME (e.g. impression=sad_p050)")
    return vset.strip(), name.strip()


def load_render_input(path: str | os.PathLike, variant: str | None = None,
                      units: str = "cm") -> tuple[Motion, dict[str, Any]]:
    """The Motion to render and its metadata: {'source', 'variant', 'impressions', 'weights', 'weight'}.

    Without `variant`, `path` is any motion file impress.usd.load reads (BVH, capture or impression
    layer, or an asset root with its default selection). With 'SET=NAME', `path` is a USD stage whose
    prim (the default prim, else the first that has one) carries variant set SET: InputError when no
    prim has it, when it has no variants, or when NAME is not among them (naming those it has)."""
    motion, meta, _, _ = _load(path, variant, units)
    return motion, meta


def load_render_scene(path: str | os.PathLike, variant: str | None = None,
                      units: str = "cm") -> tuple[Motion, dict[str, Any], list]:
    """load_render_input, and the skinned meshes the layer binds to its Skeleton (a character's; []
    for a capture layer or a BVH): what a turntable of `path` draws."""
    from impress.render.skin import read_skins

    motion, meta, stage, root = _load(path, variant, units)
    skins = read_skins(stage, root) if stage is not None else []
    if skins:
        meta["skinned_meshes"] = [s.path for s in skins]
    return motion, meta, skins


def _load(path: str | os.PathLike, variant: str | None, units: str):
    """load_render_input, plus the composed stage (None for a BVH) and the SkelRoot's path."""
    from impress.usd.load import load_motion
    from impress.usd.skel import is_usd_path, open_stage, read_capture_layer

    path = Path(path)
    meta: dict[str, Any] = {"source": str(path)}
    if variant is None:
        motion = load_motion(path, units=units)
        stage = None
        if is_usd_path(path):
            stage = open_stage(path)
            meta.update(_impression_meta(stage))
            prim = stage.GetDefaultPrim()
            vsets = prim.GetVariantSets() if prim else None
            if vsets is not None and vsets.GetNames():  # an asset root: say which variant it composed
                vset_name = "impression" if vsets.HasVariantSet("impression") else vsets.GetNames()[0]
                selection = vsets.GetVariantSet(vset_name).GetVariantSelection()
                if selection:
                    meta.update(variant=selection, variant_set=vset_name)
        return motion, meta, stage, None

    vset_name, name = parse_variant(variant)
    if not is_usd_path(path):
        raise InputError(f"--variant needs a USD asset root, not a {path.suffix or 'file'}", path)
    stage = open_stage(path)
    prim = _prim_with_set(stage, vset_name, path)
    vset = prim.GetVariantSets().GetVariantSet(vset_name)
    names = list(vset.GetVariantNames())
    if not names:
        raise InputError(f"variant set {vset_name!r} on {prim.GetPath()} has no variants", path)
    if name not in names:
        raise InputError(f"no variant {name!r} in set {vset_name!r} on {prim.GetPath()} (have: {', '.join(names)})",
                         path)
    from pxr import Usd

    from impress.usd.skel import check_composition, quiet_composition

    with quiet_composition(), Usd.EditContext(stage, stage.GetSessionLayer()):
        vset.SetVariantSelection(name)
        stage.Load()  # payloads the selection brings in
    check_composition(stage)
    from impress.usd.variants import use_variant_range

    use_variant_range(stage, prim)  # the selection's own frames, not the root's default's
    motion = read_capture_layer(stage, root_path=str(prim.GetPath()))
    meta.update(_impression_meta(stage, str(prim.GetPath())))
    meta["variant"] = name
    meta["variant_set"] = vset_name
    return motion, meta, stage, str(prim.GetPath())


def _prim_with_set(stage, vset_name: str, path: Path):
    prim = stage.GetDefaultPrim()
    if prim and prim.GetVariantSets().HasVariantSet(vset_name):
        return prim
    for p in stage.Traverse():
        if p.GetVariantSets().HasVariantSet(vset_name):
            return p
    raise InputError(f"no prim has a variant set {vset_name!r}", path)


def _impression_meta(stage, root_path: str | None = None) -> dict[str, Any]:
    """Impression names and weights from the ImpressionAPI on the stage's SkelAnimation, when applied."""
    from pxr import Usd, UsdSkel

    from impress.usd.impression import read_impression

    start = stage.GetPrimAtPath(root_path) if root_path else stage.GetPseudoRoot()
    for prim in Usd.PrimRange(start):
        if prim.IsA(UsdSkel.Animation):
            try:
                info = read_impression(prim)
            except InputError:  # a plain capture layer: no ImpressionAPI
                return {}
            out: dict[str, Any] = {}
            if "names" in info:
                out["impressions"] = list(info["names"])
            if "weights" in info:
                out["weights"] = [float(w) for w in info["weights"]]
                if len(out["weights"]) == 1:
                    out["weight"] = out["weights"][0]
            if info.get("frequency") is not None:
                out["fundamental_hz"] = float(info["frequency"])
            return out
    return {}


def render_input(path: str | os.PathLike, out_dir: str | os.PathLike, *, variant: str | None = None,
                 steps: int | None = 24, size: int | tuple[int, int] | str = 512, frame: int | None = None,
                 exr: bool = False, gif: bool = True, units: str = "cm", fps: float | None = None,
                 camera: str = "orbit", follow: bool = True) -> list[Path]:
    """`impress render`: load `path` (with `variant` selected) and render it into out_dir (frame_NNNN.png,
    .exr with `exr`, and turntable.gif with `gif`): a turntable of `steps` camera steps (or holding
    `frame`), or with steps=None the review sequence at the motion's own time (render_sequence: at
    `fps`, default the motion's, over whole cycles of the fundamental the layer recorded or, where it
    recorded none, the analysis finds; from `camera`, following the root or not). The layer's skinned
    meshes, when it binds any to its Skeleton, are drawn instead of the capsules. A shot (impress shot)
    renders as its crowd (impress.render.crowd: every frame, or `frame`, and shot.gif). Input errors
    come before any file is written. Returns the PNG paths."""
    from impress.render.tempo import check_camera, review_timing
    from impress.render.turntable import parse_size, render_sequence, render_turntable
    from impress.usd.shots import is_shot

    dims = parse_size(size)
    if variant is None and is_shot(path):  # a shot: its crowd, from a camera that frames it
        from impress.render.crowd import render_shot

        return render_shot(path, out_dir, size=dims, frame=frame, exr=exr, gif=gif)
    if steps is None and frame is None:
        camera = check_camera(camera)
    motion, meta, skins = load_render_scene(path, variant, units)
    if steps is None and frame is None:
        hz = meta.get("fundamental_hz")
        if hz is None:
            hz = _fundamental(motion)
        review_timing(motion.num_frames, motion.fps, hz, fps)  # a bad --fps before any file is written
    out_dir = Path(out_dir)
    preview = out_dir / "turntable.gif" if gif else None
    try:
        if steps is None and frame is None:
            return render_sequence(motion, out_dir, fps=fps, fundamental_hz=hz, camera=camera, follow=follow,
                                   size=dims, exr=exr, meta=meta, preview=preview, skins=skins).frames
        return render_turntable(motion, out_dir, steps=steps or 24, size=dims, frame=frame, play=frame is None,
                                exr=exr, meta=meta, gif=preview, skins=skins)
    except InputError as exc:  # about the motion (no bones to draw, a frame it lacks): name the input
        if exc.path is None:
            raise InputError(exc.detail, path) from None
        raise


def _fundamental(motion: Motion) -> float | None:
    """The motion's fundamental frequency as the analysis finds it (None where it finds no period)."""
    import math

    import numpy as np

    from impress.analysis.periodicity import measure_periodicity

    q = motion.rotations / np.linalg.norm(motion.rotations, axis=-1, keepdims=True)
    hz = measure_periodicity(q, motion.fps).fundamental_hz
    return hz if math.isfinite(hz) else None

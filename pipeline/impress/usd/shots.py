"""Shots and crowds: agents that loop a library's in-place cycles through USD value clips.

A shot layer (`.usda`, default prim `/shot`, an Xform) holds one agent per SkelRoot under it:

    def "agent_0000" (references = @LIB/walker.usda@  variants = {impression = "sad_p050"})
        xformOp:translate.timeSamples  (the travel: the agent's ground position, x 0 z)
        xformOp:rotateY.timeSamples    (its heading, less the variant's own direction of travel)
        over Skeleton/Animation (inherits = </_shotAnimation>
                                 clips = {default = {assetPaths = [@LIB/variants/sad_p050.inplace.usdc@],
                                 primPath, active = [(start, 0)], times = [...], manifestAssetPath}})
    class "_shotAnimation": uniform token[] joints, half3[] scales  (clips carry time samples only)

The agent references the asset root with its variant selected (on a library with a character, the
root plays the character, and the clips loop the character's in-place layer), so it is the library's
asset as a TD would reference it by hand; the clips, stronger than anything across the reference,
replace its travelling animation with the variant's in-place cycle (impress.usd.loops), looped over
the shot's frames:

    clip time(t) = (t - start + offset) mod L        jumps L -> 0 at every seam (two entries, one time)

The in-place layer holds L + 1 samples (the last repeats the first), so between the frame before a
seam and the seam the clip interpolates from L - 1 to L as between any two frames: no step at a loop.
Value clips bring time samples only: a SkelAnimation's uniform `joints` and its `scales`, which hold
only a default, are authored on the agent's animation prim (once, on a class every agent's animation
inherits, stronger than the reference), or UsdSkel would pose the rest pose without the payload.

The travel is the agent's transform: its ground position moves at its variant's speed (|velocity| of
the in-place layer's loop facts) along its path, a polyline in (x, z); a straight path along its
heading by default. Translate samples sit at the start, the corners and the end, so USD's linear
interpolation is the path exactly; the heading turns over the frame around each corner.

Everything in the layer is plain USD: usd-core alone plays it, no impress plug-in.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from impress.errors import InputError

SHOT = "shot"
ANIMATION_CLASS = "_shotAnimation"
CLIP_SET = "default"
SHOT_SUFFIXES = (".usda", ".usdc", ".usd")  # a shot is a USD layer


@dataclass(frozen=True)
class Loop:
    """What an agent loops: a variant's in-place layer and its facts (impress.usd.loops.read_loop)."""

    variant: str
    layer: Path
    frames: int  # L, the loop's length in frames
    velocity: tuple[float, float, float]  # SkelRoot space, m/s

    @property
    def speed(self) -> float:
        return math.hypot(self.velocity[0], self.velocity[2])

    @property
    def yaw(self) -> float:
        """The variant's own direction of travel, degrees about +Y from +Z."""
        return math.degrees(math.atan2(self.velocity[0], self.velocity[2]))


@dataclass(frozen=True)
class Agent:
    """One agent of a shot: its prim name, variant, phase offset (whole frames into its loop), start
    position (x, z) m, heading (degrees about +Y, 0 = +Z, 90 = +X) and optional path ((x, z), ...: the
    polyline it walks, from its first point; the heading then follows the path)."""

    name: str
    variant: str
    offset: int
    start: tuple[float, float]
    heading: float = 0.0
    path: tuple[tuple[float, float], ...] | None = None


def clip_times(start: int, end: int, offset: int, frames: int) -> list[tuple[float, float]]:
    """The clip's (stage time, clip time) pairs looping an L-frame cycle over start..end from phase
    `offset`: a slope of one, and at each seam two entries at one stage time (L, then 0)."""
    out = [(float(start), float(offset % frames))]
    seam = start + frames - offset % frames
    while seam <= end:
        out += [(float(seam), float(frames)), (float(seam), 0.0)]
        seam += frames
    last = (end - start + offset) % frames
    if out[-1][0] != end:
        out.append((float(end), float(last)))
    return out


def polyline(agent: Agent) -> np.ndarray:
    """The agent's path as points [K, 2] (x, z), K >= 2: its own, else one metre along its heading."""
    if agent.path is not None:
        return np.asarray(agent.path, dtype=np.float64)
    h = math.radians(agent.heading)
    p = np.asarray(agent.start, dtype=np.float64)
    return np.stack([p, p + [math.sin(h), math.cos(h)]])


def travel(agent: Agent, speed: float, start: int, end: int, fps: float) -> tuple[np.ndarray, np.ndarray,
                                                                                  np.ndarray, np.ndarray]:
    """The agent's travel over start..end at `speed` m/s along its polyline (past its last point, on
    along the last segment): (times [K], positions [K, 2] at the start, each corner reached and the end:
    linear between them is exact; heading times [H] and headings [H] degrees, unwrapped, turning over
    the frame around each corner)."""
    if agent.path is None:  # straight on: the start and the end (most agents of a crowd; no numpy per agent)
        h = math.radians(agent.heading)
        d = speed * (end - start) / fps
        x, z = agent.start
        return (np.array([float(start), float(end)]), np.array([[x, z], [x + d * math.sin(h), z + d * math.cos(h)]]),
                np.array([float(start)]), np.array([float(agent.heading)]))
    pts = polyline(agent)
    seg = np.diff(pts, axis=0)
    lengths = np.linalg.norm(seg, axis=1)
    keep = lengths > 1e-9
    pts = np.concatenate([pts[:1], pts[1:][keep]])
    seg, lengths = seg[keep], lengths[keep]
    yaws = np.degrees(np.unwrap(np.arctan2(seg[:, 0], seg[:, 1])))
    arc = np.concatenate([[0.0], np.cumsum(lengths)])
    per_frame = speed / fps
    corner_t = start + arc[1:-1] / per_frame if per_frame > 0 else np.zeros(0)
    inside = corner_t < end
    times = np.concatenate([[start], corner_t[inside], [end]]).astype(np.float64)
    s = (times - start) * per_frame
    k = np.clip(np.searchsorted(arc, s, side="right") - 1, 0, len(seg) - 1)
    pos = pts[k] + seg[k] / lengths[k, None] * (s - arc[k])[:, None]
    n_turns = int(inside.sum())
    h_times = [float(start)]
    headings = [float(yaws[0])]
    for i in range(n_turns):
        tc = float(corner_t[i])
        h_times += [tc - 0.5, tc + 0.5]
        headings += [float(yaws[i]), float(yaws[i + 1])]
    if h_times[-1] < end:
        h_times.append(float(end))
        headings.append(headings[-1])
    return times, pos, np.asarray(h_times), np.asarray(headings)


def _relative(target: Path, layer_dir: Path) -> str:
    rel = Path(os.path.relpath(Path(target).resolve(), layer_dir.resolve())).as_posix()
    return rel if rel.startswith("../") else "./" + rel


def write_shot(path: str | os.PathLike, *, root: str | os.PathLike, anim: str, loops: dict[str, Loop],
               agents: Sequence[Agent], start: int, end: int, fps: float, joints: Any, scales: Any,
               manifest: str | os.PathLike, data: dict[str, Any] | None = None, doc: str | None = None) -> Path:
    """Write the shot layer `path` (atomically): /shot and one agent per Agent, referencing the asset
    root `root` (its default prim) with the agent's variant selected, its SkelAnimation (`anim`, the
    path in the root and in every in-place layer) looping its Loop's layer through value clips over
    start..end, `joints` and `scales` (Vt arrays, the in-place layers') authored on a class it inherits, the clip
    manifest `manifest` (a layer written beside, see write_manifest). `data`: the layer's
    customLayerData["impress"]["shot"]."""
    from pxr import Gf, Sdf, Vt

    from impress.atomic import atomic_path
    from impress.usd.variants import VARIANT_SET

    path = Path(path)
    here = path.parent
    root_layer = Sdf.Layer.FindOrOpen(os.fspath(root))
    root_name = root_layer.defaultPrim
    rel = Sdf.Path(anim).MakeRelativePath(Sdf.Path("/" + root_name))
    ref = Sdf.Reference(_relative(Path(root), here))
    assets = {name: _relative(lp.layer, here) for name, lp in loops.items()}
    manifest_asset = Sdf.AssetPath(_relative(Path(manifest), here))
    layer = Sdf.Layer.CreateAnonymous(".usda")
    with Sdf.ChangeBlock():
        layer.defaultPrim = SHOT
        layer.comment = doc or f"impress shot: {len(agents)} agents, frames {start}:{end}"
        layer.timeCodesPerSecond = layer.framesPerSecond = fps
        layer.startTimeCode, layer.endTimeCode = start, end
        layer.pseudoRoot.SetInfo("metersPerUnit", 1.0)
        layer.pseudoRoot.SetInfo("upAxis", "Y")
        if data is not None:
            layer.customLayerData = {"impress": {"shot": data}}
        shot = Sdf.PrimSpec(layer, SHOT, Sdf.SpecifierDef, "Xform")
        shot.kind = "assembly"
        cls = Sdf.PrimSpec(layer, ANIMATION_CLASS, Sdf.SpecifierClass)
        Sdf.AttributeSpec(cls, "joints", Sdf.ValueTypeNames.TokenArray, Sdf.VariabilityUniform).default = joints
        if scales is not None:
            Sdf.AttributeSpec(cls, "scales", Sdf.ValueTypeNames.Half3Array).default = scales
        inherit = Sdf.Path.absoluteRootPath.AppendChild(ANIMATION_CLASS)
        for agent in agents:
            lp = loops[agent.variant]
            spec = Sdf.PrimSpec(shot, agent.name, Sdf.SpecifierDef)
            spec.referenceList.Prepend(ref)
            spec.variantSelections[VARIANT_SET] = agent.variant
            times, pos, h_times, headings = travel(agent, lp.speed, start, end, fps)
            tr = Sdf.AttributeSpec(spec, "xformOp:translate", Sdf.ValueTypeNames.Double3)
            for t, (x, z) in zip(times, pos, strict=True):
                layer.SetTimeSample(tr.path, float(t), Gf.Vec3d(float(x), 0.0, float(z)))
            ry = Sdf.AttributeSpec(spec, "xformOp:rotateY", Sdf.ValueTypeNames.Double)
            if np.all(headings == headings[0]):
                ry.default = float(headings[0] - lp.yaw)
            else:
                for t, h in zip(h_times, headings, strict=True):
                    layer.SetTimeSample(ry.path, float(t), float(h - lp.yaw))
            order = Sdf.AttributeSpec(spec, "xformOpOrder", Sdf.ValueTypeNames.TokenArray, Sdf.VariabilityUniform)
            order.default = Vt.TokenArray(["xformOp:translate", "xformOp:rotateY"])
            over = spec
            for part in rel.pathString.split("/"):
                over = Sdf.PrimSpec(over, part, Sdf.SpecifierOver)
            over.inheritPathList.Prepend(inherit)
            over.SetInfo("clips", {CLIP_SET: {
                "assetPaths": Sdf.AssetPathArray([assets[agent.variant]]),
                "primPath": anim,
                "manifestAssetPath": manifest_asset,
                "active": Vt.Vec2dArray([Gf.Vec2d(float(start), 0.0)]),
                "times": Vt.Vec2dArray([Gf.Vec2d(a, b) for a, b in clip_times(start, end, agent.offset, lp.frames)]),
            }})
    with atomic_path(path) as tmp:
        if not layer.Export(os.fspath(tmp)):
            raise RuntimeError(f"cannot write {path}")
    return path


def write_manifest(path: str | os.PathLike, layer: str | os.PathLike, anim: str) -> Path:
    """The clip manifest of the shot (the attributes the in-place layers animate at `anim`), beside it:
    every in-place layer of a library declares the same ones, so one manifest serves every agent."""
    from pxr import Sdf, Usd

    from impress.atomic import atomic_path

    src = Sdf.Layer.FindOrOpen(os.fspath(layer))
    made = Usd.ClipsAPI.GenerateClipManifestFromLayers([src], Sdf.Path(anim))
    made.customLayerData = {"impress": {"shot_manifest": True}}  # so a rerun knows the file as its own
    path = Path(path)
    with atomic_path(path) as tmp:
        if not made.Export(os.fspath(tmp)):
            raise RuntimeError(f"cannot write {path}")
    return path


def is_shot_manifest(path: str | os.PathLike) -> bool:
    """Whether `path` is a clip manifest `impress shot` wrote (which a new shot of that name replaces)."""
    from pxr import Sdf, Tf

    try:
        layer = Sdf.Layer.OpenAsAnonymous(os.fspath(path))
    except Tf.ErrorException:
        return False
    data = layer.customLayerData.get("impress") if layer is not None else None
    return isinstance(data, dict) and data.get("shot_manifest") is True


def parse_frames(text: str) -> tuple[int, int]:
    """'START:END' (whole frames, both played) -> (start, end); InputError when END < START."""
    a, sep, b = str(text).partition(":")
    try:
        start, end = int(a), int(b)
    except ValueError:
        start = end = None
    if not sep or start is None:
        raise InputError(f"--frames {text!r} must be START:END in whole frames (e.g. 1001:1240)")
    if end < start:
        raise InputError(f"--frames {text!r} is an empty frame range (END before START)")
    return start, end


def library_loops(library_dir: str | os.PathLike) -> tuple[Any, dict[str, Loop]]:
    """The library (impress.batch.manifest) and each variant's Loop: its in-place layer (the character's,
    on a library with one) and loop facts. InputError for a folder that is no library, has no asset
    root, or was built before variants had in-place forms."""
    from impress.batch.manifest import read_library
    from impress.usd.loops import read_loop

    lib = read_library(library_dir)
    if not lib.root_path.is_file():
        raise InputError(f"the library's asset root {lib.root} is missing", lib.dir)
    loops = {}
    for v in lib.variants:
        rel = v.info.get("character_inplace_layer") or v.info.get("inplace_layer")
        if rel is None:
            raise InputError(f"variant {v.name!r} has no in-place form (a library built before shots: "
                             "rebuild it with impress library)", lib.path)
        layer = (lib.dir / rel).resolve()
        if not layer.is_file():
            raise InputError(f"the in-place layer of variant {v.name!r} is missing", layer)
        facts = read_loop(layer)
        loops[v.name] = Loop(v.name, layer, int(facts["frames"]), tuple(facts["velocity"]))
    if not loops:
        raise InputError("the library has no variants", lib.path)
    return lib, loops


def _animation_path(root: Path) -> str:
    """The SkelAnimation's path in the asset root (outside its variants), read with Sdf."""
    from pxr import Sdf

    layer = Sdf.Layer.FindOrOpen(os.fspath(root))
    if layer is None:
        raise InputError("not a readable USD layer", root)
    stack = [layer.GetPrimAtPath("/" + layer.defaultPrim)] if layer.defaultPrim else []
    while stack:
        spec = stack.pop()
        if spec is None:
            continue
        if spec.typeName == "SkelAnimation":
            return str(spec.path)
        stack.extend(spec.nameChildren)
    raise InputError("the asset root has no SkelAnimation under its default prim (not an impress library root)",
                     root)


def make_shot(library_dir: str | os.PathLike, out: str | os.PathLike, *, agents: int | None, frames: str,
              seed: int = 0, layout: str | os.PathLike | None = None) -> tuple[Path, list[Agent]]:
    """`impress shot`: the shot layer `out` (and its clip manifest beside it, OUT_STEM.manifest.usda) of
    `agents` agents looping the library's variants over the frames 'START:END', placed by the layout
    TOML or on a grid from `seed`. Everything is checked before anything is written."""
    from pxr import Sdf

    from impress.usd.layout import place_agents, read_layout

    start, end = parse_frames(frames)
    if Path(out).suffix not in SHOT_SUFFIXES:
        raise InputError("a shot is a USD layer: give it a .usda name (or .usdc, .usd)", out)
    if agents is not None and agents < 1:
        raise InputError(f"--agents must be >= 1, got {agents}")
    lib, loops = library_loops(library_dir)
    plan = read_layout(layout) if layout is not None else None
    placed = place_agents(agents, {k: v.frames for k, v in loops.items()}, seed, plan)
    anim = _animation_path(lib.root_path)
    first = Sdf.Layer.FindOrOpen(os.fspath(next(iter(loops.values())).layer))
    joints_spec = first.GetAttributeAtPath(Sdf.Path(anim).AppendProperty("joints"))
    if joints_spec is None:
        raise InputError(f"no SkelAnimation joints at {anim}", first.identifier)
    scales_spec = first.GetAttributeAtPath(Sdf.Path(anim).AppendProperty("scales"))
    out = Path(out)
    fps = float(Sdf.Layer.FindOrOpen(os.fspath(lib.root_path)).timeCodesPerSecond)
    manifest = out.with_name(f"{out.stem}.manifest.usda")
    write_manifest(manifest, first.identifier, anim)
    data = {"library": _relative(lib.dir, out.parent), "seed": int(seed), "agents": len(placed),
            "layout": None if layout is None else _relative(Path(layout), out.parent)}
    write_shot(out, root=lib.root_path, anim=anim, loops=loops, agents=placed, start=start, end=end, fps=fps,
               joints=joints_spec.default, scales=None if scales_spec is None else scales_spec.default,
               manifest=manifest, data={k: v for k, v in data.items() if v is not None},
               doc=f"impress shot of {lib.name!r}: {len(placed)} agents, frames {start}:{end}")
    return out, placed


def is_shot(path: str | os.PathLike) -> bool:
    """Whether `path` is a USD layer written by impress shot (its customLayerData impress.shot)."""
    from pxr import Sdf

    from impress.usd.skel import is_usd_path

    if not is_usd_path(path) or not Path(path).is_file():
        return False
    layer = Sdf.Layer.FindOrOpen(os.fspath(path))
    return layer is not None and "shot" in dict(layer.customLayerData.get("impress") or {})


def crowd_motion(path: str | os.PathLike, frames: Sequence[int] | None = None) -> tuple[Any, dict[str, Any]]:
    """Every agent of the shot `path` as one Motion in world space, posed by UsdSkel at `frames` (shot
    frames; default every frame of its range): each agent's joints from its travelling root down
    (named AGENT/JOINT; the root's local transform is its world one: the agent's transform applied),
    so a renderer draws the crowd as one figure. Returns (motion, facts: frames, agents, fps)."""
    from pxr import Usd, UsdGeom, UsdSkel

    from impress.motion import Motion, Skeleton
    from impress.rotations import quat_from_matrix
    from impress.usd.loops import read_loop

    stage = Usd.Stage.Open(os.fspath(path))
    if stage is None:
        raise InputError("not a readable USD layer", path)
    shot = stage.GetDefaultPrim()
    agents = [p for p in (shot.GetChildren() if shot else []) if p.IsA(UsdSkel.Root)]
    if not agents:
        raise InputError("the shot has no agents (no SkelRoot under its default prim)", path)
    start, end = int(stage.GetStartTimeCode()), int(stage.GetEndTimeCode())
    times = np.arange(start, end + 1) if frames is None else np.asarray(frames, dtype=np.int64).reshape(-1)
    if len(times) == 0 or times.min() < start or times.max() > end:
        raise InputError(f"frames must lie within the shot's {start}:{end}", path)
    cache, xforms = UsdSkel.Cache(), UsdGeom.XformCache()
    names, parents, mats = [], [], []
    for prim in agents:
        cache.Populate(UsdSkel.Root(prim), Usd.PrimDefaultPredicate)
        skel = next((p for p in Usd.PrimRange(prim) if p.IsA(UsdSkel.Skeleton)), None)
        query = cache.GetSkelQuery(UsdSkel.Skeleton(skel)) if skel else None
        if not query:
            raise InputError(f"agent {prim.GetPath()} has no valid skeleton", path)
        order = [str(j).rsplit("/", 1)[-1] for j in query.GetJointOrder()]
        par = np.asarray(query.GetTopology().GetParentIndices(), dtype=np.int64)
        root = 0  # the travelling root, from the loop facts of the layer the agent's clips loop
        anim = UsdSkel.BindingAPI(skel).GetInheritedAnimationSource()
        info = Usd.ClipsAPI(anim).GetClips() if anim else {}
        assets = (info.get(CLIP_SET) or {}).get("assetPaths") or []
        if assets:
            layer = anim.GetPrimStack()[0].layer
            facts = read_loop(layer.ComputeAbsolutePath(assets[0].path))
            root = order.index(facts["root"]) if facts["root"] in order else 0
        keep = [root] + [j for j in range(len(order)) if _descends(par, j, root)]
        index = {j: i for i, j in enumerate(keep)}
        base = len(names)
        names += [f"{prim.GetName()}/{order[j]}" for j in keep]
        parents += [-1 if j == root else base + index[int(par[j])] for j in keep]
        per = np.empty((len(times), len(keep), 4, 4))
        for f, t in enumerate(times):
            tc = Usd.TimeCode(float(t))
            local = np.array(query.ComputeJointLocalTransforms(tc))
            xforms.SetTime(tc)
            world_root = np.array(query.ComputeJointSkelTransforms(tc))[root] @ np.array(
                xforms.GetLocalToWorldTransform(skel))
            per[f] = local[keep]
            per[f, 0] = world_root
        mats.append(per)
    m = np.concatenate(mats, axis=1)  # [F, J, 4, 4] row-vector matrices
    translations = m[..., 3, :3].copy()
    rotations = quat_from_matrix(np.swapaxes(m[..., :3, :3], -1, -2))
    skeleton = Skeleton(tuple(names), np.asarray(parents), translations[0])
    fps = float(stage.GetTimeCodesPerSecond())
    facts = {"frames": [int(t) for t in times], "agents": [p.GetName() for p in agents], "fps": fps}
    return Motion(skeleton, fps, translations, rotations, metadata={"source": str(path), "format": "usd"}), facts


def _descends(parents: np.ndarray, j: int, root: int) -> bool:
    p = int(parents[j])
    while p >= 0:
        if p == root:
            return True
        p = int(parents[p])
    return False


__all__ = ["ANIMATION_CLASS", "Agent", "CLIP_SET", "Loop", "SHOT", "SHOT_SUFFIXES", "clip_times", "crowd_motion",
           "is_shot", "is_shot_manifest", "library_loops", "make_shot", "parse_frames", "polyline", "travel",
           "write_manifest", "write_shot"]

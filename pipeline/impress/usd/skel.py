"""UsdSkel capture layers: write a Motion as one SkelRoot > Skeleton bound to one SkelAnimation, and read
any such layer (or a composed stage, e.g. an asset root with a variant selected) back into a Motion.

Layout of a capture layer written here:

    /<name>                       SkelRoot (defaultPrim), customData impress = {source, units, ...}
    /<name>/Skeleton              Skeleton: joints (path tokens, parents first), jointNames (the
                                  source's original names), bindTransforms (world rest), restTransforms
                                  (local rest), skel:animationSource -> Animation,
                                  impress:channels / impress:endSite* / impress:limits (lossless source facts)
    /<name>/Skeleton/Animation    SkelAnimation: translations, rotations (time samples), scales

Stage metadata: metersPerUnit 1, upAxis Y, timeCodesPerSecond = framesPerSecond = fps, time codes
0 .. F-1. Time samples are authored through the Sdf API inside one Sdf.ChangeBlock, which is several
times faster than Usd.Attribute.Set per frame.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path

import numpy as np
from pxr import Sdf, Tf, Usd, UsdGeom, UsdSkel, Vt

from impress.atomic import atomic_path
from impress.errors import InputError
from impress.motion import MAX_FRAMES, MAX_TRANSLATION_M, Motion, Skeleton, fps_problem, unique_names
from impress.rotations import qcanonical
from impress.usd.load import USD_SUFFIXES

SKELETON = "Skeleton"
ANIMATION = "Animation"


# ---- names ----------------------------------------------------------------------------------------
def valid_identifiers(names: tuple[str, ...] | list[str]) -> list[str]:
    """USD identifiers for joint names ('mixamorig:Hips' -> 'mixamorig_Hips'), unique within the list."""
    # A leading digit gets an underscore before it rather than in its place ('1st' -> '_1st').
    return unique_names([Tf.MakeValidIdentifier("_" + n if n[:1].isdigit() else n) for n in names])


def joint_paths(skeleton: Skeleton) -> list[str]:
    """UsdSkel joint path tokens ('Hips/Spine/Chest'), parents first as in the Skeleton."""
    idents = valid_identifiers(skeleton.names)
    paths: list[str] = []
    for j, p in enumerate(skeleton.parents):
        paths.append(idents[j] if p < 0 else f"{paths[p]}/{idents[j]}")
    return paths


def prim_name(name: str) -> str:
    """A valid prim name for an asset name."""
    return Tf.MakeValidIdentifier(name or "Capture")


# ---- writing ----------------------------------------------------------------------------------------
def set_stage_metadata(stage: Usd.Stage, fps: float, num_frames: int) -> None:
    """Metres, Y up, time codes per second = fps, time codes 0 .. F-1."""
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
    stage.SetTimeCodesPerSecond(fps)
    stage.SetFramesPerSecond(fps)
    stage.SetStartTimeCode(0)
    stage.SetEndTimeCode(max(num_frames - 1, 0))


def _matrices(rot: np.ndarray, trans: np.ndarray) -> Vt.Matrix4dArray:
    """Row-vector USD matrices from [J,3,3] column-convention rotations and [J,3] translations."""
    j = rot.shape[0]
    m = np.zeros((j, 4, 4))
    m[:, :3, :3] = np.swapaxes(rot, 1, 2)  # USD uses row vectors: M = [R^T 0; t 1]
    m[:, 3, :3] = trans
    m[:, 3, 3] = 1.0
    return Vt.Matrix4dArray.FromNumpy(m)


def author_skeleton(stage: Usd.Stage, skeleton: Skeleton, skel_path: str, rest_rotations: np.ndarray | None = None,
                    bind: np.ndarray | None = None) -> UsdSkel.Skeleton:
    """Define a Skeleton prim with joints, original names, bind and rest transforms, and source facts.

    rest_rotations [J,4]: local rest rotations (a character's; default identity, a BVH's zero pose);
    bind [J,4,4]: world bind transforms, column vectors (default: the rest pose's world transforms)."""
    from impress.rotations import matrix_from_quat

    skel = UsdSkel.Skeleton.Define(stage, skel_path)
    paths = joint_paths(skeleton)
    skel.CreateJointsAttr(Vt.TokenArray(paths))
    skel.CreateJointNamesAttr(Vt.TokenArray(list(skeleton.names)))
    j = skeleton.num_joints
    rest_rot = np.broadcast_to(np.eye(3), (j, 3, 3)) if rest_rotations is None else matrix_from_quat(rest_rotations)
    skel.CreateRestTransformsAttr(_matrices(rest_rot, skeleton.offsets))
    if bind is None:
        world_rot, world_pos = np.empty((j, 3, 3)), np.empty((j, 3))
        for k, p in enumerate(skeleton.parents):
            if p < 0:
                world_rot[k], world_pos[k] = rest_rot[k], skeleton.offsets[k]
            else:
                world_rot[k] = world_rot[p] @ rest_rot[k]
                world_pos[k] = world_pos[p] + world_rot[p] @ skeleton.offsets[k]
        skel.CreateBindTransformsAttr(_matrices(world_rot, world_pos))
    else:
        skel.CreateBindTransformsAttr(_matrices(bind[:, :3, :3], bind[:, :3, 3]))
    prim = skel.GetPrim()
    prim.CreateAttribute("impress:channels", Sdf.ValueTypeNames.StringArray, custom=True).Set(
        Vt.StringArray([" ".join(c) for c in skeleton.channels])
    )
    if skeleton.end_sites:
        keys = sorted(skeleton.end_sites)
        prim.CreateAttribute("impress:endSiteJoints", Sdf.ValueTypeNames.IntArray, custom=True).Set(Vt.IntArray(keys))
        prim.CreateAttribute("impress:endSiteOffsets", Sdf.ValueTypeNames.Double3Array, custom=True).Set(
            Vt.Vec3dArray.FromNumpy(np.array([skeleton.end_sites[k] for k in keys]))
        )
    if skeleton.limits is not None:
        prim.CreateAttribute("impress:limits", Sdf.ValueTypeNames.DoubleArray, custom=True).Set(
            Vt.DoubleArray.FromNumpy(skeleton.limits.reshape(-1))
        )
    return skel


Blocks = Iterable[tuple[int, np.ndarray, np.ndarray]]  # (first frame, translations [k,J,3], rotations [k,J,4])
BLOCK_FRAMES = 4096  # frames converted to float32 at a time while a layer is authored


def motion_blocks(motion: Motion, size: int = BLOCK_FRAMES) -> Iterator[tuple[int, np.ndarray, np.ndarray]]:
    """A Motion's frames as the blocks author_animation_blocks takes (views, no copies)."""
    for s in range(0, motion.num_frames, size):
        yield s, motion.translations[s:s + size], motion.rotations[s:s + size]


def author_animation(stage: Usd.Stage, motion: Motion, anim_path: str,
                     joints: list[str] | None = None) -> UsdSkel.Animation:
    """Define a SkelAnimation with translations and rotations sampled at 0..F-1 and unit scales. `joints`:
    the joint tokens of the Skeleton it animates, when that Skeleton was not written from these names
    (default: joint_paths of the motion's skeleton)."""
    return author_animation_blocks(stage, motion.skeleton, motion_blocks(motion), anim_path, joints=joints)


def author_animation_blocks(stage: Usd.Stage, skeleton: Skeleton, blocks: Blocks, anim_path: str,
                            source: object = None, joints: list[str] | None = None) -> UsdSkel.Animation:
    """author_animation from frame blocks in order (impress.formats.bvh.iter_bvh's, or motion_blocks):
    each block is converted to float32 and authored before the next is read, so a long take is never
    in memory twice. InputError (naming `source`) for a value that is not finite or out of range."""
    anim = UsdSkel.Animation.Define(stage, anim_path)
    anim.CreateJointsAttr(Vt.TokenArray(joints or joint_paths(skeleton)))
    t_attr = anim.CreateTranslationsAttr()
    r_attr = anim.CreateRotationsAttr()
    anim.CreateScalesAttr(Vt.Vec3hArray.FromNumpy(np.ones((skeleton.num_joints, 3), dtype=np.float16)))
    layer = stage.GetEditTarget().GetLayer()
    t_path, r_path = t_attr.GetPath(), r_attr.GetPath()
    with Sdf.ChangeBlock():
        for start, translations, rotations in blocks:
            for s in range(0, len(translations), BLOCK_FRAMES):
                tr, rot = translations[s:s + BLOCK_FRAMES], rotations[s:s + BLOCK_FRAMES]
                if not (np.abs(tr) <= MAX_TRANSLATION_M).all() or not np.isfinite(rot).all():
                    raise InputError(f"frames {start + s}..{start + s + len(tr) - 1} hold a value that is not finite "
                                     f"or farther than {MAX_TRANSLATION_M:g} m; nothing written", source)
                trans = tr.astype(np.float32)
                # Vt.QuatfArray's memory order is (i, j, k, real): scipy's (x, y, z, w), no reordering needed.
                quats = qcanonical(rot).astype(np.float32)  # stable signs for comparisons
                for f in range(len(trans)):
                    t = float(start + s + f)
                    layer.SetTimeSample(t_path, t, Vt.Vec3fArray.FromNumpy(trans[f]))
                    layer.SetTimeSample(r_path, t, Vt.QuatfArray.FromNumpy(quats[f]))
    return anim


def author_capture(
    stage: Usd.Stage, motion: Motion, root_path: str
) -> tuple[UsdSkel.Skeleton, UsdSkel.Animation]:
    """Author SkelRoot `root_path` > Skeleton > SkelAnimation for `motion` into `stage`."""
    return _author_capture(stage, motion.skeleton, motion.metadata, motion_blocks(motion), root_path)


def _author_capture(stage: Usd.Stage, skeleton: Skeleton, metadata: dict, blocks: Blocks, root_path: str,
                    source: object = None) -> tuple[UsdSkel.Skeleton, UsdSkel.Animation]:
    root = UsdSkel.Root.Define(stage, root_path)
    skel = author_skeleton(stage, skeleton, f"{root_path}/{SKELETON}")
    anim = author_animation_blocks(stage, skeleton, blocks, f"{root_path}/{SKELETON}/{ANIMATION}", source)
    binding = UsdSkel.BindingAPI.Apply(skel.GetPrim())
    binding.CreateAnimationSourceRel().SetTargets([anim.GetPath()])
    facts = {k: v for k, v in metadata.items() if isinstance(v, str | int | float | bool)}
    if facts:
        root.GetPrim().SetCustomDataByKey("impress", facts)
    return skel, anim


def write_capture_layer(
    motion: Motion,
    path: str | os.PathLike,
    name: str | None = None,
    annotate: Callable[[Usd.Stage, Usd.Prim, Usd.Prim], None] | None = None,
) -> Path:
    """Write `motion` as a capture layer at `path` (.usdc or .usda), atomically; returns the path.

    `annotate(stage, skeleton_prim, animation_prim)`, when given, runs before the one save (to apply
    ImpressionAPI or CaptureAPI without writing the layer twice)."""
    return write_capture_blocks(motion.skeleton, motion.fps, motion.num_frames, motion_blocks(motion), path,
                                name=name, metadata=motion.metadata, annotate=annotate)


def write_capture_blocks(
    skeleton: Skeleton,
    fps: float,
    num_frames: int,
    blocks: Blocks,
    path: str | os.PathLike,
    name: str | None = None,
    metadata: dict | None = None,
    annotate: Callable[[Usd.Stage, Usd.Prim, Usd.Prim], None] | None = None,
) -> Path:
    """write_capture_layer from a skeleton and its frame blocks (impress.formats.bvh.iter_bvh), for a
    take too long to hold as a Motion and a layer at once. The blocks must hold `num_frames` frames."""
    path = Path(path)
    if path.suffix not in (".usdc", ".usda", ".usd"):
        raise InputError(f"output must end in .usdc or .usda, not {path.suffix or 'nothing'!r}", path)
    root_path = "/" + prim_name(name or path.stem)
    with atomic_path(path) as tmp:
        stage = Usd.Stage.CreateNew(str(tmp))
        set_stage_metadata(stage, fps, num_frames)
        skel, anim = _author_capture(stage, skeleton, metadata or {}, blocks, root_path, source=path)
        if annotate is not None:
            annotate(stage, skel.GetPrim(), anim.GetPrim())
        stage.SetDefaultPrim(stage.GetPrimAtPath(root_path))
        save_layer(stage.GetRootLayer(), path)
        del stage
    return path


def save_layer(layer: Sdf.Layer, dest: str | os.PathLike, export_to: str | os.PathLike | None = None) -> None:
    """Save (or Export to `export_to`, a temporary of `dest`) a layer; a failure (a full disk, no
    permission) is an OSError naming `dest`, the user's name for the file, not USD's multi-line error."""
    import errno

    try:
        ok = layer.Export(os.fspath(export_to)) if export_to is not None else layer.Save()
    except Tf.ErrorException as exc:
        text = str(exc)
        for reason, code in (("No space left on device", errno.ENOSPC), ("Disk quota exceeded", errno.EDQUOT),
                             ("File too large", errno.EFBIG), ("Permission denied", errno.EACCES)):
            if reason in text:
                raise OSError(code, f"could not write the layer: {reason}", os.fspath(dest)) from None
        raise OSError(errno.EIO, f"could not write the layer ({usd_error_text(exc)})", os.fspath(dest)) from None
    if not ok:
        raise OSError(errno.EIO, "USD could not write the layer", os.fspath(dest))


# ---- reading ----------------------------------------------------------------------------------------
@contextlib.contextmanager
def quiet_composition() -> Iterator[None]:
    """USD's own warnings while the block composes a stage (a payload or sublayer that cannot be opened)
    collected instead of printed on stderr: `check_composition` turns them into the command's one line."""
    from pxr import UsdUtils

    delegate = UsdUtils.CoalescingDiagnosticDelegate()
    try:
        yield
    finally:
        delegate.TakeUncoalescedDiagnostics()
        del delegate


def check_composition(stage: Usd.Stage) -> None:
    """InputError (the first composition error: a missing payload, sublayer or reference) when the
    stage did not compose whole."""
    errors = stage.GetCompositionErrors()
    if errors:
        text = " ".join(str(errors[0]).split())
        raise InputError(text + (f" (and {len(errors) - 1} more)" if len(errors) > 1 else ""),
                         stage.GetRootLayer().identifier)


def usd_error_text(exc: Exception) -> str:
    """The last line of a Tf error, without USD's source locations (and whatever bytes of the file it
    quotes that are not UTF-8 shown as escapes)."""
    try:
        text = str(exc)
    except UnicodeDecodeError:  # Tf quotes the file's own bytes, which are not text
        text = "the file holds bytes that are not UTF-8 text where USD reads text"
    lines = [ln.strip() for ln in text.strip().splitlines() if ln.strip()]
    last = lines[-1] if lines else "unreadable"
    return last.rsplit(" : ", 1)[-1].strip("'")


CRATE_MAGIC = b"PXR-USDC"


def check_crate(path: Path) -> None:
    """InputError for a .usdc (crate) file whose table of contents does not fit in the file: USD reads
    the section count before anything else and allocates for it, so one damaged byte there makes it
    claim tens of GB (the whole machine) before it fails. Files that are not crates pass untouched."""
    import struct

    size = path.stat().st_size
    with open(path, "rb") as fh:
        head = fh.read(24)
        if not head.startswith(CRATE_MAGIC):
            return
        if len(head) < 24:
            raise InputError("not a readable USD layer (its crate header is cut short)", path)
        (toc,) = struct.unpack("<q", head[16:24])
        if not 24 <= toc <= size - 8:
            raise InputError(f"not a readable USD layer (its table of contents at byte {toc} is outside the file)",
                             path)
        fh.seek(toc)
        (count,) = struct.unpack("<Q", fh.read(8))
        if count > (size - toc - 8) // 32:
            raise InputError(f"not a readable USD layer (its table of contents at byte {toc} claims {count} "
                             "sections, more than the file holds)", path)
        for i in range(count):
            name, start, length = struct.unpack("<16sqq", fh.read(32))
            if start < 0 or length < 0 or start + length > size:
                raise InputError(f"not a readable USD layer (section {i} "
                                 f"{name.rstrip(bytes(1)).decode(errors='replace')!r} lies outside the file)", path)


def open_stage(path: str | os.PathLike, load_all: bool = True) -> Usd.Stage:
    """Open a USD file, InputError naming it when USD cannot (or when it does not compose whole, or a
    crate's table of contents is damaged: check_crate)."""
    path = Path(path)
    if not path.is_file():
        raise InputError("no such file", path)
    check_crate(path)
    try:
        with quiet_composition():
            stage = Usd.Stage.Open(str(path), Usd.Stage.LoadAll if load_all else Usd.Stage.LoadNone)
    except Tf.ErrorException as exc:
        raise InputError(f"not a readable USD layer ({usd_error_text(exc)})", path) from None
    if stage is None:
        raise InputError("not a readable USD layer", path)
    check_composition(stage)
    return stage


def find_skeleton(stage: Usd.Stage, root_path: str | None = None) -> UsdSkel.Skeleton:
    """The first Skeleton under root_path (default: the default prim, else the whole stage)."""
    if root_path:
        start = stage.GetPrimAtPath(root_path)
        if not start:
            raise InputError(f"no prim at {root_path}", stage.GetRootLayer().identifier)
    else:
        start = stage.GetDefaultPrim() or stage.GetPseudoRoot()
    for prim in Usd.PrimRange(start):
        if prim.IsA(UsdSkel.Skeleton):
            return UsdSkel.Skeleton(prim)
    raise InputError("no Skeleton prim (not a capture layer)", stage.GetRootLayer().identifier)


def _skeleton_from_usd(skel: UsdSkel.Skeleton, source: str) -> tuple[Skeleton, list[str]]:
    joints = [str(j) for j in (skel.GetJointsAttr().Get() or [])]
    if not joints:
        raise InputError(f"Skeleton {skel.GetPath()} has no joints", source)
    topo = UsdSkel.Topology(Vt.TokenArray(joints))
    ok, why = topo.Validate()
    if not ok:
        raise InputError(f"Skeleton {skel.GetPath()} joints are not a valid hierarchy: {why}", source)
    parents = np.array(topo.GetParentIndices(), dtype=np.int64)
    names = list(skel.GetJointNamesAttr().Get() or [j.rsplit("/", 1)[-1] for j in joints])
    rest = skel.GetRestTransformsAttr().Get()
    if rest is None or len(rest) != len(joints):
        bind = skel.GetBindTransformsAttr().Get()
        if bind is None or len(bind) != len(joints):
            raise InputError(f"Skeleton {skel.GetPath()} has neither rest nor bind transforms", source)
        bind_np = np.array(bind)
        world_t = bind_np[:, 3, :3]
        offsets = np.array([world_t[j] - (world_t[p] if p >= 0 else 0) for j, p in enumerate(parents)])
    else:
        offsets = np.array(rest)[:, 3, :3]
    prim = skel.GetPrim()
    chan_attr = prim.GetAttribute("impress:channels")
    channels: tuple = ()
    if chan_attr and chan_attr.HasValue():
        channels = tuple(tuple(c.split()) for c in chan_attr.Get())
    end_sites = {}
    ej, eo = prim.GetAttribute("impress:endSiteJoints"), prim.GetAttribute("impress:endSiteOffsets")
    if ej and eo and ej.HasValue():
        end_sites = {int(k): np.array(v) for k, v in zip(ej.Get(), eo.Get(), strict=True)}
    limits = None
    la = prim.GetAttribute("impress:limits")
    if la and la.HasValue():
        limits = np.array(la.Get()).reshape(-1, 3, 2)
    sk = Skeleton(names=names, parents=parents, offsets=offsets, channels=channels or (), limits=limits,
                  end_sites=end_sites)
    return sk, joints


def rest_rotations(skel: UsdSkel.Skeleton, num_joints: int) -> np.ndarray:
    """[J,4] the Skeleton's local rest rotations (x, y, z, w) from its restTransforms (identity where it
    has none: a capture layer's rest is the zero pose)."""
    from impress.rotations import orthonormalize, quat_from_matrix

    out = np.tile([0.0, 0.0, 0.0, 1.0], (num_joints, 1))
    rest = skel.GetRestTransformsAttr().Get()
    if rest is None or len(rest) != num_joints:
        return out
    m = np.swapaxes(np.array(rest)[:, :3, :3], 1, 2)  # USD row vectors -> column convention
    if np.abs(m - np.eye(3)).max() < 1e-12:
        return out
    rot, _ = orthonormalize(m)
    return quat_from_matrix(rot)


def _frame_times(stage: Usd.Stage, attrs: list[Usd.Attribute]) -> np.ndarray:
    """Whole time codes of the stage's authored range, else the attributes' own time samples."""
    if stage.HasAuthoredTimeCodeRange():
        start, end = stage.GetStartTimeCode(), stage.GetEndTimeCode()
        ident = stage.GetRootLayer().identifier
        if not (np.isfinite(start) and np.isfinite(end) and end >= start):
            raise InputError(f"time range {start:g} .. {end:g} is not a range of frames", ident, "endTimeCode")
        if end - start + 1 > MAX_FRAMES:
            raise InputError(f"time range {start:g} .. {end:g} holds more than the {MAX_FRAMES} frames a motion may "
                             "have", ident, "endTimeCode")
        n = int(round(end - start)) + 1
        return start + np.arange(n, dtype=np.float64)
    samples = sorted(set().union(*[a.GetTimeSamples() for a in attrs if a]))
    return np.array(samples or [0.0], dtype=np.float64)


@contextlib.contextmanager
def usd_errors(ident: object) -> Iterator[None]:
    """A Tf error raised while the block reads a file's values (a damaged .usdc unpacks each value when
    it is first read, long after the layer opened) as an InputError naming the file. What USD's Python
    bindings print about such a value meanwhile (`TypeError: No to_python ... converter`) is part of
    that error: held back, and printed only when the block ends without one."""
    import io
    import sys

    held = io.StringIO()
    try:
        with contextlib.redirect_stderr(held):
            yield
    except Tf.ErrorException as exc:
        raise InputError(f"not a readable USD layer ({usd_error_text(exc)})", ident) from None
    sys.stderr.write(held.getvalue())


def read_capture_layer(source: str | os.PathLike | Usd.Stage, root_path: str | None = None) -> Motion:
    """Read the Skeleton and its bound SkelAnimation under root_path into a Motion (metres).

    Works on any UsdSkel layer or composed stage: joints missing from the animation keep their rest
    transforms; lengths are converted from the stage's metersPerUnit.
    """
    stage = source if isinstance(source, Usd.Stage) else open_stage(source)
    with usd_errors(stage.GetRootLayer().identifier):
        return _read_capture_layer(stage, root_path)


def _read_capture_layer(stage: Usd.Stage, root_path: str | None) -> Motion:
    ident = stage.GetRootLayer().identifier
    check_composition(stage)
    skel = find_skeleton(stage, root_path)
    skeleton, joints = _skeleton_from_usd(skel, ident)
    anim_prim = UsdSkel.BindingAPI(skel.GetPrim()).GetInheritedAnimationSource()
    if not anim_prim or not anim_prim.IsA(UsdSkel.Animation):
        raise InputError(f"Skeleton {skel.GetPath()} has no bound SkelAnimation (no animation)", ident)
    anim = UsdSkel.Animation(anim_prim)
    anim_joints = [str(j) for j in (anim.GetJointsAttr().Get() or [])]
    index = {j: i for i, j in enumerate(anim_joints)}
    mapping = np.array([index.get(j, -1) for j in joints])
    t_attr, r_attr = anim.GetTranslationsAttr(), anim.GetRotationsAttr()
    if not (t_attr.HasValue() or r_attr.HasValue()):
        raise InputError(f"SkelAnimation {anim_prim.GetPath()} has no translations or rotations", ident)
    times = _frame_times(stage, [t_attr, r_attr])
    fps = stage.GetTimeCodesPerSecond()
    if fps_problem(fps):
        raise InputError(f"timeCodesPerSecond: {fps_problem(fps)}", ident, "timeCodesPerSecond")
    f, j = len(times), skeleton.num_joints
    translations = np.broadcast_to(skeleton.offsets, (f, j, 3)).copy()
    rotations = np.broadcast_to(rest_rotations(skel, j), (f, j, 4)).copy()  # UsdSkel: unanimated joints rest
    have = mapping >= 0
    if t_attr.HasValue():
        t = np.stack([np.asarray(t_attr.Get(float(tc)), dtype=np.float64) for tc in times])
        _check_width(t, len(anim_joints), "translations", anim_prim, ident)
        translations[:, have] = t[:, mapping[have]]
    if r_attr.HasValue():
        r = np.stack([np.asarray(r_attr.Get(float(tc)), dtype=np.float64) for tc in times])
        _check_width(r, len(anim_joints), "rotations", anim_prim, ident)
        rotations[:, have] = r[:, mapping[have]]
    if not (np.isfinite(translations).all() and np.isfinite(rotations).all()):
        raise InputError(f"SkelAnimation {anim_prim.GetPath()} holds a value that is not finite (NaN or infinity)",
                         ident)
    norms = np.linalg.norm(rotations, axis=-1, keepdims=True)
    if np.any(norms < 1e-6):
        raise InputError(f"SkelAnimation {anim_prim.GetPath()} has a zero rotation quaternion", ident)
    if np.any(np.abs(norms - 1.0) > 1e-4):  # only renormalise what is really off: keeps float32 values exact
        rotations /= norms
    mpu = UsdGeom.GetStageMetersPerUnit(stage)
    if not np.isfinite(mpu) or mpu <= 0:
        raise InputError(f"metersPerUnit is {mpu:g}; it must be a positive number", ident, "metersPerUnit")
    if mpu != 1.0:
        skeleton = skeleton.scaled(mpu)
        translations *= mpu
    root = skel.GetPrim().GetParent()
    meta = dict(root.GetCustomDataByKey("impress") or {}) if root else {}
    meta.update({"source": str(ident), "format": "usd", "prim": str(root.GetPath()) if root else "/"})
    meta.setdefault("units", "m")
    return Motion(skeleton, fps, translations, rotations, metadata=meta)


def _check_width(values: np.ndarray, n: int, what: str, prim: Usd.Prim, ident: str) -> None:
    if values.ndim != 3 or values.shape[1] != n:
        raise InputError(f"SkelAnimation {prim.GetPath()} {what} have {values.shape[1:]} per sample for {n} joints",
                         ident)


def usd_world_positions(source: str | os.PathLike | Usd.Stage, root_path: str | None = None) -> np.ndarray:
    """[F,J,3] joint world positions as UsdSkel itself computes them (UsdSkel.Cache + SkelQuery), in
    stage units: the reference the tests hold our forward kinematics to."""
    stage = source if isinstance(source, Usd.Stage) else open_stage(source)
    skel = find_skeleton(stage, root_path)
    cache = UsdSkel.Cache()
    root = UsdSkel.Root.Find(skel.GetPrim())
    if root:
        cache.Populate(root, Usd.TraverseInstanceProxies())
    query = cache.GetSkelQuery(skel)
    times = _frame_times(stage, [UsdSkel.Animation(query.GetAnimQuery().GetPrim()).GetTranslationsAttr()])
    out = []
    for tc in times:
        xf = UsdGeom.XformCache(Usd.TimeCode(float(tc)))
        mats = query.ComputeJointWorldTransforms(xf)
        out.append(np.array(mats)[:, 3, :3])
    return np.stack(out)


def is_usd_path(path: str | os.PathLike) -> bool:
    return Path(path).suffix.lower() in USD_SUFFIXES


__all__ = [
    "author_capture",
    "author_skeleton",
    "author_animation",
    "author_animation_blocks",
    "find_skeleton",
    "is_usd_path",
    "joint_paths",
    "open_stage",
    "read_capture_layer",
    "rest_rotations",
    "set_stage_metadata",
    "usd_error_text",
    "usd_errors",
    "usd_world_positions",
    "motion_blocks",
    "save_layer",
    "valid_identifiers",
    "write_capture_blocks",
    "write_capture_layer",
]

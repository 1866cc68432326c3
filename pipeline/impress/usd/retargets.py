"""Retargeting files (what `impress retarget` runs, and what blends and libraries use when an input's
skeleton is not the standard's): motions and targets in, a layer and its joint map out.

A target is a character asset (a UsdSkel asset with skinned meshes: the output references it and plays
it), or any skeleton a motion file has (a BVH, a capture or variant layer: the output is a capture
layer of that skeleton). Nothing is written when anything fails; the map is checked before any work.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from impress.characters.maps import map_path_for, map_text, read_map, write_map
from impress.characters.matching import match_joints
from impress.characters.retarget import conform, plan, retarget
from impress.errors import InputError
from impress.motion import Motion
from impress.usd.load import USD_SUFFIXES, load_motion


@dataclass
class Target:
    """What a motion is retargeted onto: its rest pose (one frame), frames of its own performance (None
    for a character asset), whether it is a character asset (skinned meshes to reference), its file."""

    rest: Motion
    motion: Motion | None
    character: bool
    path: Path


def load_target(path: str | os.PathLike, units: str = "cm") -> Target:
    """A character asset, or the skeleton of a BVH / USD motion file, as a retargeting target."""
    path = Path(path)
    if not path.is_file():
        raise InputError("no such file", path)
    suffix = path.suffix.lower()
    if suffix in (".gltf", ".glb"):
        raise InputError("a glTF file is not a character asset yet: import it first (impress character import "
                         f"{path.name} -o {path.stem}.usda) and retarget --to the .usda", path)
    if suffix not in USD_SUFFIXES:
        from impress.characters.model import rest_pose

        motion = load_motion(path, units=units)
        return Target(rest_pose(motion.skeleton, fps=motion.fps, metadata=motion.metadata), motion, False, path)
    from impress.usd.character import is_character, read_rest

    rest, _ = read_rest(path)
    character = is_character(path)
    motion = None
    if not character:
        motion = load_motion(path)
    return Target(rest, motion, character, path)


def joint_map(source: Motion, target: Target, map_path: str | os.PathLike | None, source_label: str) -> dict[str, str]:
    """The map from MAP.toml (checked), or the automatic match of the two skeletons."""
    if map_path is not None:
        return read_map(map_path, target.rest.skeleton, source.skeleton, str(target.path), source_label)
    natural = target.motion if target.motion is not None else target.rest
    mapping = match_joints(target.rest.skeleton, source.skeleton, natural.world_positions()[0],
                           source.world_positions()[0])
    if not mapping:
        raise InputError(f"no joints of {source_label} could be matched to {target.path} automatically; give "
                         "--map MAP.toml ([joints] table of \"TARGET JOINT\" = \"SOURCE JOINT\" lines)")
    return mapping


def retarget_files(motion_path: str | os.PathLike, target_path: str | os.PathLike, output: str | os.PathLike, *,
                   map_path: str | os.PathLike | None = None, units: str = "cm", target_units: str | None = None,
                   name: str | None = None) -> dict:
    """Retarget the motion in `motion_path` onto `target_path` and write `output` (.usdc/.usda) and
    OUT.map.toml beside it (unless `map_path` is that file: the map given is left as it is). Returns facts for the
    summary: frames, fps, leg_ratio, map, map_path..."""
    output = Path(output)
    if output.suffix not in (".usda", ".usdc", ".usd"):
        raise InputError(f"output must end in .usdc or .usda, not {output.suffix or 'nothing'!r}", output)
    source = load_motion(motion_path, units=units)
    source_rest = None
    if Path(motion_path).suffix.lower() in USD_SUFFIXES:  # a USD skeleton's rest pose is its restTransforms
        from impress.usd.character import read_rest

        source_rest = read_rest(motion_path)[0]
    target = load_target(target_path, units=target_units or units)
    mapping = joint_map(source, target, map_path, str(motion_path))
    pl = plan(source, target.rest, mapping, source_rest=source_rest, target_motion=target.motion)
    out = retarget(source, target.rest, mapping, prepared=pl)
    if target.character:
        from impress.usd.character import write_animated

        write_animated(target.path, out, output, name=name)
    else:
        from impress.usd.skel import write_capture_layer

        write_capture_layer(out, output, name=name)
    mp = map_path_for(output)
    if map_path is not None and _same_file(map_path, mp):
        pass  # the map given is the one beside OUT (edited and passed back): it is an input, left as it is
    else:
        write_map(mp, mapping, target.rest.skeleton, str(target.path), str(motion_path))
    tsk = target.rest.skeleton
    return {"output": str(output), "frames": out.num_frames, "fps": out.fps, "leg_ratio": pl.leg_ratio,
            "mapped": len(mapping), "target_joints": tsk.num_joints, "map_path": str(mp),
            "map": map_text(mapping, tsk, str(target.path), str(motion_path)), "reference_poses": pl.reference,
            "character": target.character, "unmapped": [n for n in tsk.names if n not in mapping]}


def _same_file(a: str | os.PathLike, b: str | os.PathLike) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


def rest_of(path: str | os.PathLike, motion: Motion) -> Motion:
    """The rest pose of a motion file's skeleton: a USD Skeleton's restTransforms, a BVH's zero pose."""
    from impress.characters.model import rest_pose

    if Path(path).suffix.lower() in USD_SUFFIXES:
        from impress.usd.character import read_rest

        rest = read_rest(path)[0]
        if rest.skeleton.same_topology(motion.skeleton):
            return rest_pose(motion.skeleton, rest.rotations[0], motion.fps)
    return rest_pose(motion.skeleton, fps=motion.fps)


def onto_standard(motion: Motion, standard: Motion, source_label: str, standard_label: str,
                  map_path: str | os.PathLike | None = None, *, source_path: str | os.PathLike | None = None,
                  standard_path: str | os.PathLike | None = None) -> Motion:
    """`motion` as is when it has the standard's skeleton, else retargeted onto it (MAP.toml, or the
    automatic match); InputError naming `source_label` and the standard joints left unmatched. The paths
    give the skeletons' rest poses (a USD layer's restTransforms)."""
    if motion.skeleton.same_topology(standard.skeleton):
        return motion
    mapping = None
    if map_path is not None:
        mapping = read_map(map_path, standard.skeleton, motion.skeleton, standard_label, source_label)
    std_rest = rest_of(standard_path, standard) if standard_path is not None else None
    src_rest = rest_of(source_path, motion) if source_path is not None else None
    out, _, missing = conform(motion, standard, mapping, std_rest, src_rest)
    if out is None:
        shown = ", ".join(missing[:8]) + (f" and {len(missing) - 8} more" if len(missing) > 8 else "")
        raise InputError(f"skeleton differs from the standard's ({motion.skeleton.num_joints} joints vs "
                         f"{standard.skeleton.num_joints}) and these joints of the standard {standard_label} have no "
                         f"match in it: {shown}; give --map MAP.toml ([joints] \"STANDARD JOINT\" = \"ITS JOINT\" "
                         "lines) to retarget it", source_label)
    return out


__all__ = ["Target", "joint_map", "load_target", "onto_standard", "rest_of", "retarget_files"]

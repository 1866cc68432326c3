"""Joint maps: MAP.toml, one table `[joints]` of `"TARGET JOINT" = "SOURCE JOINT"` lines, names as the
files spell them:

    # impress joint map: target joint = source joint
    [joints]
    "mixamorig:LeftArm" = "UpperArm_L"
    "leg_joint_L_1" = "UpperLeg_L"

`read_map` checks every line against both skeletons before anything is retargeted (a name neither file
has is one line naming the map file and the key); `write_map` writes the map that was used, with the
target joints it leaves out listed as comments, for the user to edit and pass back with --map.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from impress.atomic import write_text_atomic
from impress.errors import InputError, read_toml
from impress.motion import Skeleton


def _near(name: str, names: tuple[str, ...]) -> str:
    import difflib

    close = difflib.get_close_matches(name, names, n=3, cutoff=0.5)
    return f" (did you mean {', '.join(repr(c) for c in close)}?)" if close else ""


def read_map(path: str | os.PathLike, target: Skeleton, source: Skeleton, target_label: str = "the target",
             source_label: str = "the source") -> dict[str, str]:
    """The {target joint: source joint} pairs of MAP.toml, checked against both skeletons."""
    path = Path(path)
    doc = read_toml(path)
    extra = sorted(set(doc) - {"joints"})
    if extra:
        raise InputError(f"unknown table or key {extra[0]!r}; a joint map has one table, [joints]", path, extra[0])
    joints = doc.get("joints")
    if not isinstance(joints, dict) or not joints:
        raise InputError('no [joints] table of "TARGET JOINT" = "SOURCE JOINT" lines', path, "joints")
    out: dict[str, str] = {}
    for t, s in joints.items():
        key = f"joints.{json.dumps(t)}"
        if not isinstance(s, str):
            raise InputError(f"must be a source joint name (a string), got {s!r}", path, key)
        if t not in target.names:
            raise InputError(f"no joint {t!r} in {target_label}{_near(t, target.names)}", path, key)
        if s not in source.names:
            raise InputError(f"no joint {s!r} in {source_label}{_near(s, source.names)}", path, key)
        out[t] = s
    return out


MAP_HEADER = "# impress joint map: target joint = source joint"


def is_written_map(path: str | os.PathLike) -> bool:
    """Whether the file at `path` is a joint map that write_map wrote (its first line), so a later run may
    replace it."""
    try:
        with open(path, "rb") as fh:
            return fh.readline().decode("utf-8", "replace").startswith(MAP_HEADER)
    except OSError:
        return False


def map_text(mapping: dict[str, str], target: Skeleton, target_label: str = "", source_label: str = "") -> str:
    """MAP.toml text for `mapping` (target joints in skeleton order), the unmapped ones as comments."""
    lines = [f"{MAP_HEADER} (names as the files spell them)"]
    if target_label or source_label:
        lines.append(f"# target: {target_label}")
        lines.append(f"# source: {source_label}")
    lines.append("[joints]")
    for name in target.names:
        if name in mapping:
            lines.append(f"{json.dumps(name)} = {json.dumps(mapping[name])}")
    left = [n for n in target.names if n not in mapping]
    if left:
        lines.append("# not mapped (they keep their rest pose relative to their parent):")
        lines.extend(f"# {json.dumps(n)} = \"\"" for n in left)
    return "\n".join(lines) + "\n"


def write_map(path: str | os.PathLike, mapping: dict[str, str], target: Skeleton, target_label: str = "",
              source_label: str = "") -> Path:
    path = Path(path)
    write_text_atomic(path, map_text(mapping, target, target_label, source_label))
    return path


def map_path_for(out: str | os.PathLike) -> Path:
    """OUT.usdc -> OUT.map.toml beside it."""
    out = Path(out)
    return out.with_name(out.stem + ".map.toml")


__all__ = ["MAP_HEADER", "is_written_map", "map_path_for", "map_text", "read_map", "write_map"]

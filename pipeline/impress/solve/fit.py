"""Skeleton fit: bone lengths from the distances between solved joint centres (no tape measure), and the
rig's joint model (15 joints for the default rig) as a pipeline Skeleton with its DOF and limits.

Segment frames: each segment's frame is its sensor's frame turned by a fixed alignment so that, in the
reference pose that starts the calibration take, every segment frame is aligned with the transmitter
frame (`R_segment(t) = R_sensor(t) @ A`). The fitted skeleton's rest pose is therefore the reference
pose, its offsets are the bone vectors between joint centres in the parent segment's frame, and a
joint's rotation is the child segment's rotation relative to its parent's, decomposed on its DOF axes.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from impress.errors import InputError
from impress.formats.rig import AXES, Rig
from impress.motion import POSITION_CHANNELS, Skeleton


def root_point(rig: Rig, centres: Mapping[str, Mapping]) -> np.ndarray:
    """The root joint's position in the root segment's sensor frame: the midpoint of the `root_at`
    joints' centres (their parent side, which is the root segment), or the sensor's origin."""
    if not rig.root_at:
        return np.zeros(3)
    return np.mean([np.asarray(centres[n]["center_in_parent"], dtype=np.float64) for n in rig.root_at], axis=0)


def joint_positions_in_segments(rig: Rig, centres: Mapping[str, Mapping], root: np.ndarray) -> dict[str, dict]:
    """Per segment, the sensor-frame position of every joint on it: {segment: {joint: [3]}}."""
    out: dict[str, dict[str, np.ndarray]] = {s: {} for s in rig.segments}
    out[rig.root.child][rig.root.name] = root
    for j in rig.joints[1:]:
        c = centres[j.name]
        out[j.parent][j.name] = np.asarray(c["center_in_parent"], dtype=np.float64)
        out[j.child][j.name] = np.asarray(c["center_in_child"], dtype=np.float64)
    return out


def fit_skeleton(rig: Rig, centres: Mapping[str, Mapping], alignments: Mapping[str, np.ndarray],
                 root: np.ndarray | None = None) -> tuple[Skeleton, dict[str, float]]:
    """The rig's joint model with offsets from the solved centres, and the bone lengths.

    centres: joint -> {"center_in_parent", "center_in_child"} (sensor frames, metres); alignments:
    segment -> A [3,3] (R_segment = R_sensor @ A). Bones are named "<parent joint>-<joint>".
    """
    root = root_point(rig, centres) if root is None else np.asarray(root, dtype=np.float64)
    on_segment = joint_positions_in_segments(rig, centres, root)
    names = [j.name for j in rig.joints]
    parents, offsets, channels, limits = [], [], [], np.full((len(names), 3, 2), np.nan)
    bones: dict[str, float] = {}
    for k, j in enumerate(rig.joints):
        rot_channels = tuple(f"{a}rotation" for a in j.dof)
        if j.parent is None:
            parents.append(-1)
            offsets.append(np.zeros(3))
            channels.append(POSITION_CHANNELS + rot_channels)
        else:
            pj = rig.joint_moving(j.parent)
            seg = on_segment[j.parent]
            vec_sensor = seg[j.name] - seg[pj.name]
            offset = np.asarray(alignments[j.parent]).T @ vec_sensor  # segment frame
            length = float(np.linalg.norm(offset))
            if not np.isfinite(length):
                raise InputError(f"joint {j.name!r}: bone from {pj.name!r} has no finite length")
            parents.append(names.index(pj.name))
            offsets.append(offset)
            channels.append(rot_channels)
            bones[f"{pj.name}-{j.name}"] = length
        if j.limits is not None:
            for a, (lo, hi) in zip(j.dof, j.limits, strict=True):
                limits[k, AXES[a.lower()]] = (lo, hi)
    skeleton = Skeleton(names, np.array(parents), np.array(offsets), tuple(channels), limits)
    return skeleton, bones

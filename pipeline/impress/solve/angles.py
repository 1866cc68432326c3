"""Joint angles: the main take's sensor frames + the calibration -> a Motion of the fitted skeleton.

Per frame (vectorised over all frames): each segment's frame is its sensor's frame turned by the
calibration's alignment, in the calibration's world (Y up, facing +Z in the reference pose); a joint's
rotation is its child segment's rotation relative to its parent's, restricted to the joint's DOF (the
Euler decomposition on its axes with the dropped axes' angles set to zero); the root joint sits at its
solved centre in the root sensor's frame. Samples a sensor marked invalid (or NaN) are filled by
interpolating that sensor's pose between its neighbouring valid samples (slerp for rotations, linear
for positions, held at the ends), and every filled range is recorded in the Motion's metadata (`gaps`:
sensor -> [[first, end), ...]) so that nothing is invented silently.
"""

from __future__ import annotations

import numpy as np

from impress.errors import InputError
from impress.formats.take import Take
from impress.motion import Motion, Skeleton
from impress.rotations import euler_from_quat, matrix_from_quat, qslerp, quat_from_euler, quat_from_matrix


def gap_ranges(valid: np.ndarray) -> list[list[int]]:
    """[[first, end), ...] frame ranges where `valid` [F] is False."""
    v = np.concatenate([[True], np.asarray(valid, dtype=bool), [True]])
    d = np.diff(v.astype(np.int8))
    starts, ends = np.flatnonzero(d == -1), np.flatnonzero(d == 1)
    return [[int(a), int(b)] for a, b in zip(starts, ends, strict=True)]


def fill_gaps(rot: np.ndarray, pos: np.ndarray, valid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Fill invalid frames of one sensor's rotation [F,3,3] and position [F,3] by interpolation between the
    nearest valid frames (slerp / linear), holding the first and last valid values beyond the ends."""
    valid = np.asarray(valid, dtype=bool)
    if valid.all():
        return rot, pos
    good = np.flatnonzero(valid)
    bad = np.flatnonzero(~valid)
    rot, pos = rot.copy(), pos.copy()
    nxt = np.searchsorted(good, bad)
    i1 = good[np.minimum(nxt, len(good) - 1)]
    i0 = good[np.maximum(nxt - 1, 0)]
    span = np.maximum(i1 - i0, 1)
    frac = np.clip((bad - i0) / span, 0.0, 1.0)
    frac = np.where(i1 == i0, 0.0, frac)
    pos[bad] = pos[i0] + (pos[i1] - pos[i0]) * frac[:, None]
    rot[bad] = matrix_from_quat(qslerp(quat_from_matrix(rot[i0]), quat_from_matrix(rot[i1]), frac))
    return rot, pos


def restrict_dof(local: np.ndarray, dof: str, with_angles: bool = False):
    """Rotations [N,3,3] restricted to the intrinsic axes `dof` (e.g. 'XY'): the Euler decomposition in
    the order dof + the remaining axes, with the remaining angles dropped. Returns quaternions [N,4]
    (and, with_angles, the kept Euler angles [N,len(dof)] in radians)."""
    q = quat_from_matrix(local)
    rest = "".join(a for a in "XYZ" if a not in dof)
    if len(dof) == 3 and not with_angles:
        return q
    ang = euler_from_quat(q, (dof + rest)[:3], degrees=False)[:, : len(dof)]
    quats = q if len(dof) == 3 else quat_from_euler(ang, dof, degrees=False)
    return (quats, ang) if with_angles else quats


def solve_angles(
    take: Take,
    segments: dict[str, dict],
    skeleton: Skeleton,
    joints: list[tuple[str, str | None, str, str]],
    root_center: np.ndarray,
    source: str | None = None,
    world: np.ndarray | None = None,
) -> tuple[Motion, dict]:
    """The Motion of `skeleton` for `take`.

    segments: segment -> {"sensor": name, "alignment": 3x3}; joints: (joint, parent segment or None,
    child segment, dof) in skeleton order; root_center: the root joint in the root sensor's frame;
    world: world_from_transmitter [3,3] (default identity).
    Returns the Motion and facts for its metadata (gaps, limit violations)."""
    f = take.num_frames
    w = np.eye(3) if world is None else np.asarray(world, dtype=np.float64)
    seg_rot, seg_pos, gaps = {}, {}, {}
    for name, s in segments.items():
        if s["sensor"] not in take.sensors:
            raise InputError(f"segment {name!r}: the take has no sensor {s['sensor']!r} "
                             f"(it has {', '.join(take.sensors)})", source)
        k = take.sensor_index(s["sensor"])
        rot, pos = take.rotation[:, k], take.position[:, k]
        valid = take.valid[:, k] & np.isfinite(pos).all(-1) & np.isfinite(rot).all((-1, -2))
        if not valid.any():
            moved = [j[0] for j in joints if j[2] == name]
            raise InputError(f"joint {moved[0] if moved else '?'!r}: sensor {s['sensor']!r} (segment {name!r}) has "
                             "no valid samples in the take (it dropped out)", source)
        if not valid.all():
            gaps[s["sensor"]] = gap_ranges(valid)
            rot, pos = fill_gaps(np.where(valid[:, None, None], rot, np.eye(3)), np.where(valid[:, None], pos, 0.0),
                                 valid)
        turned = (rot.reshape(-1, 3) @ np.asarray(s["alignment"], dtype=np.float64)).reshape(f, 3, 3)
        seg_rot[name] = turned if world is None else np.matmul(w, turned)
        seg_pos[name] = pos if world is None else pos @ w.T
    quats = np.empty((f, len(joints), 4))
    root_seg = joints[0][2]
    # R_segment = W R_sensor A, so W R_sensor c = R_segment A^T c.
    root_pos = seg_pos[root_seg] + seg_rot[root_seg] @ (np.asarray(segments[root_seg]["alignment"]).T @ root_center)
    violations = {}
    limits = skeleton.limits
    for k, (name, parent, child, dof) in enumerate(joints):
        local = seg_rot[child] if parent is None else np.matmul(np.swapaxes(seg_rot[parent], -1, -2), seg_rot[child])
        check = limits is not None and parent is not None and bool(np.isfinite(limits[k]).any())
        if not check:
            quats[:, k] = restrict_dof(local, dof)
            continue
        quats[:, k], ang = restrict_dof(local, dof, with_angles=True)
        axes = ["XYZ".index(a) for a in dof]
        lo = np.where(np.isnan(limits[k, axes, 0]), -np.inf, limits[k, axes, 0])
        hi = np.where(np.isnan(limits[k, axes, 1]), np.inf, limits[k, axes, 1])
        out = ((ang < lo - 1e-9) | (ang > hi + 1e-9)).any(axis=1)
        if out.any():
            violations[name] = int(out.sum())
    motion = Motion.from_rotations(skeleton, take.fps, root_pos, quats)
    return motion, {"gaps": gaps, "limit_violations": violations}

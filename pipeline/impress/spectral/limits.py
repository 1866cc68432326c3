"""Joint limits: keep a synthesised (especially an extrapolated) motion inside the body's range.

Skeleton.limits holds, per joint and axis, bounds in radians on the rotation vector of the joint's
local rotation relative to the rest pose (NaN where a joint has no limit). Each out-of-range component
is clamped to its bound and counted, so that a blend can report how many samples it changed.
"""

from __future__ import annotations

import numpy as np

from impress.rotations import qexp, qlog


def clamp_to_limits(quats: np.ndarray, limits: np.ndarray | None) -> tuple[np.ndarray, int]:
    """[L,J,4] local rotations clamped to limits [J,3,2] -> (rotations, number of clamped samples), a
    sample being one rotation-vector component of one joint at one frame."""
    if limits is None:
        return quats, 0
    limits = np.asarray(limits, dtype=np.float64)
    joints = np.flatnonzero(np.isfinite(limits).any(axis=(1, 2)))
    if joints.size == 0:
        return quats, 0
    rv = qlog(quats[:, joints])
    lo = np.where(np.isnan(limits[joints, :, 0]), -np.inf, limits[joints, :, 0])
    hi = np.where(np.isnan(limits[joints, :, 1]), np.inf, limits[joints, :, 1])
    clipped = np.clip(rv, lo, hi)
    changed = clipped != rv
    count = int(changed.sum())
    if count == 0:
        return quats, 0
    out = quats.copy()
    rows = changed.any(axis=2)  # only the joints/frames that changed are rebuilt
    fr, jj = np.nonzero(rows)
    out[fr, joints[jj]] = qexp(clipped[fr, jj])
    return out, count

"""Joint rotations and translations as smooth real channels, and back.

A rotation becomes the rotation vector of the joint relative to its mean rotation over the selected
range (`log(mean^-1 q)`, impress.rotations' qlog): three smooth channels that never jump at +/-180
degrees as Euler angles do, and that are exactly inverted by `mean * exp(r)` (as long as a joint stays
within 180 degrees of its mean, which any approximately periodic motion does). Every joint's local
translation is three channels too (most are constant and cost nothing later), except that the
travelling root's horizontal position is replaced by its periodic residual after the per-cycle stride
is taken out (see spectra.py).

The "root" for travel and height is the first joint, in parents-first order, whose translation
actually moves (more than 1 mm over the motion): for Bandai files that is `Hips` (joint 0,
`joint_Root`, sits still at the origin), for CMU files it is joint 0. With no moving translation it
is joint 0 and nothing travels.
"""

from __future__ import annotations

import numpy as np

from impress.motion import Motion
from impress.rotations import qexp, qlog, qmul_matrix

MOVING_TRANSLATION_M = 1e-3
UP = (0.0, 1.0, 0.0)  # the up axis (USD upAxis Y): headings turn about it, heading 0 walks along +Z


def moving_root(motion: Motion) -> int:
    """Index of the first joint whose local translation moves by more than 1 mm (0 when none does)."""
    t = motion.translations
    if t.shape[0] == 0:
        return 0
    span = np.ptp(t.reshape(t.shape[0], -1), axis=0).reshape(-1, 3).max(axis=1)
    moving = np.flatnonzero(span > MOVING_TRANSLATION_M)
    return int(moving[0]) if moving.size else 0


def rotation_channels(quats: np.ndarray, mean: np.ndarray) -> np.ndarray:
    """[F,J,4] quats and [J,4] means -> [F,J,3] rotation vectors log(mean^-1 q), radians.

    mean^-1 q is a fixed linear map of q per joint (the left-multiplication matrix of mean^-1): one
    batched matmul to [J,4,F], whose rows are whole component arrays for the log."""
    return rotation_vectors(quats, mean).transpose(2, 0, 1)


def rotation_vectors(quats: np.ndarray, mean: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """rotation_channels channel-major: [F,J,4] quats and [J,4] means -> [J,3,F] (contiguous, or
    written into `out`)."""
    p = np.matmul(qmul_matrix(mean, inverse=True), quats.transpose(1, 2, 0))  # [J,4,F]
    return qlog(p, axis=1, out=out)


def rotations_from_channels(rotvec: np.ndarray, mean: np.ndarray) -> np.ndarray:
    """Inverse of rotation_channels: [L,J,3] rotation vectors and [J,4] means -> [L,J,4] quats."""
    return rotations_from_vectors(rotvec.transpose(1, 2, 0), mean)


def rotations_from_vectors(r: np.ndarray, mean: np.ndarray) -> np.ndarray:
    """Inverse of rotation_vectors: channel-major [J,3,L] rotation vectors and [J,4] means -> [L,J,4].

    exp(r) as whole component arrays [J,4,L], then mean * exp(r) as one batched matmul by the
    left-multiplication matrix of mean."""
    q = np.matmul(qmul_matrix(mean), qexp(r, axis=1))  # [J,4,L]
    return np.ascontiguousarray(q.transpose(2, 0, 1))


def heading_of(stride_xz: np.ndarray, min_stride: float = 0.02) -> float:
    """Heading (radians about +Y, 0 = +Z) of a per-cycle horizontal stride (x, z) in metres; 0 for a
    motion that travels less than `min_stride` per cycle (in place: no heading to speak of)."""
    x, z = float(stride_xz[0]), float(stride_xz[1])
    if np.hypot(x, z) < min_stride:
        return 0.0
    return float(np.arctan2(x, z))


def wrap_angle(a: np.ndarray | float) -> np.ndarray | float:
    """Angles wrapped to (-pi, pi]."""
    return np.pi - np.mod(np.pi - np.asarray(a), 2 * np.pi)

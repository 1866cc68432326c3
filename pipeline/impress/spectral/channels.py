"""Joint rotations and translations as smooth real channels, and back.

A rotation becomes the rotation vector of the joint relative to its mean rotation over the selected
range (`log(mean^-1 q)`): three smooth channels that never jump at +/-180 degrees as Euler angles do,
and that are exactly inverted by `mean * exp(r)` (as long as a joint stays within 180 degrees of its
mean, which any approximately periodic motion does). Every joint's local translation is three channels
too (most are constant and cost nothing later), except that the travelling root's horizontal position
is replaced by its periodic residual after the per-cycle stride is taken out (see spectra.py).

The "root" for travel and height is the first joint, in parents-first order, whose translation
actually moves (more than 1 mm over the motion): for Bandai files that is `Hips` (joint 0,
`joint_Root`, sits still at the origin), for CMU files it is joint 0. With no moving translation it
is joint 0 and nothing travels.
"""

from __future__ import annotations

import numpy as np

from impress.motion import Motion

MOVING_TRANSLATION_M = 1e-3


def moving_root(motion: Motion) -> int:
    """Index of the first joint whose local translation moves by more than 1 mm (0 when none does)."""
    t = motion.translations
    if t.shape[0] == 0:
        return 0
    span = np.ptp(t.reshape(t.shape[0], -1), axis=0).reshape(-1, 3).max(axis=1)
    moving = np.flatnonzero(span > MOVING_TRANSLATION_M)
    return int(moving[0]) if moving.size else 0


def mean_rotations(quats: np.ndarray, exact: bool = True) -> np.ndarray:
    """[F,J,4] unit quaternions -> [J,4] per-joint mean rotation: the chordal L2 mean, the principal
    eigenvector of sum q q^T, which is insensitive to the sign of each quaternion. With exact=False,
    the normalised sum of the quaternions turned into the first frame's hemisphere: the same to first
    order in the spread, for a reference rotation that only has to be central (about 3x cheaper)."""
    qt = quats.transpose(1, 0, 2)  # [J,F,4]
    if not exact:
        side = np.matmul(qt, quats[0][:, :, None])  # [J,F,1]: q . q_0
        np.copysign(1.0, side, out=side)
        mean = np.matmul(side.transpose(0, 2, 1), qt)[:, 0]  # [J,4]
        return mean / np.sqrt((mean * mean).sum(axis=1))[:, None]
    m = np.matmul(qt.transpose(0, 2, 1), qt)  # [J,4,4] (a batched matmul: einsum is ~5x slower here)
    _, vecs = np.linalg.eigh(m)
    mean = vecs[..., -1]
    # Same hemisphere as the first frame, for readable output (the rotation is the same either way).
    sign = np.sign(np.einsum("ji,ji->j", mean, quats[0]))
    return mean * np.where(sign == 0, 1.0, sign)[:, None]


def qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of quaternions in scipy (x, y, z, w) order, broadcasting: rotation a then b in
    the sense (a * b).apply(v) = a.apply(b.apply(v)). Plain numpy: ~10x faster than scipy's Rotation
    on the few thousand quaternions of a blend."""
    ax, ay, az, aw = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bx, by, bz, bw = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    return np.stack(
        [
            aw * bx + bw * ax + ay * bz - az * by,
            aw * by + bw * ay + az * bx - ax * bz,
            aw * bz + bw * az + ax * by - ay * bx,
            aw * bw - ax * bx - ay * by - az * bz,
        ],
        axis=-1,
    )


def qconj(q: np.ndarray) -> np.ndarray:
    """Inverse of a unit quaternion."""
    return q * np.array([-1.0, -1.0, -1.0, 1.0])


def _log_scale(x: np.ndarray, y: np.ndarray, z: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Components of unit quaternions -> the factor that turns their vector parts into rotation vectors
    (angle in [0, pi]); the arithmetic on whole component arrays (numpy is slow on a trailing axis of
    length 1, 3 or 4)."""
    n = x * x
    n += y * y
    n += z * z
    np.sqrt(n, out=n)
    # angle / |v| = 2 atan2(|v|, |w|) / |v|, whose limit 2 / |w| at |v| -> 0 atan2 keeps to the last
    # bit for any |v| > 0 (and at |v| = 0 the vector is 0 whatever the scale). q and -q are one
    # rotation: the one with w >= 0, so the scale takes w's sign.
    scale = np.arctan2(n, np.abs(w))
    scale *= 2.0
    scale /= np.maximum(n, 1e-300, out=n)
    np.copysign(scale, w, out=scale)
    return scale


def _log_parts(x: np.ndarray, y: np.ndarray, z: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, ...]:
    """Components of unit quaternions -> components of their rotation vectors."""
    scale = _log_scale(x, y, z, w)
    return x * scale, y * scale, z * scale


def qlog(q: np.ndarray) -> np.ndarray:
    """Unit quaternions [...,4] -> rotation vectors [...,3] (angle in [0, pi], radians)."""
    return np.stack(_log_parts(q[..., 0], q[..., 1], q[..., 2], q[..., 3]), axis=-1)


# The left-multiplication matrix of a conjugate quaternion a* (a = x, y, z, w): row i, column k holds
# _LEFT_SIGN[i, k] * a[_LEFT_INDEX[i, k]], the coefficient of q_k in (a* q)_i of qmul.
_LEFT_INDEX = np.array([[3, 2, 1, 0], [2, 3, 0, 1], [1, 0, 3, 2], [0, 1, 2, 3]])
_LEFT_SIGN = np.array(
    [[1.0, -1.0, 1.0, 1.0], [1.0, 1.0, -1.0, 1.0], [-1.0, 1.0, 1.0, 1.0], [-1.0, -1.0, -1.0, 1.0]]
) * np.array([-1.0, -1.0, -1.0, 1.0])[_LEFT_INDEX]


def _left_of_inverse(q: np.ndarray) -> np.ndarray:
    """[...,4] unit quaternions -> [...,4,4] matrices L with (q^-1 p)_i = sum_k L[i,k] p_k (qmul's product)."""
    return q[..., _LEFT_INDEX] * _LEFT_SIGN


def rotation_channels(quats: np.ndarray, mean: np.ndarray) -> np.ndarray:
    """[F,J,4] quats and [J,4] means -> [F,J,3] rotation vectors log(mean^-1 q), radians.

    mean^-1 q is a fixed linear map of q per joint (the left-multiplication matrix of mean^-1): one
    batched matmul to [J,4,F], whose rows are whole component arrays for the log."""
    return rotation_vectors(quats, mean).transpose(2, 0, 1)


def rotation_vectors(quats: np.ndarray, mean: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """rotation_channels channel-major: [F,J,4] quats and [J,4] means -> [J,3,F] (contiguous, or
    written into `out`)."""
    p = np.matmul(_left_of_inverse(mean), quats.transpose(1, 2, 0))  # [J,4,F]
    scale = _log_scale(p[:, 0], p[:, 1], p[:, 2], p[:, 3])
    return np.multiply(p[:, :3], scale[:, None], out=out)


def rotations_from_channels(rotvec: np.ndarray, mean: np.ndarray) -> np.ndarray:
    """Inverse of rotation_channels: [L,J,3] rotation vectors and [J,4] means -> [L,J,4] quats."""
    return rotations_from_vectors(rotvec.transpose(1, 2, 0), mean)


def rotations_from_vectors(r: np.ndarray, mean: np.ndarray) -> np.ndarray:
    """Inverse of rotation_vectors: channel-major [J,3,L] rotation vectors and [J,4] means -> [L,J,4].

    exp(r) as whole component arrays [J,4,L], then mean * exp(r) as one batched matmul by the
    left-multiplication matrix of mean (that of the inverse of mean^-1)."""
    rx, ry, rz = r[:, 0], r[:, 1], r[:, 2]
    half = rx * rx
    half += ry * ry
    half += rz * rz
    np.sqrt(half, out=half)
    half *= 0.5  # half the angle
    e = np.empty((r.shape[0], 4, r.shape[2]))
    np.cos(half, out=e[:, 3])
    # sin(a/2) / a (-> 1/2 as a -> 0, to the last bit for any a > 0; at a = 0 the vector is 0 anyway)
    scale = np.sin(half)
    scale /= np.maximum(half, 1e-300, out=half)
    scale *= 0.5
    np.multiply(r, scale[:, None], out=e[:, :3])
    q = np.matmul(_left_of_inverse(qconj(mean)), e)  # [J,4,L]
    return np.ascontiguousarray(q.transpose(2, 0, 1))


def yaw_quaternion(theta: float) -> np.ndarray:
    """Rotation by `theta` radians about +Y (the up axis) as a quaternion (x, y, z, w): heading 0 walks
    along +Z."""
    return np.array([0.0, np.sin(theta / 2), 0.0, np.cos(theta / 2)])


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

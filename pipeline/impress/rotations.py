"""Rotation maths, in one place for every stage: quaternion products, logs and exps, slerp and means,
Euler angles, rotation matrices.

Conventions:

* Quaternions are unit quaternions in scipy's (x, y, z, w) order, on a trailing axis of length 4 (or
  on `axis` where a function takes one), broadcasting over any leading axes. q and -q are the same
  rotation; functions that return one pick the sign their docstring says.
* `qmul(a, b)` is the rotation a after b: qmul(a, b) applied to v = a applied to (b applied to v),
  scipy's `a * b`.
* Rotation matrices R [..., 3, 3] act on column vectors (v' = R @ v).
* Euler orders are strings of axis letters, intrinsic as BVH uses them: "ZXY" is Rz @ Rx @ Ry (a BVH
  joint's rotation channels in file order; scipy's uppercase "ZXY"). One to three axes; angles in
  degrees unless `degrees=False`.
* Rotation vectors (axis times angle, radians) are the log chart: `qlog` / `qexp`.

Everything is numpy on whole arrays: scipy's Rotation costs about 1 us per rotation for products and
from_euler (a 30,000-frame take of 31 joints is a second), and `import scipy.spatial` about 0.4 s of
a command's start, so scipy is imported only inside `euler_from_quat` (its as_euler is the reference
decomposition and is fast). tests/test_rotations.py holds every function to scipy.
"""

from __future__ import annotations

import numpy as np

IDENTITY = np.array([0.0, 0.0, 0.0, 1.0])


# ---- quaternion algebra ---------------------------------------------------------------------------
def qmul(a: np.ndarray, b: np.ndarray, axis: int = -1) -> np.ndarray:
    """Hamilton product of quaternions (x, y, z, w), broadcasting: the rotation a after b (scipy's
    a * b), the components on `axis` (component-major arrays, axis=0, make every term a contiguous
    plane). Plain numpy: ~10x faster than scipy's Rotation on the few thousand quaternions of a blend."""
    if axis == -1:
        ax, ay, az, aw = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
        bx, by, bz, bw = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    else:
        ax, ay, az, aw = (a[_at(axis % a.ndim, k)] for k in range(4))
        bx, by, bz, bw = (b[_at(axis % b.ndim, k)] for k in range(4))
    return np.stack(
        [
            aw * bx + bw * ax + ay * bz - az * by,
            aw * by + bw * ay + az * bx - ax * bz,
            aw * bz + bw * az + ax * by - ay * bx,
            aw * bw - ax * bx - ay * by - az * bz,
        ],
        axis=axis,
    )


def qrotate(q: np.ndarray, v: np.ndarray, axis: int = -1) -> np.ndarray:
    """Vectors v turned by unit quaternions q, broadcasting (scipy's Rotation.apply): v + w t + u x t with
    t = 2 u x v, u the vector part; whole component arrays, no matrices. The components (4 of q, 3 of v)
    lie on `axis` of both."""
    ux, uy, uz, w = (q[_at(axis % q.ndim, k)] for k in range(4))
    vx, vy, vz = (v[_at(axis % v.ndim, k)] for k in range(3))
    tx = 2.0 * (uy * vz - uz * vy)
    ty = 2.0 * (uz * vx - ux * vz)
    tz = 2.0 * (ux * vy - uy * vx)
    return np.stack([vx + w * tx + (uy * tz - uz * ty), vy + w * ty + (uz * tx - ux * tz),
                     vz + w * tz + (ux * ty - uy * tx)], axis=axis)


def qconj(q: np.ndarray) -> np.ndarray:
    """Conjugate: the inverse of a unit quaternion."""
    return q * np.array([-1.0, -1.0, -1.0, 1.0])


# Row i, column k of the left-multiplication matrix of a (x, y, z, w) is _LEFT_SIGN[i, k] *
# a[_LEFT_INDEX[i, k]]: the coefficient of p_k in (a p)_i of qmul.
_LEFT_INDEX = np.array([[3, 2, 1, 0], [2, 3, 0, 1], [1, 0, 3, 2], [0, 1, 2, 3]])
_LEFT_SIGN = np.array([[1.0, -1.0, 1.0, 1.0], [1.0, 1.0, -1.0, 1.0], [-1.0, 1.0, 1.0, 1.0], [-1.0, -1.0, -1.0, 1.0]])


_LEFT_SIGN_OF_INVERSE = _LEFT_SIGN * np.array([-1.0, -1.0, -1.0, 1.0])[_LEFT_INDEX]


def qmul_matrix(a: np.ndarray, inverse: bool = False) -> np.ndarray:
    """[...,4] quaternions -> [...,4,4] matrices L with qmul(a, p) = L @ p (with `inverse`, of a's
    inverse: qmul(qconj(a), p) = L @ p): a product by a fixed a as one batched matmul over many p laid
    out component-major (rows that are whole arrays)."""
    return a[..., _LEFT_INDEX] * (_LEFT_SIGN_OF_INVERSE if inverse else _LEFT_SIGN)


def _at(axis: int, k: int | slice | None) -> tuple:
    """The index of k on `axis` (a[_at(axis, k)] is a view; k = None inserts an axis there)."""
    return (slice(None),) * axis + (k,)


def _log_scale(x: np.ndarray, y: np.ndarray, z: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Components of unit quaternions -> the factor that turns their vector parts into rotation vectors
    (angle in [0, pi]); arithmetic on whole component arrays (numpy is slow on a trailing axis of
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


def qlog(q: np.ndarray, axis: int = -1, out: np.ndarray | None = None) -> np.ndarray:
    """Unit quaternions -> rotation vectors (axis x angle, angle in [0, pi] radians: of q and -q the
    shorter way), the components on `axis` (4 in, 3 out; written into `out` when given)."""
    q = np.asarray(q, dtype=np.float64)
    if q.ndim == 1:
        return qlog(q[None], out=None if out is None else out[None])[0]
    axis %= q.ndim
    scale = _log_scale(q[_at(axis, 0)], q[_at(axis, 1)], q[_at(axis, 2)], q[_at(axis, 3)])
    return np.multiply(q[_at(axis, slice(0, 3))], scale[_at(axis, None)], out=out)


def qexp(r: np.ndarray, axis: int = -1) -> np.ndarray:
    """Rotation vectors (radians) -> unit quaternions (w = cos(angle / 2): w >= 0 for angles up to pi),
    the components on `axis` (3 in, 4 out). Inverse of qlog for angles up to pi."""
    r = np.asarray(r, dtype=np.float64)
    if r.ndim == 1:
        return qexp(r[None])[0]
    axis %= r.ndim
    rx, ry, rz = r[_at(axis, 0)], r[_at(axis, 1)], r[_at(axis, 2)]
    half = rx * rx
    half += ry * ry
    half += rz * rz
    np.sqrt(half, out=half)
    half *= 0.5  # half the angle
    shape = list(r.shape)
    shape[axis] = 4
    e = np.empty(shape)
    np.cos(half, out=e[_at(axis, 3)])
    # sin(a/2) / a (-> 1/2 as a -> 0, to the last bit for any a > 0; at a = 0 the vector is 0 anyway)
    scale = np.sin(half)
    scale /= np.maximum(half, 1e-300, out=half)
    scale *= 0.5
    np.multiply(r, scale[_at(axis, None)], out=e[_at(axis, slice(0, 3))])
    return e


def quat_from_axis_angle(axis: np.ndarray | tuple[float, float, float], angle: float) -> np.ndarray:
    """One rotation by `angle` radians about the unit vector `axis` -> [4] (x, y, z, w); scalar
    arithmetic, for the single rotations of a heading and the like (arrays of rotation vectors: qexp)."""
    s = np.sin(angle / 2)
    return np.array([axis[0] * s, axis[1] * s, axis[2] * s, np.cos(angle / 2)])


def qslerp(q0: np.ndarray, q1: np.ndarray, t: np.ndarray | float) -> np.ndarray:
    """Spherical linear interpolation from q0 (t = 0) to q1 (t = 1) the shorter way, broadcasting
    (t over the quaternions' leading axes): q0 exp(t log(q0^-1 q1)). The result keeps q0's sign."""
    step = qlog(qmul(qconj(q0), q1))
    step *= np.asarray(t, dtype=np.float64)[..., None]
    return qmul(q0, qexp(step))


def qcanonical(q: np.ndarray) -> np.ndarray:
    """The same rotations with a non-negative real part (stable signs for storage and comparison)."""
    return np.where(q[..., 3:4] < 0, -q, q)


def qangle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle (radians, in [0, pi]) of the rotation between unit quaternions a and b, broadcasting."""
    return 2 * np.arccos(np.clip(np.abs((a * b).sum(-1)), -1, 1))


def qmean(quats: np.ndarray, exact: bool = True) -> np.ndarray:
    """[F,J,4] unit quaternions -> [J,4] per-joint mean rotation ([F,4] -> [4]): the chordal L2 mean
    (scipy's Rotation.mean), the principal eigenvector of sum q q^T, which is insensitive to the sign
    of each quaternion; returned in the first frame's hemisphere. With exact=False, the normalised
    sum of the quaternions turned into the first frame's hemisphere: the same to first order in the
    spread, for a reference rotation that only has to be central (about 3x cheaper)."""
    if quats.ndim == 2:
        return qmean(quats[:, None], exact)[0]
    qt = quats.transpose(1, 0, 2)  # [J,F,4]
    if not exact:
        side = np.matmul(qt, quats[0][:, :, None])  # [J,F,1]: q . q_0
        np.copysign(1.0, side, out=side)
        mean = np.matmul(side.transpose(0, 2, 1), qt)[:, 0]  # [J,4]
        return mean / np.sqrt((mean * mean).sum(axis=1))[:, None]
    m = np.matmul(qt.transpose(0, 2, 1), qt)  # [J,4,4] (a batched matmul: einsum is ~5x slower here)
    _, vecs = np.linalg.eigh(m)
    mean = vecs[..., -1]
    sign = np.sign(np.einsum("ji,ji->j", mean, quats[0]))
    return mean * np.where(sign == 0, 1.0, sign)[:, None]


# ---- component planes ----------------------------------------------------------------------------
# The same algebra on quaternions laid out component-first ([4, N]: four contiguous rows x, y, z, w) and
# vectors [3, N]: whole-array arithmetic on rows, no trailing axes of length 3 or 4 and no 3x3 matrix
# stacks, which numpy multiplies slowly. Retargeting a 30,000-frame take works on these.
def qmul_planes(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """qmul on [4, ...] planes (a after b)."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return np.stack([aw * bx + bw * ax + ay * bz - az * by, aw * by + bw * ay + az * bx - ax * bz,
                     aw * bz + bw * az + ax * by - ay * bx, aw * bw - ax * bx - ay * by - az * bz])


def qconj_planes(q: np.ndarray) -> np.ndarray:
    return np.stack([-q[0], -q[1], -q[2], q[3]])


def qrotate_planes(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Vectors v [3, ...] rotated by unit quaternions q [4, ...] (broadcasting): v + 2w (u x v) + 2 u x (u x v)."""
    x, y, z, w = q
    vx, vy, vz = v
    cx, cy, cz = y * vz - z * vy, z * vx - x * vz, x * vy - y * vx  # u x v
    return np.stack([vx + 2.0 * (w * cx + y * cz - z * cy), vy + 2.0 * (w * cy + z * cx - x * cz),
                     vz + 2.0 * (w * cz + x * cy - y * cx)])


def qbetween_planes(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """[4, ...] the smallest rotations taking unit vectors a [3, ...] onto unit vectors b (a half turn
    about an axis square to a where b = -a)."""
    ax, ay, az = a
    bx, by, bz = b
    w = 1.0 + ax * bx + ay * by + az * bz
    q = np.stack([ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx, w])
    flip = w < 1e-10
    if np.any(flip):  # opposite directions: any axis square to a
        other = np.where(np.abs(ax) < 0.9, 1.0, 0.0), np.where(np.abs(ax) < 0.9, 0.0, 1.0)
        perp = np.stack([ay * 0.0 - az * other[1], az * other[0], ax * other[1] - ay * other[0]])
        perp = perp / np.sqrt((perp * perp).sum(axis=0))
        q = np.where(flip, np.concatenate([perp, np.zeros((1,) + w.shape)]), q)
    return q / np.sqrt((q * q).sum(axis=0))


# ---- Euler angles -----------------------------------------------------------------------------------
def quat_from_euler(angles: np.ndarray, order: str, degrees: bool = True) -> np.ndarray:
    """[..., k] Euler angles applied in intrinsic `order` (k axis letters: 'ZXY' means Rz @ Rx @ Ry, a
    BVH joint's channel order) -> [..., 4] unit quaternions (x, y, z, w); '' gives identities.

    numpy rather than Rotation.from_euler: scipy 1.17's from_euler costs about 1 us per rotation here
    (1.0 s for a 30,000-frame, 31-joint take), this about 0.05 s."""
    angles = np.asarray(angles, dtype=np.float64)
    lead = angles.shape[:-1]
    angles = angles.reshape(-1, angles.shape[-1]) if angles.ndim != 2 else angles
    n = angles.shape[0]
    if not order:
        return np.tile(IDENTITY, (n, 1)).reshape(lead + (4,))
    half = (np.deg2rad(angles) if degrees else angles).T * 0.5  # [k, N]
    c, s = np.cos(half), np.sin(half)
    axes = ["XYZ".index(a) for a in order.upper()]
    comp = [np.zeros(n), np.zeros(n), np.zeros(n), c[0]]  # x, y, z, w as whole vectors
    comp[axes[0]] = s[0]
    for k, a in enumerate(axes[1:], start=1):
        # q <- q (c + s e_a) = c q + s (q e_a), where q e_a is a signed permutation of q's components
        x, y, z, w = comp
        if a == 0:
            qe = (w, z, -y, -x)
        elif a == 1:
            qe = (-z, w, x, -y)
        else:
            qe = (y, -x, w, -z)
        comp = [c[k] * comp[i] + s[k] * qe[i] for i in range(4)]
    out = np.empty((n, 4))
    for i in range(4):
        out[:, i] = comp[i]
    return out.reshape(lead + (4,))


def euler_from_quat(quats: np.ndarray, order: str, degrees: bool = True, unwrap: bool = False) -> np.ndarray:
    """[N,4] quaternions -> [N,k] Euler angles for intrinsic `order` (inverse of quat_from_euler).

    Three axes: scipy's decomposition (the middle angle in [-90, 90] degrees for Tait-Bryan orders,
    [0, 180] for proper Euler orders). Fewer axes: the rotation is taken to be about those axes only
    (a BVH joint with fewer rotation channels), read through a full order that starts with them, and
    of the two solutions the one whose unused trailing angle is zero is kept. unwrap: no jumps between
    successive rows beyond what the rotation itself does (angles unwrapped over the first axis)."""
    quats = np.asarray(quats, dtype=np.float64)
    if not order:
        return np.zeros((quats.shape[0], 0))
    from scipy.spatial.transform import Rotation

    rot = Rotation.from_quat(quats)
    upper = order.upper()
    if len(order) == 3:
        ang = rot.as_euler(upper, degrees=degrees)
        if unwrap:
            ang = np.rad2deg(np.unwrap(np.deg2rad(ang), axis=0)) if degrees else np.unwrap(ang, axis=0)
        return ang
    # Of the two Tait-Bryan solutions (a, b, c) and (a + 180, 180 - b, c - 180), keep the one whose
    # unused trailing angle is zero.
    rest = "".join(a for a in "XYZ" if a not in upper)
    full = rot.as_euler((upper + rest)[:3], degrees=True)
    flip = np.abs(full[:, 2]) > 90.0
    full[flip, 0] += 180.0
    full[flip, 1] = 180.0 - full[flip, 1]
    full = (full + 180.0) % 360.0 - 180.0
    ang = full[:, : len(order)]
    if unwrap:
        ang = np.rad2deg(np.unwrap(np.deg2rad(ang), axis=0))
    return ang if degrees else np.deg2rad(ang)


# ---- rotation matrices ----------------------------------------------------------------------------
def matrix_from_quat(q: np.ndarray) -> np.ndarray:
    """[...,4] quaternions (x, y, z, w; normalised first, as scipy's from_quat does) -> [...,3,3]
    rotation matrices: scipy's as_matrix, the same arithmetic on whole component arrays."""
    q = np.asarray(q, dtype=np.float64)
    x, y, z, w = np.ascontiguousarray(q.reshape(-1, 4).T)  # component planes
    norm = np.sqrt(x * x + y * y + z * z + w * w)
    x, y, z, w = x / norm, y / norm, z / norm, w / norm
    x2, y2, z2, w2 = x * x, y * y, z * z, w * w
    xy, zw, xz, yw, yz, xw = x * y, z * w, x * z, y * w, y * z, x * w
    m = np.empty((9, len(x)))
    m[0] = x2 - y2 - z2 + w2
    m[1] = 2 * (xy - zw)
    m[2] = 2 * (xz + yw)
    m[3] = 2 * (xy + zw)
    m[4] = -x2 + y2 - z2 + w2
    m[5] = 2 * (yz - xw)
    m[6] = 2 * (xz - yw)
    m[7] = 2 * (yz + xw)
    m[8] = -x2 - y2 + z2 + w2
    return np.ascontiguousarray(m.T).reshape(q.shape[:-1] + (3, 3))


def quat_from_matrix(m: np.ndarray) -> np.ndarray:
    """Rotation matrices [...,3,3] -> unit quaternions [...,4] (x, y, z, w), vectorised (Shepperd's
    method: each row from the largest of w, x, y, z). Several times faster than Rotation.from_matrix,
    which also re-orthogonalises; give it rotations (see orthonormalize)."""
    m = np.asarray(m, dtype=np.float64)
    lead = m.shape[:-2]
    m = m.reshape(-1, 3, 3)
    m00, m11, m22 = m[:, 0, 0], m[:, 1, 1], m[:, 2, 2]
    trace = m00 + m11 + m22
    choice = np.argmax(np.stack([m00, m11, m22, trace], axis=1), axis=1)
    q = np.empty((len(m), 4))
    for c in range(4):
        idx = np.flatnonzero(choice == c)
        if not idx.size:
            continue
        r = m[idx]
        if c == 3:
            w = np.sqrt(np.maximum(1.0 + trace[idx], 0.0)) / 2
            q[idx] = np.stack([(r[:, 2, 1] - r[:, 1, 2]), (r[:, 0, 2] - r[:, 2, 0]), (r[:, 1, 0] - r[:, 0, 1]),
                               4 * w * w], axis=1) / (4 * w)[:, None]
        else:
            i, j, k = c, (c + 1) % 3, (c + 2) % 3
            big = np.sqrt(np.maximum(1.0 + r[:, i, i] - r[:, j, j] - r[:, k, k], 0.0)) / 2
            out = np.empty((len(idx), 4))
            out[:, i] = 4 * big * big
            out[:, j] = r[:, j, i] + r[:, i, j]
            out[:, k] = r[:, k, i] + r[:, i, k]
            out[:, 3] = r[:, k, j] - r[:, j, k]
            q[idx] = out / (4 * big)[:, None]
    return (q / np.linalg.norm(q, axis=1, keepdims=True)).reshape(lead + (4,))


def matrix_from_euler(angles: np.ndarray, order: str, degrees: bool = True) -> np.ndarray:
    """[..., k] Euler angles in intrinsic `order` -> [..., 3, 3] rotation matrices ('ZYX': Rz @ Ry @ Rx)."""
    return matrix_from_quat(quat_from_euler(angles, order, degrees))


def turn_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation [3,3] taking unit vector a onto unit vector b (a half turn about an axis
    square to a when b = -a)."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    v, c = np.cross(a, b), float(a @ b)
    if np.linalg.norm(v) < 1e-12:
        if c > 0:
            return np.eye(3)
        axis = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
        return matrix_from_quat(qexp(np.pi * axis / np.linalg.norm(axis)))
    return matrix_from_quat(qexp(v / np.linalg.norm(v) * np.arctan2(np.linalg.norm(v), c)))


def matrix_angle(m: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """[N] angles (radians) of the rotations between matrices m [N,3,3] and one rotation ref [3,3]:
    arccos((trace(ref^T m) - 1) / 2)."""
    cos = (m.reshape(len(m), 9) @ ref.reshape(9) - 1.0) / 2.0
    return np.arccos(np.clip(cos, -1.0, 1.0))


def matrix_mean(m: np.ndarray) -> np.ndarray:
    """The chordal L2 mean of rotation matrices m [N,3,3] in the matrix embedding: the rotation nearest
    (Frobenius) to their arithmetic mean, by SVD."""
    u, _, vt = np.linalg.svd(m.mean(axis=0))
    return u @ np.diag([1.0, 1.0, np.linalg.det(u @ vt)]) @ vt


def orthonormalize(m: np.ndarray, iterations: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """Nearest rotations to nearly orthogonal matrices [N,3,3] by Newton-Schulz polar iteration,
    X <- X (3I - X^T X) / 2, which converges quadratically from a quantised rotation (error 1e-4 ->
    1e-8 -> 1e-16). Computed on [3,3,N] component planes, far cheaper than einsum or a batched SVD.
    ok[N] is False where the input was no rotation (not orthogonal to 1e-6 after the iterations, a
    reflection, or more than 0.05 from the result in any entry)."""
    n = len(m)
    if n == 0:
        return np.zeros((0, 3, 3)), np.zeros(0, bool)
    x0 = np.ascontiguousarray(np.moveaxis(m, 0, -1))  # [3,3,N]: nine contiguous planes
    x = x0
    three_i = 3.0 * np.eye(3)
    for _ in range(iterations):
        b = -_mul_planes(x.transpose(1, 0, 2), x)
        for i in range(3):
            b[i, i] += three_i[i, i]
        x = 0.5 * _mul_planes(x, b)
    xtx = _mul_planes(x.transpose(1, 0, 2), x)
    for i in range(3):
        xtx[i, i] -= 1.0
    err = np.abs(xtx).max(axis=(0, 1))
    det = (x[0, 0] * (x[1, 1] * x[2, 2] - x[1, 2] * x[2, 1]) - x[0, 1] * (x[1, 0] * x[2, 2] - x[1, 2] * x[2, 0])
           + x[0, 2] * (x[1, 0] * x[2, 1] - x[1, 1] * x[2, 0]))
    ok = (err < 1e-6) & (det > 0) & (np.abs(x0 - x).max(axis=(0, 1)) < 0.05)
    return np.moveaxis(x, -1, 0), ok


def _mul_planes(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Batched 3x3 products on [3,3,N] planes: out[i,j] = sum_k a[i,k] b[k,j]."""
    out = np.empty((3, 3, a.shape[2]))
    for i in range(3):
        for j in range(3):
            out[i, j] = a[i, 0] * b[0, j] + a[i, 1] * b[1, j] + a[i, 2] * b[2, j]
    return out

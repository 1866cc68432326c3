"""Record formats shared by the Ascension transports (Flock RS-232 and MotionStar BIRDNET).

Both transports carry the same seven output formats, as a list of signed words that are fractions of
a full scale. This module converts between poses and those fractions, vectorised over records, under
the conventions of device-protocols.md section 4:

* the 9 matrix words are M = R^T in column order m11, m21, m31, m12, ... which is R in row-major order
  (R maps sensor-frame vectors to transmitter-frame vectors);
* quaternion words are the scalar-first (w, x, y, z) quaternion of M = R^T;
* angles are azimuth, elevation, roll with R = Rz(az) @ Ry(el) @ Rx(roll), full scale 180 degrees;
* positions are fractions of the position full scale (metres here; the wire unit is inches).

The transports differ only in how a fraction becomes an integer (14-bit words for Flock, 16-bit for
BIRDNET), which flock.py and birdnet.py handle.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

INCH = 0.0254  # metres


@dataclass(frozen=True)
class RecordFormat:
    """One output format: its name, format code (1..8), Flock command byte and word count."""

    name: str
    code: int
    words: int
    has_position: bool
    orientation: str | None  # "angles" | "matrix" | "quaternion" | None

    @property
    def command(self) -> int:
        """The Flock output-format command byte: 0x56 - 1 + code."""
        return 0x55 + self.code

    @property
    def flock_bytes(self) -> int:
        return 2 * self.words


FORMATS: dict[str, RecordFormat] = {
    f.name: f
    for f in (
        RecordFormat("POSITION", 1, 3, True, None),
        RecordFormat("ANGLES", 2, 3, False, "angles"),
        RecordFormat("MATRIX", 3, 9, False, "matrix"),
        RecordFormat("POSITION/ANGLES", 4, 6, True, "angles"),
        RecordFormat("POSITION/MATRIX", 5, 12, True, "matrix"),
        RecordFormat("QUATERNION", 7, 4, False, "quaternion"),
        RecordFormat("POSITION/QUATERNION", 8, 7, True, "quaternion"),
    )
}
BY_CODE = {f.code: f for f in FORMATS.values()}
POSE_FORMATS = ("POSITION/MATRIX", "POSITION/ANGLES", "POSITION/QUATERNION")  # what a take needs


def record_format(name: str) -> RecordFormat:
    """The format by name (case-insensitive, '_' or '/' between parts); ValueError listing the choices."""
    key = name.upper().replace("_", "/").replace("-", "/")
    if key not in FORMATS:
        raise ValueError(f"unknown record format {name!r} (choose from {', '.join(FORMATS)})")
    return FORMATS[key]


def requested_format(name: str) -> RecordFormat:
    """record_format for a format a user asked for: the same choices, as an InputError (one line, exit 2)."""
    from impress.errors import InputError

    try:
        return record_format(name)
    except ValueError as exc:
        raise InputError(str(exc)) from None


def pose_to_fractions(fmt: RecordFormat, position: np.ndarray, rotation: np.ndarray, pos_scale_m: float) -> np.ndarray:
    """Poses -> [N, words] fractions of full scale (angles wrapped into [-1, 1))."""
    position = np.asarray(position, dtype=np.float64).reshape(-1, 3)
    rotation = np.asarray(rotation, dtype=np.float64).reshape(-1, 3, 3)
    parts = []
    if fmt.has_position:
        parts.append(position / pos_scale_m)
    if fmt.orientation == "angles":
        ang = Rotation.from_matrix(rotation).as_euler("ZYX", degrees=True)  # az, el, roll
        parts.append((ang / 180.0 + 1.0) % 2.0 - 1.0)
    elif fmt.orientation == "matrix":
        parts.append(rotation.reshape(-1, 9))
    elif fmt.orientation == "quaternion":
        xyzw = Rotation.from_matrix(np.swapaxes(rotation, -1, -2)).as_quat()  # of M = R^T
        wxyz = np.concatenate([xyzw[:, 3:], xyzw[:, :3]], axis=1)
        wxyz *= np.where(wxyz[:, :1] < 0, -1.0, 1.0)  # canonical: scalar >= 0
        parts.append(wxyz)
    return np.concatenate(parts, axis=1)


@dataclass
class Decoded:
    """Records decoded to physical values; fields absent from the format are None."""

    position: np.ndarray | None  # [N,3] metres
    rotation: np.ndarray | None  # [N,3,3] sensor -> transmitter, orthonormal
    raw_orientation: np.ndarray | None  # [N,3] degrees, [N,3,3] R as sent, or [N,4] wxyz as sent
    ok: np.ndarray  # [N] bool: False where the orientation is not a rotation (damaged beyond framing)


def fractions_to_pose(fmt: RecordFormat, frac: np.ndarray, pos_scale_m: float) -> Decoded:
    """[N, words] fractions -> positions (metres) and rotations, vectorised."""
    frac = np.asarray(frac, dtype=np.float64)
    n = frac.shape[0]
    col = 0
    position = None
    if fmt.has_position:
        position = frac[:, 0:3] * pos_scale_m
        col = 3
    ok = np.ones(n, dtype=bool)
    rotation = raw = None
    if fmt.orientation == "angles":
        raw = frac[:, col : col + 3] * 180.0
        rotation = _zyx_matrices(np.deg2rad(raw))
    elif fmt.orientation == "matrix":
        raw = frac[:, col : col + 9].reshape(n, 3, 3)
        rotation, ok = orthonormalize(raw)
    elif fmt.orientation == "quaternion":
        raw = frac[:, col : col + 4]
        norm = np.linalg.norm(raw, axis=1)
        ok = np.abs(norm - 1.0) < 0.05
        q = raw / np.where(norm > 0, norm, 1.0)[:, None]
        m = _quat_wxyz_matrices(q)  # this is M = R^T
        rotation = np.swapaxes(m, -1, -2)
    return Decoded(position, rotation, raw, ok)


def orthonormalize(m: np.ndarray, iterations: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """Nearest rotations to nearly orthogonal matrices [N,3,3] by Newton-Schulz polar iteration,
    X <- X (3I - X^T X) / 2, which converges quadratically from a quantised rotation (error 1e-4 ->
    1e-8 -> 1e-16). Computed on [3,3,N] component planes, far cheaper than einsum or a batched SVD.
    ok[N] is False where the input was no rotation (damaged beyond what framing can see)."""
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


def _zyx_matrices(zyx: np.ndarray) -> np.ndarray:
    """R = Rz(a) Ry(e) Rx(r) for [N,3] radians (a, e, r), written out for speed."""
    ca, sa = np.cos(zyx[:, 0]), np.sin(zyx[:, 0])
    ce, se = np.cos(zyx[:, 1]), np.sin(zyx[:, 1])
    cr, sr = np.cos(zyx[:, 2]), np.sin(zyx[:, 2])
    r = np.empty((len(zyx), 3, 3))
    r[:, 0, 0] = ca * ce
    r[:, 0, 1] = ca * se * sr - sa * cr
    r[:, 0, 2] = ca * se * cr + sa * sr
    r[:, 1, 0] = sa * ce
    r[:, 1, 1] = sa * se * sr + ca * cr
    r[:, 1, 2] = sa * se * cr - ca * sr
    r[:, 2, 0] = -se
    r[:, 2, 1] = ce * sr
    r[:, 2, 2] = ce * cr
    return r


def _quat_wxyz_matrices(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    m = np.empty((len(q), 3, 3))
    m[:, 0, 0] = 1 - 2 * (y * y + z * z)
    m[:, 0, 1] = 2 * (x * y - z * w)
    m[:, 0, 2] = 2 * (x * z + y * w)
    m[:, 1, 0] = 2 * (x * y + z * w)
    m[:, 1, 1] = 1 - 2 * (x * x + z * z)
    m[:, 1, 2] = 2 * (y * z - x * w)
    m[:, 2, 0] = 2 * (x * z - y * w)
    m[:, 2, 1] = 2 * (y * z + x * w)
    m[:, 2, 2] = 1 - 2 * (x * x + y * y)
    return m

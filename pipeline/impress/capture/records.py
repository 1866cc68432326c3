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

from impress.rotations import (
    euler_from_quat,
    matrix_from_euler,
    matrix_from_quat,
    orthonormalize,
    qcanonical,
    quat_from_matrix,
)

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
        ang = euler_from_quat(quat_from_matrix(rotation), "ZYX")  # az, el, roll
        parts.append((ang / 180.0 + 1.0) % 2.0 - 1.0)
    elif fmt.orientation == "matrix":
        parts.append(rotation.reshape(-1, 9))
    elif fmt.orientation == "quaternion":
        xyzw = qcanonical(quat_from_matrix(np.swapaxes(rotation, -1, -2)))  # of M = R^T, scalar >= 0
        parts.append(np.concatenate([xyzw[:, 3:], xyzw[:, :3]], axis=1))  # (w, x, y, z)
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
        rotation = matrix_from_euler(raw, "ZYX")
    elif fmt.orientation == "matrix":
        raw = frac[:, col : col + 9].reshape(n, 3, 3)
        rotation, ok = orthonormalize(raw)
    elif fmt.orientation == "quaternion":
        raw = frac[:, col : col + 4]
        norm = np.linalg.norm(raw, axis=1)
        ok = np.abs(norm - 1.0) < 0.05
        q = raw / np.where(norm > 0, norm, 1.0)[:, None]
        m = matrix_from_quat(q[:, [1, 2, 3, 0]])  # this is M = R^T
        rotation = np.swapaxes(m, -1, -2)
    return Decoded(position, rotation, raw, ok)

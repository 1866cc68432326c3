"""The take folder: what `impress capture` writes and `impress calibrate` / `impress ingest` read.

    TAKE_DIR/take.json         {"format": "impress-take/1", "fps", "sensors": [names], "devices": {...},
                                "dropped": {port: count}, ...}
    TAKE_DIR/sensors.npz       time [F] s, position [F,S,3] m (transmitter frame), rotation [F,S,3,3]
                               (p_tx = position + R @ p_sensor), valid [F,S] bool
    TAKE_DIR/glove_left.npz    time [G], raw uint8 [G,18], angles [G,18] rad   (and glove_right.npz)
    TAKE_DIR/journal/          the raw byte journal of every port (written by the recorder)

Arrays are written atomically (temporary file, then rename), take.json last, so a folder with a
take.json is complete.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from impress.atomic import atomic_path, write_text_atomic
from impress.errors import InputError, read_format_json
from impress.motion import fps_problem

FORMAT = "impress-take/1"
GLOVE_SENSORS = 18


@dataclass
class Glove:
    """One data glove's stream: times [G] s, raw bytes uint8 [G,18], angles [G,18] radians."""

    time: np.ndarray
    raw: np.ndarray
    angles: np.ndarray


@dataclass
class Take:
    """A decoded take: body sensors at one rate, optional gloves on the same clock."""

    fps: float
    sensors: list[str]
    time: np.ndarray  # [F] seconds
    position: np.ndarray  # [F,S,3] metres, transmitter frame
    rotation: np.ndarray  # [F,S,3,3] sensor -> transmitter
    valid: np.ndarray  # [F,S] bool
    gloves: dict[str, Glove] = field(default_factory=dict)  # "left" / "right"
    info: dict = field(default_factory=dict)  # everything else in take.json (devices, dropped, ...)

    @property
    def num_frames(self) -> int:
        return int(self.time.shape[0])

    def sensor_index(self, name: str) -> int:
        try:
            return self.sensors.index(name)
        except ValueError:
            raise KeyError(f"take has no sensor named {name!r} (it has {', '.join(self.sensors)})") from None


def write_take(take: Take, folder: str | Path) -> Path:
    """Write the arrays and take.json into `folder` (created if needed); returns the folder."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    f, s = take.position.shape[:2]
    if take.rotation.shape != (f, s, 3, 3) or take.valid.shape != (f, s) or take.time.shape != (f,):
        raise ValueError("take arrays disagree in shape")
    if len(take.sensors) != s:
        raise ValueError(f"{s} sensors in the arrays, {len(take.sensors)} names")
    _save_npz(
        folder / "sensors.npz",
        time=take.time.astype(np.float64),
        position=take.position.astype(np.float64),
        rotation=take.rotation.astype(np.float64),
        valid=take.valid.astype(bool),
    )
    for side, glove in take.gloves.items():
        _save_npz(
            folder / f"glove_{side}.npz",
            time=glove.time.astype(np.float64),
            raw=glove.raw.astype(np.uint8),
            angles=glove.angles.astype(np.float64),
        )
    meta = {"format": FORMAT, **take.info, "fps": float(take.fps), "sensors": list(take.sensors),
            "frames": f, "gloves": sorted(take.gloves)}
    write_text_atomic(folder / "take.json", json.dumps(meta, indent=2) + "\n")
    return folder


def read_take(folder: str | Path) -> Take:
    """Read a take folder; InputError naming the file for anything missing or inconsistent."""
    folder = Path(folder)
    meta_path = folder / "take.json"
    meta = read_format_json(meta_path, FORMAT, "not a take folder (no take.json)", folder)
    for key in ("fps", "sensors"):
        if key not in meta:
            raise InputError(f"missing key {key!r}", meta_path, key)
    # the recorder's tables, which other stages read into: devices and capture of tables, drop counts
    for key, kind in (("devices", dict), ("capture", dict), ("dropped", int)):
        table = meta.get(key, {})
        if not isinstance(table, dict) or not all(isinstance(v, kind) and not isinstance(v, bool)
                                                  for v in table.values()):
            raise InputError(f"{key} must be a table of {'tables' if kind is dict else 'counts'}", meta_path, key)
    fps = meta["fps"]
    if isinstance(fps, bool) or not isinstance(fps, int | float) or fps_problem(fps):
        why = fps_problem(fps) if isinstance(fps, int | float) and not isinstance(fps, bool) else "not a number"
        raise InputError(f"fps {fps!r}: {why}", meta_path, "fps")
    if not isinstance(meta["sensors"], list) or not all(isinstance(n, str) for n in meta["sensors"]) \
            or len(set(meta["sensors"])) != len(meta["sensors"]):
        raise InputError("sensors must be a list of distinct names", meta_path, "sensors")
    arrays = _load_npz(folder / "sensors.npz", ("time", "position", "rotation", "valid"))
    f = arrays["time"].shape[0]
    s = len(meta["sensors"])
    expect = {"position": (f, s, 3), "rotation": (f, s, 3, 3), "valid": (f, s)}
    for key, shape in expect.items():
        if arrays[key].shape != shape:
            raise InputError(f"{key} has shape {arrays[key].shape}, expected {shape}", folder / "sensors.npz", key)
    if not np.isfinite(arrays["time"]).all():
        raise InputError("time holds a value that is not finite", folder / "sensors.npz", "time")
    valid = arrays["valid"].astype(bool)
    finite = np.isfinite(arrays["position"]).all(-1) & np.isfinite(arrays["rotation"]).all((-1, -2))
    if not finite[valid].all():
        raise InputError("a sample marked valid holds a value that is not finite", folder / "sensors.npz", "valid")
    _check_samples(arrays["position"], arrays["rotation"], valid, folder / "sensors.npz")
    gloves = {}
    for side in ("left", "right"):
        path = folder / f"glove_{side}.npz"
        if path.exists():
            g = _load_npz(path, ("time", "raw", "angles"))
            n = g["time"].shape[0] if g["time"].ndim == 1 else -1
            for key, shape in {"time": (n,), "raw": (n, GLOVE_SENSORS), "angles": (n, GLOVE_SENSORS)}.items():
                if g[key].shape != shape:
                    raise InputError(f"{key} has shape {g[key].shape}, expected {shape}", path, key)
            if not (np.isfinite(g["time"]).all() and (np.abs(g["angles"]) <= 100.0).all()):  # (NaN: False too)
                raise InputError("angles must be finite radians (within +-100) and time finite", path, "angles")
            gloves[side] = Glove(g["time"], g["raw"].astype(np.uint8), g["angles"])
    info = {k: v for k, v in meta.items() if k not in ("format", "fps", "sensors", "frames", "gloves")}
    return Take(
        fps=float(meta["fps"]),
        sensors=list(meta["sensors"]),
        time=arrays["time"].astype(np.float64),
        position=arrays["position"].astype(np.float64),
        rotation=arrays["rotation"].astype(np.float64),
        valid=arrays["valid"].astype(bool),
        gloves=gloves,
        info=info,
    )


ROTATION_TOLERANCE = 0.02  # |R R^T - I| of a valid sample (a tracker's matrix is quantised, not exact)


def _check_samples(position: np.ndarray, rotation: np.ndarray, valid: np.ndarray, path: Path) -> None:
    """Valid samples are what a tracker can report: positions within MAX_TRANSLATION_M of the transmitter,
    rotations that are rotation matrices (InputError naming the first frame that is not)."""
    from impress.motion import MAX_TRANSLATION_M

    with np.errstate(all="ignore"):  # (invalid samples may hold anything)
        far = (np.abs(position) > MAX_TRANSLATION_M).any(-1) & valid
        skew = np.zeros_like(valid)
        for s in range(0, len(rotation), 8192):  # (a block at a time: a long take's R R^T is large)
            rr = np.einsum("...ij,...kj->...ik", rotation[s:s + 8192], rotation[s:s + 8192]) - np.eye(3)
            skew[s:s + 8192] = (np.abs(rr) > ROTATION_TOLERANCE).any((-1, -2)) & valid[s:s + 8192]
    for bad, what, key in ((far, f"a position farther than {MAX_TRANSLATION_M:g} m", "position"),
                           (skew, "a rotation that is not a rotation matrix", "rotation")):
        if bad.any():
            frame, sensor = np.argwhere(bad)[0]
            raise InputError(f"frame {frame}, sensor {sensor}: {what} in a sample marked valid", path, key)


def _save_npz(path: Path, **arrays: np.ndarray) -> None:
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        np.savez(fh, **arrays)


def _load_npz(path: Path, keys: tuple[str, ...]) -> dict[str, np.ndarray]:
    if not path.is_file():
        raise InputError("missing", path)
    import zipfile

    try:
        with np.load(path, allow_pickle=False) as data:
            if not hasattr(data, "files"):  # a bare .npy under the name
                raise InputError("not an .npz archive of arrays", path)
            missing = [k for k in keys if k not in data.files]
            if missing:
                raise InputError(f"missing array {missing[0]!r}", path, missing[0])
            out = {k: data[k] for k in keys}
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile, zipfile.LargeZipFile) as exc:
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise InputError(f"unreadable (truncated or not an .npz archive): {first}", path) from None
    for k, v in out.items():
        if v.dtype.kind not in "biuf":
            raise InputError(f"array {k!r} holds {v.dtype}, not numbers", path, k)
    return out

"""Scatter decoded records into a take's [F,S] arrays, and put the frames on the device's clock."""

from __future__ import annotations

import numpy as np


def frames_from_slots(slot: np.ndarray, n: int, rec_time: np.ndarray, fps: float, ok: np.ndarray,
                      position: np.ndarray, rotation: np.ndarray) -> dict:
    """Scatter records into [F,S] arrays by slot (frame = slot // n, sensor = slot % n), with frame times
    on the take clock (see frame_times)."""
    if slot.size == 0:
        return {"time": np.zeros(0), "position": np.zeros((0, n, 3)), "rotation": np.zeros((0, n, 3, 3)),
                "valid": np.zeros((0, n), bool), "dropped": 0, "records": 0, "bad": 0}
    frame = slot // n
    frame = frame - frame.min()
    f = int(frame.max()) + 1
    sensor = slot % n
    pos = np.full((f, n, 3), np.nan)
    rot = np.full((f, n, 3, 3), np.nan)
    valid = np.zeros((f, n), bool)
    pos[frame[ok], sensor[ok]] = position[ok]
    rot[frame[ok], sensor[ok]] = rotation[ok]
    valid[frame[ok], sensor[ok]] = True
    span = int(slot.max() - slot.min() + 1)
    return {"time": frame_times(frame, rec_time, f, fps), "position": pos, "rotation": rot, "valid": valid,
            "dropped": span - int(ok.sum()), "records": int(ok.sum()), "bad": int((~ok).sum())}


def frame_times(frame: np.ndarray, rec_time: np.ndarray, f: int, fps: float, window: float = 0.25) -> np.ndarray:
    """[F] times on the take (host) clock of frames the device sends at a steady rate.

    Receive time = emission time + latency, and latency is never below its minimum, so the lower
    envelope of (frame, receive time) is the device's clock as the host sees it. Its slope comes from
    the least-latency frame near the start and near the end (it absorbs drift between the device's
    crystal and the host, and a device clock that runs fast in tests); its offset from the least
    latency over the whole take. Frames never received still get their time."""
    t = np.full(f, np.inf)
    np.minimum.at(t, frame, rec_time)
    have = np.flatnonzero(np.isfinite(t))
    step = 1.0 / fps
    if have.size >= 20:
        w = max(int(have.size * window), 5)
        first, last = have[:w], have[-w:]
        f1 = first[np.argmin(t[first] - first * step)]
        f2 = last[np.argmin(t[last] - last * step)]
        if f2 - f1 >= 10:
            step = (t[f2] - t[f1]) / (f2 - f1)
    t0 = float(np.min(t[have] - have * step))
    return t0 + np.arange(f) * step

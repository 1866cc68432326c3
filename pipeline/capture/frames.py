"""Scatter decoded records into a take's [F,S] arrays, and put the frames on the device's clock."""

from __future__ import annotations

import numpy as np


def frames_from_slots(slot: np.ndarray, n: int, rec_time: np.ndarray, fps: float, ok: np.ndarray,
                      position: np.ndarray, rotation: np.ndarray) -> dict:
    """Scatter records into [F,S] arrays by slot (frame = slot // n, sensor = slot % n); frame times on
    the device's rate, anchored to the earliest arrival (receive time minus nominal time is latency,
    whose minimum is the best estimate of the device's start)."""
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
    t0 = float(np.min(rec_time - frame / fps))
    span = int(slot.max() - slot.min() + 1)
    return {"time": t0 + np.arange(f) / fps, "position": pos, "rotation": rot, "valid": valid,
            "dropped": span - int(ok.sum()), "records": int(ok.sum()), "bad": int((~ok).sum())}

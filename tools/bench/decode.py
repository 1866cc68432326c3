"""Decoding speed of the capture stage (issue 4), side by side with a baseline in one process, on one core.

The largest stream: 16 sensors in group mode at 144 Hz, POSITION/MATRIX (25 bytes a record with the
address byte: 57.6 kB/s). Target: decode at least 100x faster than the stream arrives.

1. Flock bytes -> take arrays (journal stream -> 14-bit words -> metres and rotations, orthonormalised
   -> [F,S] arrays with frame times): impress.capture (vectorised numpy) vs a baseline written the
   way the cited C drivers read records (a per-byte sync state machine, then per-word decoding), in
   Python.
2. BIRDNET (16-bit big-endian, 16 x 144 Hz POSITION/MATRIX) and CyberGlove (18 sensors, 144 Hz) streams.

Run: .venv/bin/python tools/bench/decode.py [--seconds S] [--repeat N]  (medians, and a JSON summary)
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from scipy.spatial.transform import Rotation  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "pipeline"))

from common import timed  # noqa: E402  (tools/bench/common.py)
from impress.capture import birdnet, cyberglove, flock  # noqa: E402
from impress.capture.frames import frames_from_slots  # noqa: E402
from impress.capture.journal import Stream  # noqa: E402
from impress.capture.recorder import decode_flock  # noqa: E402
from impress.capture.records import FORMATS, INCH, pose_to_fractions  # noqa: E402

SENSORS, RATE = 16, 144.0
FMT = FORMATS["POSITION/MATRIX"]




def poses(frames: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    pos = rng.uniform(-3.0, 3.0, (frames * SENSORS, 3))
    rot = Rotation.random(frames * SENSORS, random_state=seed).as_matrix()
    return pos, rot


def flock_stream(seconds: float) -> tuple[bytes, dict]:
    frames = int(seconds * RATE)
    pos, rot = poses(frames)
    rec = flock.encode_words(pose_to_fractions(FMT, pos, rot, 144 * INCH))
    addr = np.tile(np.arange(1, SENSORS + 1, dtype=np.uint8), frames)[:, None]
    data = np.concatenate([rec, addr], axis=1).tobytes()
    meta = flock.FlockSettings(SENSORS, FMT.name, True, "forward", 1, 144.0, RATE, 25, 115200).to_dict()
    return data, meta


def as_stream(data: bytes, chunk: int = 4096) -> Stream:
    """Chunks as the recorder's reader journals them, with receive times at the stream's pace."""
    ends = np.arange(chunk, len(data) + chunk, chunk).clip(max=len(data))
    times = ends / (SENSORS * 25 * RATE)
    return Stream(data, ends, times, [])


def baseline_flock(data: bytes) -> dict:
    """Per-byte state machine (sync on the phasing bit, collect 25 bytes, check the address byte), then
    per-word 14-bit decoding and scaling, and the same scatter into [F,S] arrays; pure Python."""
    L = 25
    out_slots, out_pos, out_rot = [], [], []
    rec = []
    fs = 144 * INCH / 32768.0
    last_addr, frame = 0, -1
    for b in data:
        if b & 0x80:
            rec = [b]
            continue
        if not rec:
            continue
        rec.append(b)
        if len(rec) == L:
            addr = rec[24]
            if 1 <= addr <= SENSORS:
                words = []
                for i in range(0, 24, 2):
                    raw = (((rec[i + 1] & 0x7F) << 9) | ((rec[i] & 0x7F) << 2)) & 0xFFFF
                    words.append(raw - 0x10000 if raw & 0x8000 else raw)
                if addr <= last_addr:
                    frame += 1
                elif frame < 0:
                    frame = 0
                last_addr = addr
                out_slots.append(frame * SENSORS + addr - 1)
                out_pos.append([w * fs for w in words[:3]])
                out_rot.append([[words[3 + 3 * r + c] / 32768.0 for c in range(3)] for r in range(3)])
            rec = []
    slot = np.asarray(out_slots)
    rot = np.asarray(out_rot)
    u, _, vt = np.linalg.svd(rot)  # nearest rotations, the textbook way
    return frames_from_slots(slot, SENSORS, np.arange(len(slot)) / (SENSORS * RATE), RATE,
                             np.ones(len(slot), bool), np.asarray(out_pos), u @ vt)


def birdnet_stream(seconds: float) -> bytes:
    frames = int(seconds * RATE)
    pos, rot = poses(frames, 1)
    rec = birdnet.encode_records(pose_to_fractions(FMT, pos, rot, 144 * INCH), FMT,
                                 np.tile(np.arange(1, SENSORS + 1), frames)).reshape(frames, -1)
    return b"".join(birdnet.Packet(k + 1, int((k / RATE % 1) * 1000), int(k / RATE), birdnet.DATA_PACKET_MULTI,
                                   data=row.tobytes()).pack() for k, row in enumerate(rec))


def glove_stream(seconds: float) -> bytes:
    n = int(seconds * RATE)
    raw = np.random.default_rng(2).integers(1, 255, (n, 18), dtype=np.uint8)
    recs = np.concatenate([np.full((n, 1), ord("S"), np.uint8), raw, np.zeros((n, 1), np.uint8)], axis=1)
    return recs.tobytes()


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=60.0, help="stream length (default 60 s)")
    ap.add_argument("--repeat", type=int, default=5)
    a = ap.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    data, meta = flock_stream(a.seconds)
    stream = as_stream(data)
    ours_t, ours = timed(lambda: decode_flock(stream, meta), a.repeat)
    base_seconds = min(a.seconds, 10.0)
    base_data = data[: int(base_seconds * RATE) * SENSORS * 25]
    base_t, base = timed(lambda: baseline_flock(base_data), max(1, a.repeat // 2))
    base_t *= a.seconds / base_seconds  # per the same stream length
    f = base["position"].shape[0]
    assert np.allclose(ours["position"][:f], base["position"], atol=1e-9), "baseline disagrees"
    bn_data = birdnet_stream(a.seconds)
    bn_meta = {"sensors": SENSORS, "format": FMT.name, "pos_scale_in": 144.0, "fps": RATE}
    bn_t, bn = timed(lambda: birdnet.decode_journal_stream(as_stream(bn_data), bn_meta), a.repeat)
    gl_data = glove_stream(a.seconds)
    gl_t, _ = timed(lambda: cyberglove.decode_stream(gl_data), a.repeat)
    assert ours["valid"].all() and bn["valid"].all()
    summary = {
        "stream": f"{SENSORS} sensors x {RATE:g} Hz POSITION/MATRIX, {a.seconds:g} s ({len(data) / 1e6:.2f} MB flock)",
        "flock_ours_s": round(ours_t, 4),
        "flock_x_realtime": round(a.seconds / ours_t, 1),
        "flock_baseline_s": round(base_t, 3),
        "flock_baseline_x_realtime": round(a.seconds / base_t, 1),
        "flock_speedup_vs_baseline": round(base_t / ours_t, 1),
        "birdnet_s": round(bn_t, 4),
        "birdnet_x_realtime": round(a.seconds / bn_t, 1),
        "glove_s": round(gl_t, 5),
        "glove_x_realtime": round(a.seconds / gl_t, 1),
        "target_x_realtime": 100,
    }
    print(f"Flock   {summary['stream']}: ours {ours_t * 1e3:.1f} ms (median of {a.repeat}) = "
          f"{summary['flock_x_realtime']}x real time; per-byte baseline {base_t * 1e3:.0f} ms = "
          f"{summary['flock_baseline_x_realtime']}x real time; ours {summary['flock_speedup_vs_baseline']}x faster")
    print(f"BIRDNET same stream: {bn_t * 1e3:.1f} ms = {summary['birdnet_x_realtime']}x real time")
    print(f"Glove   18 sensors x {RATE:g} Hz: {gl_t * 1e3:.2f} ms = {summary['glove_x_realtime']}x real time")
    print(json.dumps(summary))


if __name__ == "__main__":
    main()

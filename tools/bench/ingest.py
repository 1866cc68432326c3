"""Benchmarks of the foundation (issue 2), each side by side with its baseline in one process run.

1. BVH parse: impress.formats.bvh vs the PyPI `bvh` package (both parse every frame to floats) on
   dataset-1_dance-short_normal_001.bvh and 131_02.bvh. Target: at least 8x.
2. Ingest of a 30,000-frame, 31-joint take (131_02.bvh tiled) to .usdc: under 3 s wall on one core,
   split into parsing, conversion (Euler -> quaternions) and USD authoring.

Run: .venv/bin/python tools/bench/ingest.py [--repeat N]   (prints medians and a JSON summary)
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "pipeline"))

from common import timed  # noqa: E402  (tools/bench/common.py)
from impress import sample_data  # noqa: E402
from impress.formats import bvh as our_bvh  # noqa: E402
from impress.usd.skel import write_capture_layer  # noqa: E402


def baseline_parse(path: Path) -> np.ndarray:
    """The PyPI `bvh` package, asked for every frame's every channel as floats (its documented API)."""
    import bvh as pypi_bvh

    with open(path) as fh:
        mocap = pypi_bvh.Bvh(fh.read())
    joints = mocap.get_joints_names()
    chans = {j: mocap.joint_channels(j) for j in joints}
    rows = [
        [float(v) for j in joints for v in mocap.frame_joint_channels(f, j, chans[j])] for f in range(mocap.nframes)
    ]
    return np.array(rows)


def baseline_parse_bulk(path: Path) -> np.ndarray:
    """The PyPI `bvh` package at its fastest: its parsed `frames` (lists of strings) to one float array."""
    import bvh as pypi_bvh

    with open(path) as fh:
        mocap = pypi_bvh.Bvh(fh.read())
    return np.array(mocap.frames, dtype=np.float64)


def tiled_take(path: Path, frames: int) -> bytes:
    text = path.read_bytes()
    head, _, body = text.partition(b"MOTION")
    lines = body.strip().split(b"\n")
    data = [ln for ln in lines[2:] if ln.strip()]
    reps = -(-frames // len(data))
    tiled = (data * reps)[:frames]
    return head + b"MOTION\nFrames: %d\nFrame Time: %s\n" % (frames, lines[1].split(b":")[1].strip()) + b"\n".join(
        tiled
    ) + b"\n"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--frames", type=int, default=30000)
    args = ap.parse_args()
    summary: dict = {"parse": {}, "ingest": {}}
    for rel in ("bandai/dataset-1_dance-short_normal_001.bvh", "cmu/131_02.bvh"):
        path = sample_data.bvh_file(rel)
        ours_t, motion = timed(lambda p=path: our_bvh.read_bvh(p), args.repeat)
        base_t, table = timed(lambda p=path: baseline_parse(p), max(1, args.repeat // 2))
        bulk_t, bulk = timed(lambda p=path: baseline_parse_bulk(p), args.repeat)
        ours_table = our_bvh.channel_table(our_bvh.read_bvh(path))
        assert table.shape == ours_table.shape == bulk.shape, (table.shape, ours_table.shape)
        summary["parse"][path.name] = {"ours_s": ours_t, "pypi_bvh_api_s": base_t, "pypi_bvh_frames_s": bulk_t,
                                       "speedup_api": base_t / ours_t, "speedup_frames": bulk_t / ours_t}
        print(f"parse {path.name:42s} ours {ours_t * 1e3:7.1f} ms | pypi bvh per-channel API {base_t * 1e3:8.1f} ms "
              f"({base_t / ours_t:5.1f}x) | pypi bvh .frames -> float {bulk_t * 1e3:7.1f} ms ({bulk_t / ours_t:5.1f}x)")

    data = tiled_take(sample_data.bvh_file("cmu/131_02.bvh"), args.frames)
    with tempfile.TemporaryDirectory() as tmp:
        src = Path(tmp) / "tiled.bvh"
        src.write_bytes(data)
        out = Path(tmp) / "tiled.usdc"
        splits = {"read_file": [], "parse": [], "convert": [], "usd_author": [], "total": []}
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            raw = src.read_bytes()
            t1 = time.perf_counter()
            # parse and convert separately, as read_bvh does them in sequence
            values, skeleton = _parse_only(raw)
            t2 = time.perf_counter()
            tr, rot = our_bvh._channels_to_arrays(skeleton, values, 0.01)
            from impress.motion import Motion

            motion = Motion(skeleton, 120.0, tr, rot)
            t3 = time.perf_counter()
            write_capture_layer(motion, out)
            t4 = time.perf_counter()
            for k, v in zip(splits, (t1 - t0, t2 - t1, t3 - t2, t4 - t3, t4 - t0), strict=True):
                splits[k].append(v)
        med = {k: statistics.median(v) for k, v in splits.items()}
        summary["ingest"] = {"frames": args.frames, "joints": motion.skeleton.num_joints, **med,
                             "usdc_bytes": out.stat().st_size}
        print(f"ingest {args.frames} frames x {motion.skeleton.num_joints} joints -> usdc: total {med['total']:.3f} s "
              f"(read {med['read_file']:.3f}, parse {med['parse']:.3f}, convert {med['convert']:.3f}, "
              f"usd {med['usd_author']:.3f}); target < 3 s")
    print(json.dumps(summary, indent=1))


def _parse_only(raw: bytes):
    """The parse half of read_bvh: header + MOTION block to a float table (no rotation conversion)."""
    import re

    m = re.search(rb"^[ \t]*MOTION[ \t]*\r?$", raw, flags=re.MULTILINE)
    names, parents, offsets, channels, end_sites = our_bvh._parse_hierarchy(raw[: m.start()].decode(), "bench")
    rest = raw[m.end():].split(b"\n", 3)
    nframes = int(rest[1].split(b":")[1])
    values = our_bvh._parse_frames(rest[3], nframes, sum(len(c) for c in channels), "bench", 0)
    from impress.motion import Skeleton

    sk = Skeleton(names, np.array(parents), np.array(offsets) * 0.01, channels,
                  end_sites={j: np.asarray(o) * 0.01 for j, o in end_sites.items()})
    return values, sk


if __name__ == "__main__":
    main()

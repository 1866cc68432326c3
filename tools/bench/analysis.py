"""Benchmark: features of a 100-variant library on one core (the issue's target: under 10 s).

    .venv/bin/python tools/bench/analysis.py [--variants 100] [--repeats 3]

Setup (not timed): 100 blends of the real Bandai normal walk (standard) with the sad walk at weights
from -0.5 to 1.5, written as impression layers under a 100-variant asset root, as a library has them.
Timed, side by side in this process, pinned to one CPU with single-threaded BLAS, medians of repeats:

  features      features_of() on the 100 in-memory variants
  library       analyze_asset_root(): select each variant of the root, read the composed SkelAnimation,
                read ImpressionAPI, features_of() (the whole `impress analyze ROOT`, minus the CSV)
  read only     the same reading without features (the floor of any analysis of a library)
  naive         baseline: a per-frame, per-joint Python loop (scipy Rotation per sample) computing only
                ROM, angular speed and effector speed, on the first 5 variants, scaled to 100
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"
if hasattr(os, "sched_setaffinity"):
    os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})

import argparse  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from scipy.spatial.transform import Rotation  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "pipeline"))

from impress.analysis import analyze_asset_root, features_of  # noqa: E402
from impress.analysis.joints import body_map  # noqa: E402
from impress.motion import Motion  # noqa: E402
from impress.sample_data import bvh_file  # noqa: E402
from impress.usd.load import load_motion  # noqa: E402


def build(n: int, folder: Path) -> tuple[list[Motion], Path]:
    from impress.spectral.synthesis import blend
    from impress.usd.impression import impression_fields, write_blend_layer
    from impress.usd.variants import write_asset_root

    std = load_motion(bvh_file("bandai/dataset-1_walk_normal_001.bvh"))
    sad = load_motion(bvh_file("bandai/dataset-1_walk_sad_001.bvh"))
    motions, variants = [], []
    for k, w in enumerate(np.linspace(-0.5, 1.5, n)):
        res = blend(std, [(sad, float(w))])
        name = "standard" if k == 0 else f"v{k:03d}"
        write_blend_layer(res.motion, impression_fields(res.info), folder / "variants" / f"{name}.usdc", name="walker")
        motions.append(res.motion)
        variants.append((name, f"variants/{name}.usdc"))
    root = write_asset_root(folder / "walker.usda", "walker", folder / "variants" / "standard.usdc", variants)
    return motions, root


def read_only(root: Path) -> int:
    from impress.usd import skel
    from impress.usd.variants import list_variants, select_variant

    stage = skel.open_stage(root)
    frames = 0
    for name in list_variants(stage):
        select_variant(stage, name)
        frames += skel.read_capture_layer(stage).num_frames
    return frames


def naive(motion: Motion) -> dict[str, float]:
    """Per-sample loops: what the vectorised code replaces (ROM, angular speed, effector speed only)."""
    out = {}
    sk = motion.skeleton
    f = motion.num_frames
    for j, name in enumerate(sk.names):
        rots = [Rotation.from_quat(motion.rotations[t, j]) for t in range(f)]
        best = 0.0
        for a in range(f):
            for b in range(a + 1, f):
                best = max(best, (rots[a].inv() * rots[b]).magnitude())
        out[f"rom_deg:{name}"] = np.degrees(best)
        speeds = [(rots[t].inv() * rots[t + 1]).magnitude() * motion.fps for t in range(f - 1)]
        out[f"ang_speed_dps:{name}"] = float(np.degrees(np.mean(speeds)))
    pos = motion.world_positions()
    for lab, j in body_map(sk).effectors.items():
        sp = [np.linalg.norm(pos[t + 1, j] - pos[t, j]) * motion.fps for t in range(f - 1)]
        out[f"speed_mps:{lab}"] = float(np.mean(sp))
    return out


def timed(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--variants", type=int, default=100)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--naive", type=int, default=5, help="variants the naive baseline runs on (scaled up)")
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        motions, root = build(a.variants, Path(tmp))
        frames = [m.num_frames for m in motions]
        print(f"setup: {a.variants} variants of {min(frames)}..{max(frames)} frames (median {int(np.median(frames))}),"
              f" {motions[0].skeleton.num_joints} joints, built in {time.perf_counter() - t0:.1f} s; "
              f"CPUs {sorted(os.sched_getaffinity(0)) if hasattr(os, 'sched_getaffinity') else '?'}")
        features_of(motions[0])  # warm imports and caches
        t_feat = timed(lambda: [features_of(m) for m in motions], a.repeats)
        t_lib = timed(lambda: analyze_asset_root(root), a.repeats)
        t_read = timed(lambda: read_only(root), a.repeats)
        sub = motions[: a.naive]
        t_naive = timed(lambda: [naive(m) for m in sub], 1) * len(motions) / len(sub)
    n = len(motions)
    print(f"{'':14}{'total s':>10}{'per variant ms':>16}")
    for label, t in (("features", t_feat), ("library", t_lib), ("read only", t_read), ("naive (est.)", t_naive)):
        print(f"{label:14}{t:10.2f}{1000 * t / n:16.1f}")
    print(f"library total {t_lib:.2f} s for {n} variants (target < 10 s); features are "
          f"{t_feat / max(t_lib, 1e-9):.0%} of it; naive / vectorised features = {t_naive / t_feat:.0f}x")


if __name__ == "__main__":
    main()

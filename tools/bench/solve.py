"""Benchmarks of the solve stage (issue 5), each side by side with its baseline in one process run.

1. Joint centres: a 20-minute calibration take at 100 Hz with 16 sensors (the default rig on a rigid
   15-joint model of a real Bandai walk, swung through its range of motion, MotionStar-like noise).
   Ours: `impress.solve.calibrate` (all 14 centres, robust IRLS on 6x6 normal equations, plus the
   skeleton fit). Baseline: scipy.optimize.least_squares with a robust loss (soft_l1) on the stacked
   3F x 6 linear system of each joint, the textbook form of O'Brien et al. 2000. Target: under 2 s.
2. Joint angles: the same 20-minute take through `take_to_motion` (sensor frames -> DOF-restricted
   joint rotations, gap check, limit check, Motion). Target: at least 50x faster than real time.
   Baseline: the same rotations with scipy's Rotation throughout (from_matrix, as_euler, from_euler).
3. The paper's Table 1 (multilink, quick and slow, three trials each): printed, not timed.

Run: .venv/bin/python tools/bench/solve.py [--minutes 20] [--repeat 3]   (one core: it pins BLAS threads)
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"  # one core, as the targets say

import argparse  # noqa: E402
import json  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from scipy.optimize import least_squares  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "pipeline"))

from impress import sample_data  # noqa: E402
from impress.capture.simulate import (  # noqa: E402
    multilink,
    neutral_pose,
    range_of_motion,
    rigid_model,
    simulate_body_take,
    simulate_take,
    strap_sensors,
)
from impress.formats.bvh import read_bvh  # noqa: E402
from impress.solve import calibrate, default_rig, take_to_motion  # noqa: E402
from impress.solve.centres import solve_centre  # noqa: E402


def timed(fn, repeat: int) -> tuple[float, object]:
    """Median wall seconds of `repeat` runs (and the last result). CPU seconds go to CPU_TIMES."""
    times, cpu, out = [], [], None
    for _ in range(repeat):
        t, c = time.perf_counter(), time.process_time()
        out = fn()
        times.append(time.perf_counter() - t)
        cpu.append(time.process_time() - c)
    CPU_TIMES.append(statistics.median(cpu))
    return statistics.median(times), out


CPU_TIMES: list[float] = []


def baseline_centres(take, rig) -> dict[str, np.ndarray]:
    """scipy.optimize.least_squares (soft_l1) on the stacked system [R_p, -R_c] x = t_c - t_p per joint."""
    out = {}
    for j in rig.joints[1:]:
        p, c = take.sensor_index(rig.segments[j.parent].sensor), take.sensor_index(rig.segments[j.child].sensor)
        rp, tp, rc, tc = take.rotation[:, p], take.position[:, p], take.rotation[:, c], take.position[:, c]
        a = np.concatenate([rp, -rc], axis=2).reshape(-1, 6)
        b = (tc - tp).reshape(-1)
        x0 = np.linalg.lstsq(a, b, rcond=None)[0]
        res = least_squares(lambda x, a=a, b=b: a @ x - b, x0, jac=lambda x, a=a: a, loss="soft_l1", f_scale=0.01)
        out[j.name] = res.x
    return out


def baseline_angles(take, cal) -> np.ndarray:
    """The same joint rotations with scipy's Rotation throughout (from_matrix, as_euler, from_euler per joint)."""
    from scipy.spatial.transform import Rotation

    rig = default_rig()
    w = np.asarray(cal["world"]["rotation"])
    seg = {}
    for name, s in cal["segments"].items():
        k = take.sensor_index(s["sensor"])
        seg[name] = np.matmul(w, take.rotation[:, k] @ np.asarray(s["alignment"]))
    out = []
    for j in rig.joints:
        local = seg[j.child] if j.parent is None else np.swapaxes(seg[j.parent], -1, -2) @ seg[j.child]
        rot = Rotation.from_matrix(local)
        if len(j.dof) < 3:
            rest = "".join(a for a in "XYZ" if a not in j.dof)
            rot = Rotation.from_euler(j.dof, rot.as_euler((j.dof + rest)[:3])[:, : len(j.dof)])
        out.append(rot.as_quat())
    return np.stack(out, axis=1)


def table1() -> list[dict]:
    rows = []
    for kind, period in (("quick", 0.6), ("slow", 3.0)):
        for trial in range(3):
            motion, att = multilink(period, seconds=30.0, seed=trial)
            take = simulate_take(motion, att, seed=trial + 100)
            fit = solve_centre(take.rotation[:, 0], take.position[:, 0], take.rotation[:, 1], take.position[:, 1],
                               name="middle", sensors=("A", "B"))
            rows.append({"kind": kind, "trial": trial + 1, "A_cm": float(np.linalg.norm(fit.center_in_parent) * 100),
                         "B_cm": float(np.linalg.norm(fit.center_in_child) * 100)})
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=20.0)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()

    walk = rigid_model(read_bvh(sample_data.bvh_file("bandai/dataset-1_walk_normal_001.bvh")).resample(100.0))
    rom = range_of_motion(walk.skeleton, args.minutes * 60.0, 100.0, seed=1, rest=neutral_pose(walk),
                          at=(0.0, 0.95, 1.0),
                          amplitude_deg={"elbow_l": (70, 40, 3), "elbow_r": (70, 40, 3), "knee_l": (70, 3, 3),
                                         "knee_r": (70, 3, 3)})
    take = simulate_body_take(rom, strap_sensors(walk), seed=2)
    rig = default_rig()
    seconds = take.num_frames / take.fps
    print(f"take: {take.num_frames} frames at {take.fps:g} Hz ({seconds / 60:.1f} min), {len(take.sensors)} sensors")

    t_ours, cal = timed(lambda: calibrate(take, rig), args.repeat)
    t_base, base = timed(lambda: baseline_centres(take, rig), max(1, args.repeat // 3))
    diff_mm = max(np.linalg.norm(np.array(cal["joints"][n]["center_in_parent"]) - x[:3]) * 1000
                  for n, x in base.items() if cal["joints"][n]["condition"] < 20)
    cpu_ours, cpu_base = CPU_TIMES[-2], CPU_TIMES[-1]
    print(f"joint centres (14 joints + skeleton fit): ours {t_ours:.3f} s wall / {cpu_ours:.3f} s CPU, baseline "
          f"least_squares {t_base:.3f} s wall / {cpu_base:.3f} s CPU, ratio {t_base / t_ours:.1f}x wall; "
          f"target < 2 s: {'PASS' if t_ours < 2 else 'FAIL'}; max difference on well-conditioned joints "
          f"{diff_mm:.2f} mm")

    t_ang, motion = timed(lambda: take_to_motion(take, cal), args.repeat)
    cpu_ang = CPU_TIMES[-1]
    print(f"joint angles: {t_ang:.3f} s wall ({cpu_ang:.3f} s CPU) for {seconds:.0f} s of capture = "
          f"{seconds / t_ang:.0f}x real time; "
          f"target >= 50x: {'PASS' if seconds / t_ang >= 50 else 'FAIL'}")
    t_ang_base, base_q = timed(lambda: baseline_angles(take, cal), args.repeat)
    ours_q = motion.rotations[:, [motion.skeleton.index(j.name) for j in rig.joints]]
    dq = np.max(1 - np.abs(np.sum(ours_q * base_q, axis=-1)))
    print(f"joint angles baseline (scipy Rotation per joint, rotations only): {t_ang_base:.3f} s wall "
          f"({CPU_TIMES[-1]:.3f} s CPU); ours (full take_to_motion) {t_ang_base / t_ang:.1f}x faster; "
          f"same rotations (max 1-|q.q'| {dq:.1e})")

    rows = table1()
    print("Table 1 (cm; true range 21.1)   sensor A   sensor B")
    for r in rows:
        print(f"  {r['kind']}_{r['trial']:<24} {r['A_cm']:8.2f}   {r['B_cm']:8.2f}")
    for kind in ("quick", "slow"):
        a = np.array([[r["A_cm"], r["B_cm"]] for r in rows if r["kind"] == kind])
        print(f"  {kind} mean {'':19} {a[:, 0].mean():8.3f}   {a[:, 1].mean():8.3f}")
        print(f"  {kind} S.D. {'':19} {a[:, 0].std(ddof=1):8.3f}   {a[:, 1].std(ddof=1):8.3f}")
    print(json.dumps({"frames": take.num_frames, "centres_s": t_ours, "centres_cpu_s": cpu_ours, "baseline_s": t_base,
                      "ratio": t_base / t_ours, "angles_s": t_ang,
                      "angles_baseline_s": t_ang_base, "realtime_x": seconds / t_ang, "table1": rows}))
    return 0


if __name__ == "__main__":
    sys.exit(main())

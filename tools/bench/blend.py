"""Benchmark: one impression blend of 3 cycles of a 22-joint walk (Bandai normal vs sad), no file I/O.

    .venv/bin/python tools/bench/blend.py [--repeat N]
    .venv/bin/python tools/bench/blend.py --baseline ../base-old [--rounds 8] [--repeat N]

Runs on one core (affinity pinned, BLAS threads 1), as a stock process (impress changes nothing about
its process), and reports medians of:
* synthesize        impress.spectral.synthesize on analysed inputs, feet="keep" (the spectral blend, as
                    the baseline does it) and by default (with the footskate cleanup): the per-blend
                    cost of a library (each input is analysed once and blended many times);
* baseline          the same algorithm written channel by channel (one amplitude/phase blend and one
                    series evaluation per channel, scipy Rotation per joint), in this process;
* analyze           impress.spectral.analyze of one walk (cycles, channels, spectra);
* blend             analyze both + synthesize: a blend from scratch;
* blend()           impress.spectral.blend on the same two motions again (analyses remembered);
and where the time of analyze and of synthesize goes (their steps timed one by one on the same inputs);
then the feet (impress.spectral.feet), side by side with a blend from scratch without its footskate
cleanup (feet="keep"), in --feet-rounds interleaved rounds (medians, and the median of the rounds'
ratios; CPU time of this process, which a shared machine's load disturbs less than wall time):
* cleanup           clean_feet on the blend's plants: what feet="clean" adds to every blend;
* plants            the blend's plants from the inputs' plant timing (feet="keep" finds them too);
* detection         the plants of both inputs and their timing (inside analyze, once per input).

With --baseline PATH (an older checkout, e.g. a worktree of session5-base): synthesize and the blend
from scratch of both versions side by side, each side in a fresh process per round (alternating which
goes first), each set up as its `impress` command set up its own process (session5-base tuned glibc
malloc's thresholds; today nothing is changed): medians, new/old ratios, and the spread over rounds
(glibc's own heap behaviour differs from one process to the next).
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from scipy.fft import rfft  # noqa: E402
from scipy.spatial.transform import Rotation  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import CHECKOUT, as_the_command_ran, git_describe, run_side, sides, use_tree  # noqa: E402

M = use_tree(CHECKOUT) if "--side" not in sys.argv else use_tree(sys.argv[sys.argv.index("--side") + 1])
read_bvh = M("formats.bvh").read_bvh
Motion = M("motion").Motion
bvh_file = M("sample_data").bvh_file
_spectral = M("spectral")
Spectrum, analyze, blend, synthesize, time_shift = (_spectral.Spectrum, _spectral.analyze, _spectral.blend,
                                                     _spectral.synthesize, _spectral.time_shift)


def baseline_synthesize(std: Spectrum, cmp: Spectrum, w: float) -> Motion:
    """The same blend as synthesize(std, [(cmp, w)]) (a loop of the analysed cycles), one channel at a
    time: per channel, amplitude/phase blend and evaluation of its series at the output frames; per
    joint, scipy rotations."""
    n = std.cycles
    j = std.num_joints
    delta = time_shift(std, cmp)
    f = std.frequency + w * (cmp.frequency - std.frequency)
    frames = max(2, int(round(n * std.fps / f)))
    phase = np.arange(frames) * (n / frames) - w * delta
    k = max(std.coeffs.shape[1], cmp.coeffs.shape[1])
    bins = np.arange(1, k)
    e = np.exp(2j * np.pi * np.outer(phase, bins) / n)
    out = np.empty((frames, std.coeffs.shape[0]))
    for c in range(std.coeffs.shape[0]):
        a = np.zeros(k, complex)
        b = np.zeros(k, complex)
        a[: std.coeffs.shape[1]] = std.coeffs[c]
        b[: cmp.coeffs.shape[1]] = cmp.coeffs[c] * np.exp(2j * np.pi * np.arange(cmp.coeffs.shape[1]) * delta / n)
        dc = a[0].real + w * (b[0].real - a[0].real)
        pa, pb = np.angle(a[1:]), np.angle(b[1:])
        pa = np.where(np.abs(a[1:]) > 1e-12, pa, pb)
        pb = np.where(np.abs(b[1:]) > 1e-12, pb, pa)
        amp = np.abs(a[1:]) + w * (np.abs(b[1:]) - np.abs(a[1:]))
        ph = pa + w * (np.pi - np.mod(np.pi - (pb - pa), 2 * np.pi))
        out[:, c] = dc + (e @ (amp * np.exp(1j * ph))).real
        out[:, c] += (std.trend[c] + w * (cmp.trend[c] - std.trend[c])) * (n / 2.0)
    quats = np.empty((frames, j, 4))
    for jj in range(j):
        m0 = Rotation.from_quat(std.mean_rotations[jj])
        m1 = Rotation.from_quat(cmp.mean_rotations[jj])
        mean = m0 * Rotation.from_rotvec(w * (m0.inv() * m1).as_rotvec())
        quats[:, jj] = (mean * Rotation.from_rotvec(out[:, 3 * jj : 3 * jj + 3])).as_quat()
    # the root: heading, start point and stride
    r = std.root
    dh = np.pi - np.mod(np.pi - (cmp.heading - std.heading), 2 * np.pi)
    turn = Rotation.from_rotvec([0.0, std.heading + w * dh, 0.0])
    quats[:, r] = (turn * Rotation.from_quat(quats[:, r])).as_quat()
    trans = out[:, 3 * j :].reshape(frames, j, 3).copy()
    u = np.arange(frames) * (n / frames)
    stride = std.stride + w * (cmp.stride - std.stride)
    hor = np.stack([trans[:, r, 0] - std.trend[3 * j + 3 * r] * n / 2 - w * (cmp.trend[3 * j + 3 * r]
                    - std.trend[3 * j + 3 * r]) * n / 2 + u * stride[0], np.zeros(frames),
                    trans[:, r, 2] - (std.trend[3 * j + 3 * r + 2] + w * (cmp.trend[3 * j + 3 * r + 2]
                    - std.trend[3 * j + 3 * r + 2])) * n / 2 + u * stride[1]], axis=1)
    origin = std.origin + w * (cmp.origin - std.origin)
    trans[:, r, [0, 2]] = (turn.apply(hor) + origin)[:, [0, 2]]
    return Motion(std.skeleton, std.fps, trans, quats)


def median_ms(fn, repeat: int, clock=time.perf_counter) -> float:
    """Median time per call of fn (ms) on `clock` (wall time by default), after a warm-up."""
    for _ in range(3):
        fn()
    times = []
    for _ in range(repeat):
        t0 = clock()
        fn()
        times.append(clock() - t0)
    return float(np.median(times) * 1e3)


def pin_one_core() -> None:
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})


def side(repeat: int) -> dict:
    """This side's synthesize and blend from scratch, medians in ms (run in a process of its own)."""
    setup = as_the_command_ran(M)
    pin_one_core()
    normal = read_bvh(bvh_file("bandai/dataset-1_walk_normal_001.bvh"))
    sad = read_bvh(bvh_file("bandai/dataset-1_walk_sad_001.bvh"))
    s_std, s_cmp = analyze(normal), analyze(sad)
    return {"setup": setup,
            "synthesize": median_ms(lambda: synthesize(s_std, [(s_cmp, 0.5)]), repeat),
            "scratch": median_ms(lambda: synthesize(analyze(normal), [(analyze(sad), 0.5)]), max(repeat // 4, 10))}


def compare(baseline: str, rounds: int, repeat: int) -> int:
    trees = sides(baseline)
    print(f"synthesize and blend from scratch, {rounds} rounds (a fresh process per side and round), "
          f"{repeat} synthesize / {max(repeat // 4, 10)} blends per round, one core")
    got: dict[str, list[dict]] = {label: [] for label, _ in trees}
    for r in range(rounds):
        for label, tree in trees if r % 2 == 0 else trees[::-1]:
            got[label].append(run_side(Path(__file__), tree, ["--repeat", str(repeat)]))
    for label, tree in trees:
        print(f"  {label}: {tree} ({git_describe(tree)}): {got[label][0]['setup']}")
    print(f"{'':<22}{'old ms':>9}{'new ms':>9}{'new/old':>9}   per round new/old; old ms, new ms (min..max)")
    for k, title in (("synthesize", "synthesize"), ("scratch", "blend from scratch")):
        old = [g[k] for g in got["old"]]
        new = [g[k] for g in got["new"]]
        ratios = " ".join(f"{b / a:.2f}" for a, b in zip(old, new, strict=True))
        print(f"{title:<22}{statistics.median(old):9.3f}{statistics.median(new):9.3f}"
              f"{statistics.median(new) / statistics.median(old):9.3f}   {ratios}; "
              f"{min(old):.2f}..{max(old):.2f}, {min(new):.2f}..{max(new):.2f}")
    print(f"  rates, new: {1e3 / statistics.median(g['synthesize'] for g in got['new']):.0f} syntheses/s, "
          f"{1e3 / statistics.median(g['scratch'] for g in got['new']):.0f} blends from scratch/s")
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=200)
    ap.add_argument("--baseline", metavar="PATH", help="an older checkout to compare with (e.g. session5-base)")
    ap.add_argument("--rounds", type=int, default=8, help="with --baseline: rounds, a fresh process per side")
    ap.add_argument("--side", metavar="PATH", help=argparse.SUPPRESS)  # internal: run one side
    ap.add_argument("--feet-rounds", type=int, default=15, help="interleaved rounds of the feet's timing")
    args = ap.parse_args(argv)
    if args.side:
        print(json.dumps(side(args.repeat)))
        return 0
    if args.baseline:
        return compare(args.baseline, args.rounds, args.repeat)
    print("process: stock (impress changes nothing about it)")
    pin_one_core()
    normal = read_bvh(bvh_file("bandai/dataset-1_walk_normal_001.bvh"))
    sad = read_bvh(bvh_file("bandai/dataset-1_walk_sad_001.bvh"))
    s_std, s_cmp = analyze(normal), analyze(sad)
    res = synthesize(s_std, [(s_cmp, 0.5)], feet="keep")  # the spectral blend alone: what the baseline does
    base = baseline_synthesize(s_std, s_cmp, 0.5)
    assert base.num_frames == res.motion.num_frames
    dev = np.degrees((Rotation.from_quat(base.rotations.reshape(-1, 4)).inv()
                      * Rotation.from_quat(res.motion.rotations.reshape(-1, 4))).magnitude()).max()
    dev_t = np.abs(base.translations - res.motion.translations).max()
    print(f"inputs: {normal.skeleton.num_joints} joints; normal {normal.num_frames} frames, sad {sad.num_frames}; "
          f"3 cycles each ({s_std.frame_range}, {s_cmp.frame_range}); output {res.motion.num_frames} frames, "
          f"{s_std.coeffs.shape[0]} channels ({int((s_std.active | s_cmp.active).sum())} moving), "
          f"{max(s_std.coeffs.shape[1], s_cmp.coeffs.shape[1])} bins")
    print(f"baseline agrees with synthesize to {dev:.1e} deg and {dev_t:.1e} m (max over joints and frames)")
    r = args.repeat
    t_syn = median_ms(lambda: synthesize(s_std, [(s_cmp, 0.5)], feet="keep"), r)
    t_syn_clean = median_ms(lambda: synthesize(s_std, [(s_cmp, 0.5)]), r)
    t_base = median_ms(lambda: baseline_synthesize(s_std, s_cmp, 0.5), max(r // 4, 10))
    t_an_std = median_ms(lambda: analyze(normal), max(r // 4, 10))
    t_an_cmp = median_ms(lambda: analyze(sad), max(r // 4, 10))
    t_full = median_ms(lambda: synthesize(analyze(normal), [(analyze(sad), 0.5)]), max(r // 4, 10))
    t_blend = median_ms(lambda: blend(normal, [(sad, 0.5)]), r)
    print(f"{'synthesize feet=keep':<22}{t_syn:8.3f} ms  {1e3 / t_syn:8.0f} blends/s")
    print(f"{'synthesize (clean)':<22}{t_syn_clean:8.3f} ms  {1e3 / t_syn_clean:8.0f} blends/s (the default: footskate "
          "cleanup)")
    print(f"{'baseline (per channel)':<22}{t_base:8.3f} ms  {1e3 / t_base:8.0f} blends/s   "
          f"synthesize is {t_base / t_syn:.1f}x faster")
    print(f"{'analyze normal':<22}{t_an_std:8.3f} ms")
    print(f"{'analyze sad':<22}{t_an_cmp:8.3f} ms")
    print(f"{'blend from scratch':<22}{t_full:8.3f} ms  {1e3 / t_full:8.0f} blends/s (analyze x2 + synthesize)")
    print(f"{'blend() same motions':<22}{t_blend:8.3f} ms  {1e3 / t_blend:8.0f} blends/s (analyses remembered by "
          "content digest)")

    # Where synthesize's time goes: its steps, timed one by one on the same inputs.
    sy = M("spectral.synthesis")

    w = np.array([0.5])
    rows = int((s_std.active | s_cmp.active).sum())
    k = max(s_std.coeffs.shape[1], s_cmp.coeffs.shape[1])
    frames = res.motion.num_frames
    rng = np.random.default_rng(0)
    coeffs = rng.normal(size=(rows, k - 1)) + 1j * rng.normal(size=(rows, k - 1))
    ac = rng.normal(size=(2, rows, k - 1)) + 1j * rng.normal(size=(2, rows, k - 1))
    x = rng.normal(size=(s_std.coeffs.shape[0], frames)) * 0.1  # channel rows, as synthesize has them

    steps = [
        ("alignment (time_shift)", lambda: sy.time_shift(s_std, s_cmp)),
        ("amplitude/phase blend of the bins", lambda: sy._blend_bins(ac, w)),
        ("series at the output frames (inverse FFT)",
         lambda: sy._evaluate(coeffs, s_std.cycles, 0.1, frames, s_std.cycles / frames, float(s_std.cycles))),
        ("channels -> rotations, root travel, Motion", lambda: sy._to_motion(s_std, [(s_cmp, 0.5)], w, x, 30.0,
                                                                              s_std.num_joints)),
    ]
    print_steps("where synthesize's time goes (each step alone, median):", steps, t_syn, r,
                "the rest (padding, drift, means, info)")
    analyze_steps(sad, t_an_cmp, max(r // 4, 10))
    feet_costs(normal, sad, s_std, s_cmp, max(r // 10, 10), args.feet_rounds)
    return 0


def cpu_ms(fn, repeat: int) -> float:
    """Median CPU time of this process per call of fn (ms), after a warm-up."""
    return median_ms(fn, repeat, time.process_time)


def feet_costs(normal: Motion, sad: Motion, s_std: Spectrum, s_cmp: Spectrum, repeat: int, rounds: int) -> None:
    """The feet beside a blend from scratch without its cleanup (feet="keep"), in interleaved rounds."""
    feet_mod = M("spectral.feet")
    clean_feet, find_feet, window_timing = feet_mod.clean_feet, feet_mod.find_feet, feet_mod.window_timing
    blend_contacts = M("spectral.feet.blend").blend_contacts
    keep = synthesize(s_std, [(s_cmp, 0.5)], feet="keep")
    info = keep.info
    travel = np.array(info["loop_travel"])
    feet = find_feet(normal.skeleton)
    shift = time_shift(s_std, s_cmp)

    def detection() -> None:
        for m, s in ((normal, s_std), (sad, s_cmp)):  # as analyze does it
            window_timing(m, feet, s.selection.start, s.selection.period, s.cycles)

    def plants() -> None:
        blend_contacts(s_std, [(s_cmp, 0.5)], [shift], keep.motion, step=info["frequency"] / info["fps"],
                       shift=0.5 * shift, whole_cycles=True, cyclic=True)

    def cleanup() -> None:
        clean_feet(keep.motion, keep.contacts, feet, s_std.root, loop_travel=travel)

    def scratch() -> None:
        synthesize(analyze(normal), [(analyze(sad), 0.5)], feet="keep")

    report = clean_feet(keep.motion, keep.contacts, feet, s_std.root, loop_travel=travel)[1]
    t = np.array([[cpu_ms(fn, repeat) for fn in (scratch, cleanup, plants, detection)] for _ in range(rounds)])
    med = np.median(t, axis=0)
    ratio = np.median(t[:, 1:] / t[:, :1], axis=0)
    no_feet = np.median(t[:, 0] - t[:, 3])  # the blend from scratch less the detection in its analyses
    print(f"\nfeet (footskate cleanup) beside a blend from scratch, {rounds} interleaved rounds of {repeat} "
          f"(CPU ms, medians; % = median of the rounds' ratios); the blend: {keep.motion.num_frames} frames, "
          f"{report.plants} plants held, root lowered up to {100 * report.root_lowered_m:.1f} cm")
    print(f"  {'blend from scratch, feet=keep':<46}{med[0]:7.3f} ms  (its analyses detect the inputs' plants)")
    print(f"  {'  the same less that detection':<46}{no_feet:7.3f} ms  (the blend from scratch before the feet)")
    labels = ("cleanup (clean_feet: what feet=clean adds)", "plants from the inputs' timing (both modes)",
              "detection + timing of both inputs (analyze)")
    for label, ms, q in zip(labels, med[1:], ratio, strict=True):
        print(f"  {label:<46}{ms:7.3f} ms  {100 * q:5.1f}% of the blend from scratch, "
              f"{100 * ms / no_feet:5.1f}% of it before the feet")


def analyze_steps(motion: Motion, total: float, repeat: int) -> None:
    """Where analyze's time goes, on one input: its steps, timed one by one on the same data."""
    cy = M("spectral.cycles")
    qmean, rotation_vectors = M("rotations").qmean, M("spectral.channels").rotation_vectors
    _grid_size = M("spectral.spectra")._grid_size

    q, f, j = motion.rotations, motion.num_frames, motion.skeleton.num_joints
    ref = qmean(q, exact=False)
    det = rotation_vectors(q, ref).reshape(3 * j, f)
    det = det[det.std(axis=1) > 1e-4]
    sel = cy.select_cycles(det.T, motion.fps)
    a, b = sel.start, min(int(np.ceil(sel.end)) + 2, f)
    a0 = max(a - 2, 0)
    mean = qmean(q[a:b])
    rows = np.concatenate([rotation_vectors(q[a0:b], mean).reshape(3 * j, -1),
                           motion.translations[a0:b].transpose(1, 2, 0).reshape(3 * j, -1)])
    rows = rows[np.ptp(rows, axis=1) > 0]
    m = _grid_size(sel.period)
    grid = sel.start + np.arange(3 * m + 1) * (sel.period / m)
    spline = cy.FrameSpline(a0, rows, channels_first=True)
    series = spline.sample(grid)[:, :-1]
    steps = [
        ("detection channels (mean, rotation vectors)", lambda: rotation_vectors(q, qmean(q, exact=False))),
        ("cycle selection (period, refinement, start)", lambda: cy.select_cycles(det.T, motion.fps)),
        ("channels of the range (exact mean, vectors)", lambda: rotation_vectors(q[a0:b], qmean(q[a:b]))),
        ("spline through the range's channels", lambda: cy.FrameSpline(a0, rows, channels_first=True)),
        ("samples on the phase grid", lambda: spline.sample(grid)),
        ("FFT of the varying channels", lambda: rfft(series, axis=1)),
    ]
    print_steps(f"where analyze's time goes (the sad walk: {f} frames, {len(det)} detection channels, {len(rows)} "
                f"varying channels, {3 * m} grid samples; each step alone, median):", steps, total, repeat,
                "the rest (root frame, drift, checks, Spectrum)")


def print_steps(title: str, steps: list, total: float, repeat: int, rest_label: str) -> None:
    """Each (label, fn) step's median and share of `total` ms, and what the steps leave of it."""
    print("\n" + title)
    seen = 0.0
    for label, fn in steps:
        ms = median_ms(fn, repeat)
        seen += ms
        print(f"  {label:<46}{ms:7.3f} ms  {100 * ms / total:5.1f}%")
    rest = total - seen
    print(f"  {rest_label:<46}{rest:7.3f} ms  {100 * rest / total:5.1f}%")


if __name__ == "__main__":
    sys.exit(main())

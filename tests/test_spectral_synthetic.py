"""Synthesis against the analytic answer, on synthetic motions built from known harmonics.

Two motions of the same skeleton, each joint turning about its own fixed axis by
    theta_j(t) = m_j + sum_h A_jh cos(2 pi h f t + phi_jh),
at fundamentals whose periods are not a whole number of frames, with means of either sign. For a
weight w the answer is the same series with m, A, f linear in w and each phase moved by w times its
(wrapped) difference, up to one time shift for the whole body.
"""

from __future__ import annotations

import pickle

import numpy as np
import pytest
from impress.errors import InputError
from impress.motion import Motion, Skeleton
from impress.spectral import analyze, blend, synthesize
from scipy.optimize import minimize_scalar

FPS = 30.0
AXES = np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 0], [0, 1, 1], [1, 0, 1]], dtype=float)
AXES /= np.linalg.norm(AXES, axis=1, keepdims=True)
J = len(AXES)
H = 3


def _skeleton() -> Skeleton:
    parents = [-1, 0, 1, 2, 1, 4]
    offsets = [[0, 0.9, 0], [0, 0.1, 0], [0, 0.3, 0], [0, 0.3, 0], [0.2, 0, 0], [0, -0.4, 0]]
    return Skeleton(names=[f"j{i}" for i in range(J)], parents=parents, offsets=offsets)


def _params(seed: int, mean_sign: float):
    rng = np.random.default_rng(seed)
    means = mean_sign * rng.uniform(10, 40, J)  # degrees, one sign per motion
    amps = rng.uniform(5, 25, (J, H)) / np.arange(1, H + 1)
    phases = rng.uniform(-np.pi, np.pi, (J, H))
    return means, amps, phases


def _angles(t: np.ndarray, f: float, means, amps, phases) -> np.ndarray:
    """[T,J] degrees."""
    h = np.arange(1, H + 1)
    arg = 2 * np.pi * f * t[:, None, None] * h + phases[None]
    return means[None] + (amps[None] * np.cos(arg)).sum(axis=2)


def _motion_at(t: np.ndarray, f: float, params, speed: float):
    from scipy.spatial.transform import Rotation

    ang = np.radians(_angles(t, f, *params))
    quats = Rotation.from_rotvec((ang[..., None] * AXES[None]).reshape(-1, 3)).as_quat().reshape(len(t), J, 4)
    root = np.stack([0.02 * np.sin(2 * np.pi * f * t), 0.9 + 0.03 * np.cos(4 * np.pi * f * t), speed * t], axis=1)
    trans = np.broadcast_to(_skeleton().offsets, (len(t), J, 3)).copy()
    trans[:, 0] = root
    return trans, quats


def _motion(f: float, params, frames: int, speed: float) -> Motion:
    trans, quats = _motion_at(np.arange(frames) / FPS, f, params, speed)
    return Motion(_skeleton(), FPS, trans, quats)


F1, F2 = FPS / 31.37, FPS / 47.91  # periods of 31.37 and 47.91 frames
P1 = _params(1, +1.0)
P2 = list(_params(2, -1.0))
# The comparison's phases stay within 1.2 rad of the standard's: each phase difference is then
# unambiguous (the analytic answer is well defined) and the alignment finds it.
P2[2] = P1[2] + np.random.default_rng(3).uniform(-1.2, 1.2, (J, H))
STD = _motion(F1, P1, 200, 1.2)
CMP = _motion(F2, P2, 260, 0.8)


@pytest.fixture(scope="module")
def spectra():
    return analyze(STD), analyze(CMP)


def _rotation_angles(motion: Motion) -> np.ndarray:
    """[T,J] signed angle about each joint's axis, degrees (the motions turn about fixed axes)."""
    from scipy.spatial.transform import Rotation

    rv = Rotation.from_quat(motion.rotations.reshape(-1, 4)).as_rotvec().reshape(-1, J, 3)
    return np.degrees(np.einsum("tjk,jk->tj", rv, AXES))


def _analytic(w: float, t: np.ndarray) -> np.ndarray:
    m = P1[0] + w * (P2[0] - P1[0])
    a = P1[1] + w * (P2[1] - P1[1])
    d = np.angle(np.exp(1j * (P2[2] - P1[2])))
    p = P1[2] + w * d
    f = F1 + w * (F2 - F1)
    return _angles(t, f, m, a, p)


def _analytic_error(motion: Motion, w: float) -> float:
    """RMS (degrees) between a blend and the analytic answer for w, after the best time shift."""
    f = F1 + w * (F2 - F1)
    got = _rotation_angles(motion)
    t = np.arange(motion.num_frames) / motion.fps

    def err(tau: float) -> float:
        return float(np.sqrt(np.mean((got - _analytic(w, t + tau)) ** 2)))

    grid = np.linspace(0, 1 / f, 200, endpoint=False)
    tau0 = grid[int(np.argmin([err(x) for x in grid]))]
    best = minimize_scalar(err, bounds=(tau0 - 0.01, tau0 + 0.01), method="bounded", options={"xatol": 1e-7})
    return float(best.fun)


def test_detects_fractional_periods(spectra):
    s1, s2 = spectra
    assert s1.frequency == pytest.approx(F1, rel=2e-4)
    assert s2.frequency == pytest.approx(F2, rel=2e-4)
    assert s1.selection.score > 0.99 and s1.selection.periodicity_deg < 0.05
    for c in (1, 2, 4):  # any number of cycles that fits, the last one against the first (or the next)
        sel = analyze(CMP, cycles=c).selection
        assert sel.frequency == pytest.approx(F2, rel=5e-4) and sel.periodicity_deg < 0.05, c


@pytest.mark.parametrize("w", [-0.5, 0.25, 0.5, 1.5])
def test_blend_matches_analytic_answer(spectra, w):
    s1, s2 = spectra
    f = F1 + w * (F2 - F1)
    res = synthesize(s1, [(s2, w)], frames=int(3 * FPS / f), loop=False)
    assert res.info["frequency"] == pytest.approx(f, rel=3e-4)
    err = _analytic_error(res.motion, w)
    assert err < 0.1, f"w={w}: {err:.4f} deg RMS from the analytic answer"
    # The root walks at the blended stride and cadence (stride per cycle linear in w).
    stride = (1.2 / F1) + w * (0.8 / F2 - 1.2 / F1)
    travel = res.motion.root_translation[-1, 2] - res.motion.root_translation[0, 2]
    assert travel == pytest.approx(stride * f * res.motion.duration, rel=0.02)


@pytest.mark.parametrize("w", [-0.5, 0.25, 1.5])
def test_loop_period_is_one_over_f(spectra, w):
    s1, s2 = spectra
    f = F1 + w * (F2 - F1)
    res = synthesize(s1, [(s2, w)], cycles=10)
    frames = res.motion.num_frames
    assert abs(frames - 10 * FPS / f) <= 1.0  # within one output frame per 10 cycles
    # and the motion itself repeats at that period: measured by the same cycle detection
    measured = analyze(res.motion, cycles=9).selection.period
    assert abs(10 * measured - 10 * FPS / f) <= 1.0
    assert res.info["seamless"] and res.info["output_cycles"] == 10


def test_weights_zero_and_one_reproduce_inputs(spectra):
    s1, s2 = spectra
    for w, src, spec in ((0.0, STD, s1), (1.0, CMP, s2)):
        a, b = spec.frame_range
        res = synthesize(s1, [(s2, w)], frames=b - a, loop=False)
        d = _rotation_angles(res.motion) - _rotation_angles(src[a:b])
        assert np.sqrt(np.mean(d**2)) < 0.05
        assert np.abs(res.motion.translations - src.translations[a:b]).max() < 1e-3


def test_harmonic_truncation_keeps_lower_harmonics(spectra):
    s1, _ = spectra
    res = synthesize(s1, [], frames=100, loop=False, harmonics=2)
    assert res.info["harmonics"] == 2
    t = np.arange(100) / FPS
    means, amps, phases = P1
    a2 = amps.copy()
    a2[:, 2:] = 0
    got = _rotation_angles(res.motion)
    # reference: harmonics 1 and 2 only, aligned at the range start
    want = _angles(t + s1.selection.start / FPS, F1, means, a2, phases)
    assert np.sqrt(np.mean((got - want) ** 2)) < 0.1


def test_several_comparisons_are_linear(spectra):
    s1, s2 = spectra
    s3 = analyze(_motion(FPS / 38.2, _params(4, 1.0), 240, 1.0))
    res = synthesize(s1, [(s2, 0.5), (s3, 0.3), (s2, 0.2)])
    want = s1.frequency + 0.7 * (s2.frequency - s1.frequency) + 0.3 * (s3.frequency - s1.frequency)
    assert res.info["blended_frequency"] == pytest.approx(want)
    assert res.info["weights"] == [0.5, 0.3, 0.2] and len(res.info["comparison_frequencies"]) == 3
    # 0.5 + 0.2 of the same comparison is 0.7 of it
    same = synthesize(s1, [(s2, 0.7), (s3, 0.3)])
    assert np.allclose(same.motion.rotations, res.motion.rotations, atol=1e-9)


def test_spectrum_pickles(spectra):
    s1, s2 = spectra
    back = pickle.loads(pickle.dumps(s2))
    a = synthesize(s1, [(s2, 0.4)]).motion
    b = synthesize(s1, [(back, 0.4)]).motion
    assert np.array_equal(a.rotations, b.rotations)


def test_blend_is_analyze_plus_synthesize(spectra):
    s1, s2 = spectra
    res = blend(STD, [(CMP, 0.3)], harmonics=4)
    ref = synthesize(s1, [(s2, 0.3)], harmonics=4)
    assert np.allclose(res.motion.rotations, ref.motion.rotations)


def test_non_periodic_input_is_refused():
    rng = np.random.default_rng(5)
    frames = 240
    walk = np.cumsum(rng.normal(0, 0.03, (frames, J, 3)), axis=0)  # a random walk of rotations
    from scipy.spatial.transform import Rotation

    quats = Rotation.from_rotvec(walk.reshape(-1, 3)).as_quat().reshape(frames, J, 4)
    m = Motion.from_rotations(_skeleton(), FPS, np.zeros((frames, 3)), quats, metadata={"source": "drift.bvh"})
    with pytest.raises(InputError, match="drift.bvh.*no stable period"):
        analyze(m)
    # a chirp: it swings, but ever faster
    t = np.arange(frames) / FPS
    ang = np.radians(30) * np.sin(2 * np.pi * (0.3 * t + 0.25 * t**2))
    rv = ang[:, None, None] * AXES[None]
    quats = Rotation.from_rotvec(rv.reshape(-1, 3)).as_quat().reshape(frames, J, 4)
    with pytest.raises(InputError, match="no stable period"):
        analyze(Motion.from_rotations(_skeleton(), FPS, np.zeros((frames, 3)), quats))


def test_too_few_cycles_and_bad_weights(spectra):
    with pytest.raises(InputError, match="too few cycles"):
        analyze(STD[:90])  # 2.9 cycles of 31.37 frames
    with pytest.raises(InputError, match="too few cycles"):
        analyze(STD, cycles=7)
    s1, s2 = spectra
    with pytest.raises(InputError, match="extrapolate too far"):
        synthesize(s1, [(s2, 3.0)])
    with pytest.raises(InputError, match="analysed over"):
        synthesize(s1, [(analyze(CMP, cycles=2), 0.5)])
    # the documented range of weights, |w| <= WEIGHT_LIMIT (10), its ends included
    from impress.spectral import WEIGHT_LIMIT

    assert WEIGHT_LIMIT == 10.0
    for w in (10.5, -10.000001, float("inf"), float("nan")):
        with pytest.raises(InputError, match="outside the range -10 .. 10|not a number"):
            synthesize(s1, [(s2, w)])
    assert synthesize(s1, [(s2, -WEIGHT_LIMIT)]).info["weights"] == [-10.0]


def test_comparison_at_another_frame_rate(spectra):
    """A comparison captured at 60 fps blends as the same motion at 30 fps does."""
    s1, _ = spectra
    trans, quats = _motion_at(np.arange(520) / 60.0, F2, P2, 0.8)
    fast = Motion(_skeleton(), 60.0, trans, quats)
    s60 = analyze(fast)
    assert s60.frequency == pytest.approx(F2, rel=2e-4)
    b = synthesize(s1, [(s60, 0.5)], frames=150, loop=False).motion
    assert b.fps == 30.0
    assert _analytic_error(b, 0.5) < 0.1


def test_a_spinning_joint_is_refused():
    frames = 200
    t = np.arange(frames) / FPS
    ang = np.radians(175) * np.sin(2 * np.pi * F1 * t)  # swings through almost a full turn
    from scipy.spatial.transform import Rotation

    rv = np.zeros((frames, J, 3))
    rv[:, 2, 1] = ang
    quats = Rotation.from_rotvec(rv.reshape(-1, 3)).as_quat().reshape(frames, J, 4)
    with pytest.raises(InputError, match="'j2' turns"):
        analyze(Motion.from_rotations(_skeleton(), FPS, np.zeros((frames, 3)), quats))


def test_blend_remembers_analyses_by_content(spectra):
    """blend() analyses a motion once however many weights it is blended at, and never serves the
    analysis of one motion for another with different content."""
    from impress.spectral import synthesis

    synthesis._CACHE.clear()
    blend(STD, [(CMP, 0.1)])
    blend(STD, [(CMP, 0.9)])
    assert len(synthesis._CACHE) == 2
    slower = _motion(F1 * 0.9, P1, 220, 1.2)
    res = blend(STD, [(slower, 1.0)])
    assert len(synthesis._CACHE) == 3
    assert res.info["comparison_frequencies"][0] == pytest.approx(F1 * 0.9, rel=2e-4)


@pytest.mark.parametrize("w", [-0.5, 0.25, 1.5])
def test_a_length_in_frames_keeps_the_exact_tempo(spectra, w):
    """frames=F: exactly F frames at f = f_std + w (f_cmp - f_std), the analytic answer throughout (no
    jump where one analysed window hands over to the next)."""
    s1, s2 = spectra
    f = F1 + w * (F2 - F1)
    res = synthesize(s1, [(s2, w)], frames=317)
    assert res.motion.num_frames == 317 and res.info["frequency"] == pytest.approx(f, rel=3e-4)
    assert _analytic_error(res.motion, w) < 0.1
    measured = analyze(res.motion, cycles=max(1, int(317 * f / FPS) - 1)).selection.period
    assert abs(10 * measured - 10 * FPS / f) <= 1.0

"""Joint centres by least squares: the paper's Table 1 done better, hinges, outliers, degenerate input."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from impress.capture.simulate import multilink, simulate_take
from impress.errors import InputError
from impress.solve.centres import SidePrior, solve_centre
from scipy.spatial.transform import Rotation

TRUE_RANGE_CM = 21.1


def _ranges(period: float, seed: int) -> tuple[float, float]:
    motion, att = multilink(period, seconds=30.0, seed=seed)
    take = simulate_take(motion, att, seed=seed + 100)
    fit = solve_centre(take.rotation[:, 0], take.position[:, 0], take.rotation[:, 1], take.position[:, 1],
                       name="middle", sensors=("A", "B"))
    return float(np.linalg.norm(fit.center_in_parent)) * 100, float(np.linalg.norm(fit.center_in_child)) * 100


@pytest.mark.parametrize("kind,period", [("quick", 0.6), ("slow", 3.0)])
def test_table1_multilink(kind, period):
    """Paper: 21.00 +/- 1.65 cm (quick), 21.02 +/- 0.78 cm (slow). Ours: every mean within 0.2 cm of
    21.1 and every S.D. at most 0.3 cm, over three trials with MotionStar-like noise and a wandering centre."""
    trials = np.array([_ranges(period, seed) for seed in range(3)])  # [trial, sensor A/B] cm
    means, sds = trials.mean(axis=0), trials.std(axis=0, ddof=1)
    assert np.all(np.abs(means - TRUE_RANGE_CM) < 0.2), (kind, trials)
    assert np.all(sds <= 0.3), (kind, trials)


def _hinge_take(off_axis_deg: float, frames: int = 4000, seed: int = 0):
    """A knee-like hinge about the parent sensor's z axis (its inward axis is -z), sensors 5 cm off the
    bone axis; returns poses and the true centres."""
    rng = np.random.default_rng(seed)
    t = np.arange(frames) / 100.0
    flex = np.deg2rad(60) * (1 + np.sin(2 * np.pi * 0.4 * t + rng.uniform(0, 6)))
    wobble = np.deg2rad(off_axis_deg) * np.sin(2 * np.pi * np.array([[0.7], [1.1]]) * t).T
    rel = Rotation.from_euler("zxy", np.column_stack([flex, wobble]))
    swing = Rotation.from_euler("y", 0.4 * np.sin(t)[:, None])
    r_p = Rotation.from_rotvec(rng.normal(scale=0.3, size=(frames, 3))) * swing
    c_p = np.array([0.20, 0.0, -0.05])  # 20 cm along the bone, 5 cm deep (inward = -z)
    c_c = np.array([-0.18, 0.0, -0.05])
    t_p = np.column_stack([np.sin(t), 1 + 0.1 * np.cos(t), 1.0 + 0.0 * t])
    r_c = r_p * rel
    centre = t_p + r_p.apply(c_p)
    t_c = centre - r_c.apply(c_c)
    r_pm, r_cm = r_p.as_matrix(), r_c.as_matrix()
    noise = np.random.default_rng(seed + 1)
    t_p = t_p + noise.normal(scale=0.002, size=t_p.shape)
    t_c = t_c + noise.normal(scale=0.002, size=t_c.shape)
    jitter = Rotation.from_rotvec(noise.normal(scale=np.deg2rad(0.2), size=(frames, 3))).as_matrix()
    return r_pm, t_p, jitter @ r_cm, t_c, c_p, c_c


def test_hinge_reports_conditioning_and_takes_bone_radius_prior():
    r_p, t_p, r_c, t_c, c_p, c_c = _hinge_take(off_axis_deg=0.0)
    prior = SidePrior(0.05, np.array([0.0, 0.0, -1.0]), np.array([1.0, 0.0, 0.0]))
    free = solve_centre(r_p, t_p, r_c, t_c, name="knee")
    fixed = solve_centre(r_p, t_p, r_c, t_c, name="knee", priors=(prior, prior))
    assert free.condition > 50  # a hinge: the centre is free along its axis
    assert abs(abs(free.weak_axis[2]) - 1) < 0.05  # ... which is the parent's z axis
    assert np.linalg.norm(fixed.center_in_parent - c_p) < 0.003
    assert np.linalg.norm(fixed.center_in_child - c_c) < 0.003
    assert fixed.prior_shift > 0.0
    assert np.linalg.norm(free.center_in_parent[:2] - c_p[:2]) < 0.003  # off-axis components: the data's


def test_robust_to_outlier_frames():
    r_p, t_p, r_c, t_c, c_p, c_c = _hinge_take(off_axis_deg=25.0)
    rng = np.random.default_rng(5)
    bad = rng.choice(len(t_p), size=len(t_p) // 25, replace=False)  # 4% of frames knocked by 5-30 cm
    t_c = t_c.copy()
    t_c[bad] += rng.normal(scale=0.15, size=(len(bad), 3))
    robust = solve_centre(r_p, t_p, r_c, t_c, name="elbow")
    plain = solve_centre(r_p, t_p, r_c, t_c, name="elbow", robust=False)
    assert np.linalg.norm(robust.center_in_parent - c_p) < 0.002
    assert robust.outliers >= 0.9 * len(bad)
    assert np.linalg.norm(plain.center_in_parent - c_p) > np.linalg.norm(robust.center_in_parent - c_p)


def test_joint_that_never_moves_is_named():
    r_p, t_p, r_c, t_c, *_ = _hinge_take(off_axis_deg=0.0)
    with pytest.raises(InputError, match=r"joint 'elbow_l' never moves.*'upperarm_l' and 'forearm_l'"):
        solve_centre(r_p, t_p, r_p, t_c, name="elbow_l", sensors=("upperarm_l", "forearm_l"))


def test_fewer_frames_than_unknowns_is_named():
    r_p, t_p, r_c, t_c, *_ = _hinge_take(off_axis_deg=20.0, frames=5)
    with pytest.raises(InputError, match=r"joint 'knee_r': only 5 frames.*6 unknowns"):
        solve_centre(r_p, t_p, r_c, t_c, name="knee_r")


def test_dropped_sensor_frames_are_excluded():
    r_p, t_p, r_c, t_c, c_p, _ = _hinge_take(off_axis_deg=25.0)
    valid = np.ones(len(t_p), dtype=bool)
    valid[:3000] = False
    t_c = t_c.copy()
    t_c[:3000] = np.nan
    fit = solve_centre(r_p, t_p, r_c, t_c, valid=valid, name="wrist")
    assert fit.frames == len(t_p) - 3000
    assert np.linalg.norm(fit.center_in_parent - c_p) < 0.003
    with pytest.raises(InputError, match="joint 'wrist': only 0 frames"):
        solve_centre(r_p, t_p, r_c, t_c, valid=np.zeros(len(t_p), dtype=bool), name="wrist")


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(12, 400))
def test_exact_data_gives_the_exact_centre_anywhere(seed, n):
    """Noise-free poses of any two bodies sharing a ball joint, anywhere in the transmitter's field, give
    back the joint's centre in both frames exactly."""
    rng = np.random.default_rng(seed)
    c_p, c_c = rng.uniform(-0.4, 0.4, 3), rng.uniform(-0.4, 0.4, 3)
    r_p = Rotation.random(n, random_state=rng.integers(1 << 31))
    rel = Rotation.from_rotvec(rng.normal(scale=0.6, size=(n, 3)))
    r_c = r_p * rel
    t_p = rng.uniform(-2, 2, (n, 3))
    centre = t_p + r_p.apply(c_p)
    t_c = centre - r_c.apply(c_c)
    fit = solve_centre(r_p.as_matrix(), t_p, r_c.as_matrix(), t_c)
    np.testing.assert_allclose(fit.center_in_parent, c_p, atol=1e-7)
    np.testing.assert_allclose(fit.center_in_child, c_c, atol=1e-7)
    assert fit.rms_residual < 1e-7

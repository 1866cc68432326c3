"""Features of synthetic motions with known analytic values (to 0.5%), and the name heuristics."""

from __future__ import annotations

import math

import numpy as np
import pytest
from impress.analysis import features_of
from impress.analysis.joints import body_map, side_and_base
from impress.analysis.kinematics import angular_velocity, derivative, peak, time_mean
from impress.motion import Motion, Skeleton
from scipy.spatial.transform import Rotation

FPS = 30.0
F_HZ = 1.0
SECONDS = 4.0
REL = 0.005  # the 0.5%


def _t() -> np.ndarray:
    return np.arange(int(SECONDS * FPS) + 1) / FPS


def _motion(names, parents, offsets, rotvecs, translations=None) -> Motion:
    sk = Skeleton(names=names, parents=parents, offsets=offsets)
    f = rotvecs.shape[0]
    trans = np.broadcast_to(sk.offsets, (f, len(names), 3)).copy() if translations is None else translations
    quats = Rotation.from_rotvec(rotvecs.reshape(-1, 3)).as_quat().reshape(f, len(names), 4)
    return Motion(sk, FPS, trans, quats)


def _arm(amp_deg: float, phase: float, speed: float = 0.0, length: float = 0.5) -> Motion:
    """Hips travelling along x at `speed`; UpperArm_R swinging amp_deg * sin(2 pi f t + phase) about an
    oblique axis; Hand_R at `length` below the shoulder."""
    t = _t()
    theta = np.radians(amp_deg) * np.sin(2 * np.pi * F_HZ * t + phase)
    axis = np.array([0.6, 0.0, 0.8])  # perpendicular to the hand offset: a circle of radius `length`
    rv = np.zeros((len(t), 3, 3))
    rv[:, 1] = theta[:, None] * axis
    offsets = [[0, 1.0, 0], [0.2, 0.5, 0], [0, -length, 0]]
    trans = np.broadcast_to(np.array(offsets, float), (len(t), 3, 3)).copy()
    trans[:, 0, 0] = speed * t
    return _motion(("Hips", "UpperArm_R", "Hand_R"), [-1, 0, 1], offsets, rv, trans)


def close(value: float, expected: float, rel: float = REL) -> bool:
    return math.isfinite(value) and abs(value - expected) <= rel * abs(expected)


@pytest.mark.parametrize("phase", [0.0, 0.37, 1.9])
def test_swinging_joint_matches_analytic_values(phase):
    amp = 35.0
    length = 0.5
    feats = features_of(_arm(amp, phase, length=length))
    a = np.radians(amp)
    assert close(feats["fundamental_hz"], F_HZ)
    assert close(feats["period_s"], 1 / F_HZ)
    assert feats["periodicity"] > 0.99
    assert close(feats["cycles"], SECONDS * F_HZ)
    assert close(feats["rom_deg:UpperArm_R"], 2 * amp)
    assert close(feats["ang_speed_peak_dps:UpperArm_R"], 2 * np.pi * F_HZ * amp)
    assert close(feats["ang_speed_dps:UpperArm_R"], 4 * F_HZ * amp)
    # the hand moves on a circle of radius `length`: speed = length * |theta'|
    assert close(feats["speed_peak_mps:Hand_R"], length * 2 * np.pi * F_HZ * a)
    assert close(feats["speed_mps:Hand_R"], length * 4 * F_HZ * a)
    assert close(feats["body_path_m_per_cycle:Hand_R"], length * 4 * a)
    # a pure sinusoid has all its variance in the first harmonic
    assert feats["harmonic_energy_frac:h1"] > 0.999
    assert close(feats["harmonic_centroid_hz"], F_HZ)
    # joints that do not move have zero range and speed (real zeros, not missing values)
    assert feats["rom_deg:Hips"] == pytest.approx(0, abs=1e-6)
    assert feats["ang_speed_peak_dps:Hand_R"] == pytest.approx(0, abs=1e-6)


def test_root_moving_at_known_speed():
    v = 1.3
    feats = features_of(_arm(20.0, 0.4, speed=v))
    assert close(feats["root_speed_mps"], v)
    assert close(feats["travel_speed_mps"], v)
    assert close(feats["root_height_m"], 1.0)
    assert feats["root_bob_m"] == pytest.approx(0, abs=1e-9)
    # the body-relative path does not see the travel
    assert close(feats["body_path_m_per_cycle:Hand_R"], 0.5 * 4 * np.radians(20.0))
    # no feet: not a walk, whatever the speed
    assert math.isnan(feats["stride_length_m"]) and math.isnan(feats["cadence_steps_per_min"])


@pytest.mark.parametrize("phase, b", [(0.0, 0.12), (1.3, 0.31)])
def test_translating_effector_jerk_and_speed(phase, b):
    """Hand_R translated by B sin(2 pi f t): speed 4fB mean, 2 pi f B peak, RMS jerk B (2 pi f)^3 / sqrt 2."""
    t = _t()
    offsets = [[0, 1.0, 0], [0.3, 0.4, 0], [0, 0.2, 0]]
    trans = np.broadcast_to(np.array(offsets, float), (len(t), 3, 3)).copy()
    trans[:, 1, 0] += b * np.sin(2 * np.pi * F_HZ * t + phase)
    rv = np.zeros((len(t), 3, 3))
    rv[:, 2, 0] = np.radians(10) * np.sin(2 * np.pi * F_HZ * t)  # a spine that sways: the rotations' period
    m = _motion(("Hips", "Hand_R", "Spine"), [-1, 0, 0], offsets, rv, trans)
    feats = features_of(m)
    w = 2 * np.pi * F_HZ
    assert close(feats["speed_mps:Hand_R"], 4 * F_HZ * b)
    assert close(feats["speed_peak_mps:Hand_R"], w * b)
    assert close(feats["jerk_rms_mps3:Hand_R"], b * w**3 / np.sqrt(2))
    # dimensionless jerk of any sinusoid: (B w^3 / sqrt 2) T^3 / (4 B) = (2 pi)^3 / (4 sqrt 2)
    assert close(feats["jerk_dimless:Hand_R"], (2 * np.pi) ** 3 / (4 * np.sqrt(2)))


def test_missing_effectors_are_nan_not_zero():
    feats = features_of(_arm(20.0, 0.0))
    for col in ("speed_mps:Hand_L", "speed_mps:Foot_R", "jerk_rms_mps3:Head", "hand_spread_m"):
        assert math.isnan(feats[col]), col
    assert not any(k.startswith("rom_deg:") and k.endswith("_L") for k in feats)


def _walker(v: float, amp_deg: float = 25.0, amp_r: float | None = None, hz: float = F_HZ) -> Motion:
    """Two legs swinging in antiphase about the lateral axis at `hz`, pelvis travelling along +z at v."""
    t = _t()
    a_l = np.radians(amp_deg)
    a_r = np.radians(amp_r if amp_r is not None else amp_deg)
    names = ("Hips", "UpperLeg_L", "Foot_L", "UpperLeg_R", "Foot_R", "Spine", "Head", "Hand_L", "Hand_R")
    parents = [-1, 0, 1, 0, 3, 0, 5, 5, 5]
    offsets = [[0, 0.9, 0], [0.1, 0, 0], [0, -0.85, 0], [-0.1, 0, 0], [0, -0.85, 0], [0, 0.3, 0],
               [0, 0.4, 0], [0.35, 0.1, 0], [-0.35, 0.1, 0]]
    rv = np.zeros((len(t), len(names), 3))
    rv[:, 1, 0] = a_l * np.sin(2 * np.pi * hz * t)
    rv[:, 3, 0] = -a_r * np.sin(2 * np.pi * hz * t)
    trans = np.broadcast_to(np.array(offsets, float), (len(t), len(names), 3)).copy()
    trans[:, 0, 2] = v * t
    return _motion(names, parents, offsets, rv, trans)


def test_walk_stride_cadence_symmetry_and_extent():
    v = 1.2
    feats = features_of(_walker(v))
    assert close(feats["stride_length_m"], v / F_HZ)
    assert close(feats["cadence_steps_per_min"], 120 * F_HZ)
    assert feats["lr_rom_asym_pct"] == pytest.approx(0, abs=1e-6)
    assert feats["lr_speed_asym_pct"] == pytest.approx(0, abs=1e-3)
    assert feats["lr_speed_corr_halfcycle"] > 0.999  # right leg = left leg half a cycle later
    # still hands 0.7 m apart; the joints' box: 0.7 wide (hands), 0.9 + 0.7 high (feet to head)
    assert close(feats["hand_spread_m"], 0.7) and close(feats["hand_spread_peak_m"], 0.7)
    assert close(feats["bbox_width_m"], 0.7)
    foot_height = 0.85 * np.cos(np.radians(25.0) * np.sin(2 * np.pi * F_HZ * _t()))
    assert close(feats["bbox_height_m"], 0.7 + float(time_mean(foot_height)))
    # asymmetric legs: symmetry index 200 |L - R| / (L + R) of the two hips' ranges
    feats = features_of(_walker(v, amp_deg=30.0, amp_r=20.0))
    assert close(feats["rom_deg:UpperLeg_L"], 60.0) and close(feats["rom_deg:UpperLeg_R"], 40.0)
    assert close(feats["lr_rom_asym_pct"], 200 * 20 / 100)


def test_standing_still_is_not_a_walk():
    feats = features_of(_walker(0.0))
    assert close(feats["fundamental_hz"], F_HZ)
    assert math.isnan(feats["stride_length_m"]) and math.isnan(feats["cadence_steps_per_min"])


def test_aperiodic_motion_has_no_fundamental():
    t = _t()
    rv = np.zeros((len(t), 3, 3))
    rv[:, 1, 2] = np.radians(60) * t / t[-1]  # a single slow turn
    m = _motion(("Hips", "UpperArm_R", "Hand_R"), [-1, 0, 1], [[0, 1, 0], [0.2, 0.5, 0], [0, -0.5, 0]], rv)
    feats = features_of(m)
    assert math.isnan(feats["fundamental_hz"]) and math.isnan(feats["body_path_m_per_cycle:Hand_R"])
    assert close(feats["rom_deg:UpperArm_R"], 60.0)
    assert close(feats["ang_speed_dps:UpperArm_R"], 60.0 / SECONDS)


def test_primitives_are_fourth_order():
    t = _t()
    x = np.sin(2 * np.pi * F_HZ * t + 0.3)[:, None]
    d = derivative(x, 1 / FPS)[:, 0]
    assert np.abs(d - 2 * np.pi * np.cos(2 * np.pi * t + 0.3)).max() < 2e-3 * 2 * np.pi
    theta = 0.7 * np.sin(2 * np.pi * t + 0.4)
    q = Rotation.from_rotvec(np.outer(theta, [0, 0.6, 0.8])).as_quat()[:, None]
    w = np.linalg.norm(angular_velocity(q, 1 / FPS)[:, 0], axis=-1)
    assert np.abs(w - np.abs(2 * np.pi * 0.7 * np.cos(2 * np.pi * t + 0.4))).max() < 2e-3 * 2 * np.pi * 0.7
    assert float(peak(np.cos(2 * np.pi * t[:40] + 0.2)[:, None])[0]) == pytest.approx(1.0, abs=1e-4)


@pytest.mark.parametrize(
    "name, expected",
    [
        ("Hand_L", ("L", "hand")), ("RightFoot", ("R", "foot")), ("lhand", ("L", "hand")),
        ("LHipJoint", ("L", "hipjoint")), ("mixamorig:LeftHand", ("L", "hand")), ("Head", (None, "head")),
        ("Toes_R", ("R", "toes")), ("Spine", (None, "spine")), ("l_wrist", ("L", "wrist")),
    ],
)
def test_side_and_base(name, expected):
    assert side_and_base(name) == expected


def test_body_map_on_cmu_and_bandai(bvh_path):
    from impress.formats.bvh import read_bvh

    for rel, want in [
        ("bandai/dataset-1_walk_normal_001.bvh", {"Hand_L": "Hand_L", "Foot_R": "Foot_R", "Head": "Head"}),
        ("cmu/131_01.bvh", {"Hand_L": "lhand", "Hand_R": "rhand", "Foot_L": "LeftAnkle", "Head": "Head"}),
    ]:
        sk = read_bvh(bvh_path(rel)).skeleton
        bm = body_map(sk)
        assert sk.names[bm.pelvis] == "Hips"
        assert {k: sk.names[bm.effectors[k]] for k in want} == want
        assert bm.hips is not None and len(bm.pairs) >= 6

"""impress.rotations against scipy.spatial.transform.Rotation: random batches, hypothesis examples, and the
edge cases (identity, half turns, the double cover q ~ -q, every intrinsic Euler order a BVH joint can have)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import scipy.linalg
from hypothesis import example, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from impress import rotations as rot
from scipy.spatial.transform import Rotation, Slerp

TAIT_BRYAN = ["".join(p) for p in itertools.permutations("XYZ")]  # the six orders of a 3-channel BVH joint
BVH_ORDERS = TAIT_BRYAN + ["ZX", "XY", "YZ", "XZ", "Z", "X", "Y"]  # and joints with fewer rotation channels
HALF_TURNS = np.pi * np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1], [0.6, 0.8, 0], [0, -0.6, 0.8], [-1, 0, 0.0]])


def random_quats(n: int, seed: int = 0) -> np.ndarray:
    """n unit quaternions: uniform rotations with random signs, plus identity, -identity and half turns."""
    q = Rotation.random(n, random_state=seed).as_quat()
    q *= np.where(np.random.default_rng(seed).random(n) < 0.5, -1.0, 1.0)[:, None]
    special = np.concatenate([[[0, 0, 0, 1.0], [0, 0, 0, -1.0]], Rotation.from_rotvec(HALF_TURNS).as_quat()])
    return np.concatenate([q, special, -special])


def same_rotation(a: np.ndarray, b: np.ndarray, atol: float = 1e-12) -> None:
    """Quaternions a and b are the same rotations (either sign of each)."""
    np.testing.assert_allclose(np.abs(np.sum(a * b, axis=-1)), 1.0, atol=atol)


unit = (
    arrays(np.float64, 4, elements=st.floats(-1, 1, allow_nan=False))
    .filter(lambda v: np.linalg.norm(v) > 1e-3)
    .map(lambda v: v / np.linalg.norm(v))
)
angles_deg = arrays(np.float64, 3, elements=st.floats(-720, 720, allow_nan=False))


# ---- quaternion algebra ---------------------------------------------------------------------------
def test_qmul_is_scipys_composition_and_qconj_its_inverse():
    a, b = random_quats(3000, 1), random_quats(3000, 2)
    np.testing.assert_allclose(rot.qmul(a, b), (Rotation.from_quat(a) * Rotation.from_quat(b)).as_quat(), atol=1e-15)
    same_rotation(rot.qconj(a), Rotation.from_quat(a).inv().as_quat())
    same_rotation(rot.qmul(a, rot.qconj(a)), np.tile(rot.IDENTITY, (len(a), 1)))
    # broadcasting: one quaternion times many
    np.testing.assert_allclose(rot.qmul(a[:1], b), rot.qmul(np.repeat(a[:1], len(b), 0), b), atol=0)


def test_qrotate_is_scipys_apply_for_either_sign():
    q = random_quats(500, 5)
    v = np.random.default_rng(5).normal(size=(len(q), 3))
    np.testing.assert_allclose(rot.qrotate(q, v), Rotation.from_quat(q).apply(v), atol=1e-12)
    np.testing.assert_allclose(rot.qrotate(-q, v), rot.qrotate(q, v), atol=1e-12)
    # broadcasting: one rotation for many vectors, and [F,J] arrays of each
    np.testing.assert_allclose(rot.qrotate(q[:1], v), Rotation.from_quat(q[0]).apply(v), atol=1e-12)
    np.testing.assert_allclose(rot.qrotate(q.reshape(-1, 2, 4)[:10], v.reshape(-1, 2, 3)[:10]).reshape(-1, 3),
                               Rotation.from_quat(q[:20]).apply(v[:20]), atol=1e-12)


def test_qmul_matrix_is_left_multiplication():
    a, p = random_quats(200, 3), random_quats(200, 4)
    np.testing.assert_allclose(np.einsum("nij,nj->ni", rot.qmul_matrix(a), p), rot.qmul(a, p), atol=1e-15)
    np.testing.assert_array_equal(rot.qmul_matrix(a, inverse=True), rot.qmul_matrix(rot.qconj(a)))


@pytest.mark.parametrize("axis", [(0.0, 1.0, 0.0), (1.0, 0.0, 0.0), (0.0, 0.6, -0.8)])
@pytest.mark.parametrize("angle", [0.0, 0.3, -2.0, np.pi, 4.0])
def test_quat_from_axis_angle_is_from_rotvec(axis, angle):
    got = rot.quat_from_axis_angle(axis, angle)
    same_rotation(got, Rotation.from_rotvec(np.asarray(axis) * angle).as_quat(), atol=1e-15)
    assert got[3] == pytest.approx(np.cos(angle / 2))


@given(unit, unit)
@example(np.array([0, 0, 0, 1.0]), np.array([1.0, 0, 0, 0]))
def test_qmul_agrees_with_scipy_on_any_pair(a, b):
    ours = rot.matrix_from_quat(rot.qmul(a, b))
    np.testing.assert_allclose(ours, (Rotation.from_quat(a) * Rotation.from_quat(b)).as_matrix(), atol=1e-14)


def test_qlog_is_as_rotvec_for_both_signs_of_each_quaternion():
    q = random_quats(5000, 5)
    ref = Rotation.from_quat(q).as_rotvec()
    ours = rot.qlog(q)
    off_half_turn = np.linalg.norm(ref, axis=1) < np.pi - 1e-9  # at pi, axis * pi and -axis * pi are one rotation
    np.testing.assert_allclose(ours[off_half_turn], ref[off_half_turn], atol=1e-14)
    np.testing.assert_allclose(rot.qlog(-q), ours, atol=0)  # the double cover: q and -q have one log
    assert np.all(np.linalg.norm(ours, axis=1) <= np.pi + 1e-12)
    np.testing.assert_allclose(np.linalg.norm(rot.qlog(Rotation.from_rotvec(HALF_TURNS).as_quat()), axis=1), np.pi)
    np.testing.assert_array_equal(rot.qlog(rot.IDENTITY), np.zeros(3))


def test_qexp_is_from_rotvec_and_inverts_qlog():
    rng = np.random.default_rng(6)
    r = np.concatenate([rng.normal(0, 1.5, (3000, 3)), rng.normal(0, 1e-9, (50, 3)), np.zeros((1, 3)), HALF_TURNS])
    q = rot.qexp(r)
    np.testing.assert_allclose(q, Rotation.from_rotvec(r).as_quat(), atol=1e-15)
    inside = np.linalg.norm(r, axis=1) < np.pi - 1e-9
    assert np.all(q[inside, 3] >= 0)
    np.testing.assert_allclose(rot.qlog(q)[inside], r[inside], atol=1e-12)
    same_rotation(rot.qexp(rot.qlog(random_quats(500, 7))), random_quats(500, 7))


def test_qlog_and_qexp_on_another_axis_match_the_trailing_layout():
    q = random_quats(60, 8)[:60].reshape(5, 12, 4)
    chan = np.ascontiguousarray(q.transpose(1, 2, 0))  # [12,4,5]: components on axis 1
    np.testing.assert_array_equal(rot.qlog(chan, axis=1), rot.qlog(q).transpose(1, 2, 0))
    out = np.empty((12, 3, 5))
    assert rot.qlog(chan, axis=1, out=out) is out
    r = rot.qlog(q)
    np.testing.assert_array_equal(rot.qexp(np.ascontiguousarray(r.transpose(1, 2, 0)), axis=1),
                                  rot.qexp(r).transpose(1, 2, 0))


@given(unit, unit, st.floats(0, 1))
@example(np.array([0, 0, 0, 1.0]), np.array([0, 0, 0, -1.0]), 0.5)  # the same rotation, opposite signs
@example(np.array([0, 0, 0, 1.0]), np.array([0, 1.0, 0, 0]), 0.25)  # a half turn apart
def test_qslerp_matches_scipys_slerp(a, b, t):
    ours = rot.qslerp(a, b, t)
    if abs(a @ b) < 1e-9:  # exactly a half turn apart: both ways round are shortest
        np.testing.assert_allclose(rot.qangle(ours, a), t * np.pi, atol=1e-9)
        return
    ref = Slerp([0.0, 1.0], Rotation.from_quat([a, b]))([t]).as_quat()[0]
    same_rotation(ours, ref, atol=1e-12)
    assert ours @ a >= 0 or t > 0.5  # it starts from a's sign


def test_qslerp_broadcasts_fractions_over_frames_and_hits_the_ends():
    a, b = random_quats(24, 9), random_quats(24, 10)  # 24 + the 16 special ones each
    t = np.linspace(0, 1, 40)
    got = rot.qslerp(a.reshape(8, 5, 4), b.reshape(8, 5, 4), t.reshape(8, 5))
    np.testing.assert_allclose(got.reshape(40, 4), [rot.qslerp(x, y, s) for x, y, s in zip(a, b, t, strict=True)],
                               atol=1e-15)
    np.testing.assert_allclose(rot.qslerp(a, b, 0.0), a, atol=1e-15)
    same_rotation(rot.qslerp(a, b, 1.0), b)


def test_qmean_is_scipys_chordal_mean():
    rng = np.random.default_rng(11)
    centre = Rotation.random(6, random_state=12)
    spread = Rotation.from_rotvec(rng.normal(0, 0.4, (300, 6, 3)).reshape(-1, 3))
    q = (spread * Rotation.from_quat(np.tile(centre.as_quat(), (300, 1)))).as_quat().reshape(300, 6, 4)
    q *= np.where(rng.random((300, 6, 1)) < 0.5, -1.0, 1.0)  # signs do not matter
    ours = rot.qmean(q)
    for j in range(6):
        same_rotation(ours[j], Rotation.from_quat(q[:, j]).mean().as_quat(), atol=1e-12)
    assert np.all(np.sum(ours * q[0], axis=1) >= 0)  # in the first frame's hemisphere
    same_rotation(rot.qmean(q[:, 2]), ours[2], atol=1e-15)  # [F,4] -> [4]
    rough = rot.qmean(q, exact=False)
    assert np.max(rot.qangle(rough, ours)) < 0.05  # central to first order in the spread


def test_qangle_and_qcanonical():
    a, b = random_quats(1000, 13), random_quats(1000, 14)
    ref = (Rotation.from_quat(a).inv() * Rotation.from_quat(b)).magnitude()
    np.testing.assert_allclose(rot.qangle(a, b), ref, atol=1e-7)  # arccos near 0 and pi: ~sqrt(eps)
    np.testing.assert_allclose(rot.qangle(a, -a), 0.0, atol=1e-7)
    c = rot.qcanonical(a)
    assert np.all(c[:, 3] >= 0)
    same_rotation(c, a, atol=1e-15)


# ---- Euler angles ---------------------------------------------------------------------------------
@pytest.mark.parametrize("order", BVH_ORDERS)
def test_quat_from_euler_is_scipys_intrinsic_from_euler(order):
    rng = np.random.default_rng(15)
    ang = np.concatenate([rng.uniform(-400, 400, (2000, len(order))), np.zeros((1, len(order))),
                          np.full((1, len(order)), 180.0), np.full((1, len(order)), -90.0)])
    ours = rot.quat_from_euler(ang, order)
    ref = Rotation.from_euler(order, ang, degrees=True).as_quat()  # uppercase: intrinsic, Rz @ Rx @ Ry for ZXY
    same_rotation(ours, ref)
    same_rotation(rot.quat_from_euler(np.deg2rad(ang), order, degrees=False), ours, atol=1e-15)
    np.testing.assert_allclose(rot.matrix_from_euler(ang, order), Rotation.from_euler(order, ang, degrees=True)
                               .as_matrix(), atol=1e-14)


def test_intrinsic_order_is_the_product_of_the_channel_matrices_in_file_order():
    a, b, c = 30.0, -50.0, 110.0
    m = rot.matrix_from_euler([a, b, c], "ZXY")
    rz, rx, ry = (Rotation.from_euler(ax, v, degrees=True).as_matrix() for ax, v in (("z", a), ("x", b), ("y", c)))
    np.testing.assert_allclose(m, rz @ rx @ ry, atol=1e-15)
    assert rot.quat_from_euler(np.zeros((3, 0)), "").tolist() == [[0, 0, 0, 1.0]] * 3


@pytest.mark.parametrize("order", TAIT_BRYAN)
def test_euler_from_quat_is_scipys_as_euler_and_inverts_quat_from_euler(order):
    q = random_quats(3000, 16)
    np.testing.assert_allclose(rot.euler_from_quat(q, order), Rotation.from_quat(q).as_euler(order, degrees=True),
                               atol=1e-12)
    np.testing.assert_allclose(rot.euler_from_quat(q, order, degrees=False), Rotation.from_quat(q).as_euler(order),
                               atol=1e-14)
    same_rotation(rot.quat_from_euler(rot.euler_from_quat(q, order), order), q)


@given(angles_deg, st.sampled_from(BVH_ORDERS))
@example(np.array([0.0, 0.0, 0.0]), "ZXY")
@example(np.array([10.0, 135.0, 0.0]), "ZX")  # middle angle past 90: the solution with no third angle
@example(np.array([180.0, 180.0, 0.0]), "XY")
@example(np.array([-179.0, 0.0, 0.0]), "Y")
@settings(max_examples=300)
@pytest.mark.filterwarnings("ignore:Gimbal lock detected")  # scipy's, where the middle angle is +-90
def test_euler_round_trip_for_every_bvh_order(angles, order):
    k = len(order)
    q = rot.quat_from_euler(angles[None, :k], order)
    back = rot.euler_from_quat(q, order)
    same_rotation(rot.quat_from_euler(back, order), q, atol=1e-12)
    if k < 3:  # a joint with fewer channels reads back its own angles (modulo whole turns)
        d = (back[0] - angles[:k] + 180.0) % 360.0 - 180.0
        assert np.all(np.minimum(np.abs(d), 360 - np.abs(d)) < 1e-7), (back, angles[:k])


def test_euler_unwrap_keeps_a_steady_turn_continuous():
    t = np.linspace(0, 720, 361)
    q = rot.quat_from_euler(np.column_stack([t, np.full_like(t, 10.0), np.zeros_like(t)]), "ZXY")
    np.testing.assert_allclose(rot.euler_from_quat(q, "ZXY", unwrap=True)[:, 0], t, atol=1e-9)
    single = rot.quat_from_euler(t[:, None], "Y")
    np.testing.assert_allclose(rot.euler_from_quat(single, "Y", unwrap=True)[:, 0], t, atol=1e-9)


# ---- rotation matrices ----------------------------------------------------------------------------
def test_matrix_from_quat_is_scipys_as_matrix_for_any_sign_and_scale():
    q = random_quats(4000, 17)
    ref = Rotation.from_quat(q).as_matrix()
    np.testing.assert_allclose(rot.matrix_from_quat(q), ref, atol=1e-15)
    np.testing.assert_allclose(rot.matrix_from_quat(-q), ref, atol=1e-15)
    np.testing.assert_allclose(rot.matrix_from_quat(3.0 * q), ref, atol=1e-15)  # normalised first, as scipy does
    np.testing.assert_array_equal(rot.matrix_from_quat(q[:4000].reshape(-1, 2, 4)), rot.matrix_from_quat(q[:4000])
                                  .reshape(-1, 2, 3, 3))
    np.testing.assert_array_equal(rot.matrix_from_quat(rot.IDENTITY), np.eye(3))


def test_quat_from_matrix_matches_scipy_including_half_turns():
    m = Rotation.from_quat(random_quats(20000, 18)).as_matrix()
    q = rot.quat_from_matrix(m)
    same_rotation(q, Rotation.from_matrix(m).as_quat())
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-15)
    np.testing.assert_allclose(rot.matrix_from_quat(q), m, atol=1e-14)
    assert rot.quat_from_matrix(m[:6].reshape(2, 3, 3, 3)).shape == (2, 3, 4)


@given(unit)
@example(np.array([1.0, 0, 0, 0]))  # half turns: the trace is -1
@example(np.array([0, 0.6, 0.8, 0]))
@example(np.array([0, 0, 0, -1.0]))
def test_quat_from_matrix_inverts_matrix_from_quat(q):
    same_rotation(rot.quat_from_matrix(rot.matrix_from_quat(q)[None])[0], q, atol=1e-12)


def test_orthonormalize_finds_the_nearest_rotation_and_flags_non_rotations():
    rng = np.random.default_rng(19)
    m = Rotation.random(500, random_state=20).as_matrix()
    noisy = m + rng.normal(0, 1e-4, m.shape)
    got, ok = rot.orthonormalize(noisy)
    assert ok.all()
    polar = np.stack([scipy.linalg.polar(a)[0] for a in noisy])  # the nearest orthogonal matrix
    np.testing.assert_allclose(got, polar, atol=1e-12)
    bad = np.stack([np.diag([1.0, 1.0, -1.0]), 2.0 * np.eye(3), np.zeros((3, 3)), m[0] + 0.3])
    assert not rot.orthonormalize(bad)[1].any()
    assert rot.orthonormalize(np.zeros((0, 3, 3)))[0].shape == (0, 3, 3)


def test_matrix_angle_and_matrix_mean():
    r = Rotation.random(800, random_state=21)
    ref = Rotation.random(random_state=22)
    np.testing.assert_allclose(rot.matrix_angle(r.as_matrix(), ref.as_matrix()), (ref.inv() * r).magnitude(),
                               atol=1e-7)
    rng = np.random.default_rng(23)
    m = (Rotation.from_rotvec(rng.normal(0, 0.3, (400, 3))) * ref).as_matrix()
    mean = rot.matrix_mean(m)
    np.testing.assert_allclose(mean, scipy.linalg.polar(m.mean(axis=0))[0], atol=1e-12)
    np.testing.assert_allclose(mean @ mean.T, np.eye(3), atol=1e-14)
    assert np.degrees((Rotation.from_matrix(mean).inv() * Rotation.from_matrix(m).mean()).magnitude()) < 0.1


@pytest.mark.parametrize("b", [[0, 1.0, 0], [0.6, 0.0, 0.8], [-1.0, 0, 0], [1.0, 0, 0], [0, -0.6, -0.8]])
def test_turn_matrix_is_the_smallest_rotation_between_two_directions(b):
    a = np.array([-1.0, 0.0, 0.0]) if b == [1.0, 0, 0] else np.array([1.0, 0.0, 0.0])
    b = np.asarray(b)
    m = rot.turn_matrix(a, b)
    np.testing.assert_allclose(m @ a, b, atol=1e-15)
    np.testing.assert_allclose(m @ m.T, np.eye(3), atol=1e-15)
    angle = Rotation.from_matrix(m).magnitude()
    np.testing.assert_allclose(angle, np.arccos(np.clip(a @ b, -1, 1)), atol=1e-12)


def test_plane_layout_is_the_same_algebra():
    a, b = random_quats(500, 5), random_quats(500, 6)
    np.testing.assert_allclose(rot.qmul_planes(a.T, b.T).T, rot.qmul(a, b), atol=1e-15)
    np.testing.assert_array_equal(rot.qconj_planes(a.T).T, rot.qconj(a))
    v = np.random.default_rng(7).normal(size=(len(a), 3))
    np.testing.assert_allclose(rot.qrotate_planes(a.T, v.T).T, Rotation.from_quat(a).apply(v), atol=1e-12)


def test_qbetween_planes_is_the_smallest_rotation_between_directions():
    rng = np.random.default_rng(8)
    a = rng.normal(size=(400, 3))
    b = rng.normal(size=(400, 3))
    b[:3] = -a[:3]  # opposite directions: a half turn
    b[3:6] = a[3:6] * 2.0  # the same direction: no turn
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    b /= np.linalg.norm(b, axis=1, keepdims=True)
    q = rot.qbetween_planes(a.T, b.T).T
    np.testing.assert_allclose(Rotation.from_quat(q).apply(a), b, atol=1e-12)
    expected = np.arccos(np.clip(np.sum(a * b, axis=1), -1, 1))
    np.testing.assert_allclose(Rotation.from_quat(q).magnitude(), expected, atol=1e-7)
    np.testing.assert_allclose(q[3:6], np.tile(rot.IDENTITY, (3, 1)), atol=1e-15)

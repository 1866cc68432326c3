"""The simulated tracker: sensor poses follow the body exactly, noise has the promised size and growth,
and a simulated take round-trips through the take folder."""

from __future__ import annotations

import numpy as np
import pytest
from impress.capture.simulate import (
    Attachment,
    add_tracker_noise,
    neutral_pose,
    rigid_model,
    sensor_poses,
    simulate_body_take,
    simulate_take,
    strap_sensors,
)
from impress.formats.bvh import read_bvh
from impress.formats.rig import default_rig
from impress.formats.take import read_take, write_take
from impress.motion import Motion, Skeleton
from scipy.spatial.transform import Rotation


@pytest.fixture(scope="module")
def walk(bvh_path):
    return rigid_model(read_bvh(bvh_path("bandai/dataset-1_walk_normal_001.bvh")))


def _two_link(frames: int = 50) -> Motion:
    sk = Skeleton(["base", "tip"], [-1, 0], [[0, 0, 0], [0, 0.3, 0]])
    rng = np.random.default_rng(3)
    q = Rotation.from_rotvec(rng.normal(size=(frames * 2, 3))).as_quat().reshape(frames, 2, 4)
    return Motion.from_rotations(sk, 100.0, rng.normal(size=(frames, 3)), q)


def test_sensor_pose_convention_and_transmitter_pose():
    m = _two_link()
    fixed = Rotation.from_euler("xyz", [10, 20, 30], degrees=True).as_matrix()
    att = {"a": Attachment("tip", (0.05, 0.1, 0.0), fixed), "b": ("base", [0, 0, 0.02])}
    pos, rot = sensor_poses(m, att)
    rw, pw = m.world_transforms()
    # p_tx = position + R @ p_sensor: the sensor origin is the skin point, R = R_joint @ fixed.
    np.testing.assert_allclose(pos[:, 0], pw[:, 1] + rw[:, 1] @ np.array([0.05, 0.1, 0.0]), atol=1e-12)
    np.testing.assert_allclose(rot[:, 0], rw[:, 1] @ fixed, atol=1e-12)
    # A transmitter elsewhere sees the same sensors in its own frame.
    t_rot = Rotation.from_euler("z", 90, degrees=True).as_matrix()
    t_pos = np.array([1.0, 2.0, 3.0])
    pos2, rot2 = sensor_poses(m, att, (t_pos, t_rot))
    np.testing.assert_allclose(t_pos + pos2 @ t_rot.T, pos, atol=1e-12)
    np.testing.assert_allclose(t_rot @ rot2, rot, atol=1e-12)


def test_noise_size_grows_with_distance():
    rng = np.random.default_rng(0)
    n = 20000
    for d in (0.75, 1.5, 3.0):
        pos = np.tile([d, 0.0, 0.0], (n, 1))
        rot = np.tile(np.eye(3), (n, 1, 1))
        p, r = add_tracker_noise(pos, rot, rng)
        sd_mm = (p - pos).std(axis=0).mean() * 1000
        ang = Rotation.from_matrix(r).as_rotvec().std(axis=0).mean()
        assert sd_mm == pytest.approx(3.0 * d / 1.5, rel=0.05)
        assert np.rad2deg(ang) == pytest.approx(0.3 * d / 1.5, rel=0.05)
        assert np.abs((p - pos).mean(axis=0)).max() < 1e-4  # zero mean


def test_strapped_sensors_sit_at_skin_radius(walk):
    att = strap_sensors(walk)
    rig = default_rig()
    assert list(att) == rig.sensors  # the rig's body sensors, in its address order
    radii = {s.sensor: s.radius for s in rig.segments.values()}
    for name, a in att.items():
        radius = radii[name]
        # the sensor's z axis points out of the skin: the joint is behind it, radius deep along -z
        r = np.asarray(a.rotation)
        np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-12)
        assert -(r.T @ -np.asarray(a.offset))[2] == pytest.approx(radius, abs=1e-9) or radius == 0


def test_simulated_take_round_trips(tmp_path, walk):
    take = simulate_body_take(walk, seed=4, gloves={"left": True}, dropout={"hand_r": (10, 20)})
    assert take.sensors == default_rig().address_order
    assert take.position.shape == (walk.num_frames, 16, 3)
    assert not take.valid[10:20, take.sensor_index("hand_r")].any() and take.valid[20:].all()
    back = read_take(write_take(take, tmp_path / "take"))
    assert back.sensors == take.sensors and back.fps == pytest.approx(walk.fps)
    np.testing.assert_array_equal(back.valid, take.valid)
    np.testing.assert_allclose(back.position, take.position, equal_nan=True)
    assert back.gloves["left"].raw.shape == (walk.num_frames, 18)
    np.testing.assert_allclose(back.gloves["left"].angles, take.gloves["left"].angles)
    assert back.info["devices"]["body"]["sensors"] == 16


def test_noise_free_take_is_exact(walk):
    att = strap_sensors(walk)
    take = simulate_take(walk, att, noise=False)
    pos, rot = sensor_poses(walk, att)
    np.testing.assert_array_equal(take.position, pos)
    np.testing.assert_array_equal(take.rotation, rot)


def test_neutral_pose_stands_with_limbs_hanging(walk):
    pose = neutral_pose(walk)
    pos = pose.world_positions()[0]
    sk = pose.skeleton

    def direction(a, b):
        v = pos[sk.index(b)] - pos[sk.index(a)]
        return v / np.linalg.norm(v)

    for a, b in (("hip_l", "knee_l"), ("knee_r", "ankle_r"), ("shoulder_l", "elbow_l"), ("elbow_r", "wrist_r")):
        np.testing.assert_allclose(direction(a, b), [0, -1, 0], atol=1e-9)
    np.testing.assert_allclose(direction("backbone", "neck"), [0, 1, 0], atol=1e-9)
    # bone lengths are the model's
    np.testing.assert_allclose(np.linalg.norm(pos[sk.index("knee_l")] - pos[sk.index("hip_l")]),
                               np.linalg.norm(sk.offsets[sk.index("knee_l")]))

"""The Motion model: forward kinematics, slicing, resampling (the rotation maths: test_rotations.py)."""

from __future__ import annotations

import numpy as np
import pytest
from impress.motion import Motion, Skeleton
from scipy.spatial.transform import Rotation


def chain(n: int = 3) -> Skeleton:
    return Skeleton([f"j{i}" for i in range(n)], np.arange(n) - 1, [[0, 0, 0]] + [[0, 1.0, 0]] * (n - 1))


def test_forward_kinematics_matches_hand_computation():
    sk = chain(3)
    # joint 0 turns 90 deg about z, joint 1 turns 90 deg about x; root at (1, 2, 3)
    rots = Rotation.from_euler("zxy", [[90, 0, 0], [0, 90, 0], [0, 0, 0]], degrees=True).as_quat()[None]
    m = Motion.from_rotations(sk, 30, [[1, 2, 3]], rots)
    pos = m.world_positions()[0]
    np.testing.assert_allclose(pos[0], [1, 2, 3], atol=1e-12)
    np.testing.assert_allclose(pos[1], [0, 2, 3], atol=1e-12)  # (0,1,0) rotated 90 about z = (-1,0,0)
    # joint 2: offset (0,1,0) through Rz(90) Rx(90): Rx(90)(0,1,0) = (0,0,1); Rz keeps z -> (0,0,1)
    np.testing.assert_allclose(pos[2], [0, 2, 4], atol=1e-12)


def test_slice_and_resample_keep_the_motion():
    sk = chain(2)
    f = 31
    ang = np.linspace(0, 60, f)
    q = np.stack([Rotation.from_euler("z", ang[:, None], degrees=True).as_quat()] * 2, axis=1)
    root = np.stack([np.linspace(0, 3, f), np.zeros(f), np.zeros(f)], axis=1)
    m = Motion.from_rotations(sk, 30, root, q)
    sub = m[10:20]
    assert sub.num_frames == 10 and sub.fps == 30
    np.testing.assert_array_equal(sub.rotations, m.rotations[10:20])
    half = m[::2]
    assert half.fps == 15 and half.num_frames == 16
    up = m.resample(60)
    assert up.num_frames == 61 and up.fps == 60
    # a linear ramp in angle and in position is reproduced exactly at the new samples
    got = Rotation.from_quat(up.rotations[:, 0]).as_euler("zxy", degrees=True)[:, 0]
    np.testing.assert_allclose(got, np.linspace(0, 60, 61), atol=1e-9)
    np.testing.assert_allclose(up.root_translation[:, 0], np.linspace(0, 3, 61), atol=1e-9)


def test_skeleton_rejects_bad_topology():
    with pytest.raises(ValueError, match="parent"):
        Skeleton(["a", "b"], [1, -1], np.zeros((2, 3)))
    with pytest.raises(ValueError, match="unique"):
        Skeleton(["a", "a"], [-1, 0], np.zeros((2, 3)))

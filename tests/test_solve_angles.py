"""Joint-angle building blocks: DOF restriction, gap filling (matrix -> quaternion: test_rotations.py)."""

from __future__ import annotations

import numpy as np
from impress.solve.angles import fill_gaps, gap_ranges, restrict_dof
from scipy.spatial.transform import Rotation


def test_restrict_dof_keeps_rotations_on_the_kept_axes_and_drops_the_rest():
    rng = np.random.default_rng(0)
    a = rng.uniform(-2.5, 0.1, 500)
    b = rng.uniform(-1.2, 1.2, 500)
    pure = Rotation.from_euler("XY", np.column_stack([a, b]))
    q = restrict_dof(pure.as_matrix(), "XY")
    assert np.max((Rotation.from_quat(q).inv() * pure).magnitude()) < 1e-9  # on the DOF: unchanged
    wobble = pure * Rotation.from_euler("Z", rng.uniform(-0.1, 0.1, 500)[:, None])
    q2, ang = restrict_dof(wobble.as_matrix(), "XY", with_angles=True)
    np.testing.assert_allclose(ang, np.column_stack([a, b]), atol=1e-9)  # the off-DOF twist is dropped
    np.testing.assert_allclose(np.abs(np.sum(q2 * q, axis=1)), 1.0, atol=1e-9)


def test_fill_gaps_slerps_between_valid_neighbours_and_holds_the_ends():
    f = 30
    angle = np.linspace(0, 1.0, f)
    rot = Rotation.from_euler("z", angle[:, None]).as_matrix()
    pos = np.column_stack([angle, 2 * angle, np.zeros(f)])
    valid = np.ones(f, dtype=bool)
    valid[[0, 1, 10, 11, 12, 29]] = False
    assert gap_ranges(valid) == [[0, 2], [10, 13], [29, 30]]
    r2, p2 = fill_gaps(np.where(valid[:, None, None], rot, np.nan), np.where(valid[:, None], pos, np.nan), valid)
    np.testing.assert_allclose(r2[10:13], rot[10:13], atol=1e-12)  # a constant-rate turn is slerped exactly
    np.testing.assert_allclose(p2[10:13], pos[10:13], atol=1e-12)
    np.testing.assert_allclose(r2[:2], rot[[2, 2]], atol=1e-12)  # held before the first valid sample
    np.testing.assert_allclose(p2[29], pos[28])

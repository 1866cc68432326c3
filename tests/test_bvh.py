"""BVH reading and writing on real files and on the messy cases real files have."""

from __future__ import annotations

import numpy as np
import pytest
from impress import sample_data
from impress.formats.bvh import BVHError, format_bvh, parse_bvh, read_bvh, write_bvh
from scipy.spatial.transform import Rotation

REAL = sample_data.all_bvh_files()


def same_rotations(a: np.ndarray, b: np.ndarray, atol: float) -> None:
    np.testing.assert_allclose(np.abs(np.sum(a * b, axis=-1)), 1.0, atol=atol)


@pytest.mark.parametrize("path", REAL, ids=[p.name for p in REAL])
def test_real_bvh_round_trip_is_lossless(path, tmp_path):
    m1 = read_bvh(path)
    assert m1.num_frames > 0 and m1.skeleton.num_joints in (22, 31)
    out = write_bvh(m1, tmp_path / "rt.bvh")
    m2 = read_bvh(out)
    assert m2.skeleton.names == m1.skeleton.names
    assert m2.skeleton.channels == m1.skeleton.channels
    np.testing.assert_array_equal(m2.skeleton.parents, m1.skeleton.parents)
    np.testing.assert_allclose(m2.skeleton.offsets, m1.skeleton.offsets, atol=1e-12)
    assert m2.num_frames == m1.num_frames and m2.fps == m1.fps
    np.testing.assert_allclose(m2.translations, m1.translations, atol=1e-11)
    same_rotations(m2.rotations, m1.rotations, 1e-12)
    np.testing.assert_allclose(m2.world_positions(), m1.world_positions(), atol=1e-9)


def test_real_files_have_the_documented_shape():
    walk = read_bvh(sample_data.bvh_file("bandai/dataset-1_walk_normal_001.bvh"))
    assert walk.num_frames == 195 and walk.fps == 30.0 and walk.skeleton.num_joints == 22
    assert all(len(c) == 6 for c in walk.skeleton.channels)  # every Bandai joint has 6 channels
    # Hips height about 0.9 m: centimetres were scaled to metres
    assert 0.8 < walk.translations[0, walk.skeleton.index("Hips"), 1] < 1.0
    cmu = read_bvh(sample_data.bvh_file("cmu/131_01.bvh"))
    assert cmu.num_frames == 994 and cmu.fps == 120.0 and cmu.skeleton.num_joints == 31
    assert cmu.skeleton.rotation_order(0) == "ZYX"


MESSY = (
    "HIERARCHY\r\n"
    "ROOT mixamorig:Hips\r\n{\r\n\tOFFSET 1 2 3\r\n"
    "\tCHANNELS 6 Xposition Yposition Zposition Yrotation Xrotation Zrotation\r\n"
    "\tJOINT mixamorig:Spine {\r\n\t\tOFFSET 0 10 0\r\n\t\tCHANNELS 3 Xrotation Zrotation Yrotation\r\n"
    "\t\tJOINT Left Arm\r\n\t\t{\r\n\t\t\tOFFSET 5 0 0\r\n\t\t\tCHANNELS 2 Zrotation Xrotation\r\n"
    "\t\t\tEnd Site\r\n\t\t\t{\r\n\t\t\t\tOFFSET 4 0 0\r\n\t\t\t}\r\n\t\t}\r\n"
    "\t\tJOINT Head\r\n\t\t{\r\n\t\t\tOFFSET 0 6 0\r\n"
    "\t\t\tCHANNELS 4 Xposition Zrotation Yposition Xrotation\r\n"
    "\t\t\tEnd Site\r\n\t\t\t{\r\n\t\t\t\tOFFSET 0 3 0\r\n\t\t\t}\r\n\t\t}\r\n\t}\r\n}\r\n"
    "MOTION\r\nFrames: 2\r\nFrame Time: 0.0333333\r\n"
    "0.5 90 -7  10 20 30  1 2 3  40 50  0.25 60 6.5 70\r\n"
    "\t1 91 -6\t11 21 31 \t2 3 4  41 51  0.5 61 6 71  \r\n\r\n"
)


def test_messy_file_crlf_tabs_colons_mixed_orders_end_sites():
    m = parse_bvh(MESSY.encode(), units="cm")
    sk = m.skeleton
    assert sk.names == ("mixamorig:Hips", "mixamorig:Spine", "Left Arm", "Head")
    assert [sk.rotation_order(j) for j in range(4)] == ["YXZ", "XZY", "ZX", "ZX"]
    assert set(sk.end_sites) == {2, 3}
    assert m.fps == 30.0 and m.num_frames == 2
    # position channels replace the offset on their axes; Head keeps its OFFSET z (0)
    np.testing.assert_allclose(m.translations[0, 0], [0.005, 0.9, -0.07])
    np.testing.assert_allclose(m.translations[0, 3], [0.0025, 0.065, 0.0])
    np.testing.assert_allclose(m.translations[1, 1], [0.0, 0.1, 0.0])
    # rotations are intrinsic products in file order, checked against scipy independently
    ref = Rotation.from_euler("YXZ", [11, 21, 31], degrees=True).as_quat()
    np.testing.assert_allclose(abs(np.dot(m.rotations[1, 0], ref)), 1.0, atol=1e-12)
    ref = Rotation.from_euler("ZX", [41, 51], degrees=True).as_quat()
    np.testing.assert_allclose(abs(np.dot(m.rotations[1, 2], ref)), 1.0, atol=1e-12)
    # and the round trip keeps all of it
    m2 = parse_bvh(format_bvh(m).encode())
    assert m2.skeleton.names == sk.names and m2.skeleton.channels == sk.channels
    np.testing.assert_allclose(m2.translations, m.translations, atol=1e-12)
    same_rotations(m2.rotations, m.rotations, 1e-12)
    np.testing.assert_allclose(m2.skeleton.end_sites[2], sk.end_sites[2])


GOOD = (
    "HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0 0\n"
    "  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n"
    "  JOINT Knee\n  {\n    OFFSET 0 -40 0\n    CHANNELS 3 Zrotation Xrotation Yrotation\n"
    "    End Site\n    {\n      OFFSET 0 -40 0\n    }\n  }\n}\n"
    "MOTION\nFrames: 3\nFrame Time: 0.01\n"
    "0 90 0 0 0 0 0 0 0\n0 90 1 0 10 0 5 0 0\n0 90 2 0 20 0 10 0 0\n"
)


@pytest.mark.parametrize(
    ("broken", "line", "what"),
    [
        (GOOD[: GOOD.rindex("0 90 2")], 21, "truncated"),
        (GOOD.replace("0 90 1 0 10 0 5 0 0", "0 90 1 0 10 0 5 0"), 20, "has 8 values"),
        (GOOD.replace("0 90 1 0 10 0 5 0 0", "0 90 1 0 1O 0 5 0 0"), 20, "not a finite number"),
        (GOOD.replace("0 90 2 0 20 0 10 0 0", "0 90 2 0 nan 0 10 0 0"), 21, "not a finite number"),
        (GOOD.replace("    }\n  }\n}\n", "    }\n  }\n"), 15, "does not close"),
        (GOOD.replace("CHANNELS 3 Zrotation", "CHANNELS 4 Zrotation"), 9, "CHANNELS 4 lists 3"),
        (GOOD.replace("OFFSET 0 -40 0\n    CHANNELS", "OFFSET 0 -4O 0\n    CHANNELS"), 8, "OFFSET needs three"),
        (GOOD.replace("Frames: 3", "Frames: three"), 17, "is not an integer"),
        (GOOD.replace("Frame Time: 0.01", "Frame Time: 0"), 18, "not a positive number"),
        (GOOD.split("MOTION")[0], 16, "no MOTION"),
        (GOOD.replace("Yrotation\n  JOINT", "Wrotation\n  JOINT"), 5, "unknown channel"),
    ],
    ids=["truncated", "channel-count", "non-numeric", "nan", "unclosed", "channels-decl", "offset",
         "frames", "frame-time", "no-motion", "bad-channel"],
)
def test_malformed_bvh_names_the_line(broken, line, what):
    with pytest.raises(BVHError) as err:
        parse_bvh(broken.encode(), source="broken.bvh")
    msg = str(err.value)
    assert msg.startswith(f"broken.bvh:line {line}: "), msg
    assert what in msg and "\n" not in msg


def test_good_fixture_parses():
    m = parse_bvh(GOOD.encode(), units="cm")
    assert m.num_frames == 3 and m.fps == 100.0
    np.testing.assert_allclose(m.world_positions()[0, 1], [0, 0.5, 0], atol=1e-12)


def test_parents_first_but_not_depth_first_skeleton_writes_consistently():
    from impress.motion import Motion, Skeleton

    # root, A, B, then A's child declared after B: the file is written depth first (root, A, A1, B)
    sk = Skeleton(["root", "A", "B", "A1"], [-1, 0, 0, 1], [[0, 0, 0], [1, 0, 0], [-1, 0, 0], [0, 1, 0]])
    rng = np.random.default_rng(3)
    q = Rotation.from_rotvec(rng.normal(0, 0.5, (5 * 4, 3))).as_quat().reshape(5, 4, 4)
    m = Motion.from_rotations(sk, 24, rng.normal(0, 1, (5, 3)), q)
    back = parse_bvh(format_bvh(m, units="m").encode(), units="m")
    assert back.skeleton.names == ("root", "A", "A1", "B")
    by_name = [back.skeleton.index(n) for n in sk.names]
    np.testing.assert_allclose(back.world_positions()[:, by_name], m.world_positions(), atol=1e-9)

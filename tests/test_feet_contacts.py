"""Foot contacts (impress.spectral.feet): which joints are the feet, plants detected on the real Bandai
walks where a hand check of the data puts them, their timing in the phase of the cycle and its blend."""

from __future__ import annotations

import numpy as np
import pytest
from impress.errors import InputError
from impress.formats.bvh import read_bvh
from impress.motion import Skeleton
from impress.spectral import synthesize, time_shift
from impress.spectral.feet import (
    blend_timing,
    contact_positions,
    detect_contacts,
    feet_of_joints,
    find_feet,
    runs,
)
from impress.spectral.feet.contacts import detect_plants, tidy_plants

STYLES = ("sad", "happy", "angry", "tired")


def _skeleton(names, parents):
    return Skeleton(names=names, parents=np.array(parents), offsets=np.zeros((len(names), 3)))


def test_feet_are_found_by_name_on_every_convention(walks, bvh_path):
    sk = walks["normal"].skeleton
    feet = find_feet(sk)
    assert [sk.names[j] for j in feet.contact_joints] == ["Foot_L", "Toes_L", "Foot_R", "Toes_R"]
    assert [sk.names[j] for j in feet.knee + feet.hip] == ["LowerLeg_L", "LowerLeg_R", "UpperLeg_L", "UpperLeg_R"]
    cmu = read_bvh(bvh_path("cmu/131_01.bvh")).skeleton
    assert [cmu.names[j] for j in find_feet(cmu).contact_joints] == ["LeftAnkle", "LeftToe", "RightAnkle", "RightToe"]
    mixamo = _skeleton(["mixamorig:Hips", "mixamorig:LeftUpLeg", "mixamorig:LeftLeg", "mixamorig:LeftFoot",
                        "mixamorig:LeftToeBase", "mixamorig:RightUpLeg", "mixamorig:RightLeg", "mixamorig:RightFoot",
                        "mixamorig:RightToeBase"], [-1, 0, 1, 2, 3, 0, 5, 6, 7])
    assert find_feet(mixamo).contact_joints == (3, 4, 7, 8)
    # the solve stage's 15-joint model: ankles, no toes -> feet planted by their heels alone
    rig = _skeleton(["pelvis", "hip_l", "knee_l", "ankle_l", "hip_r", "knee_r", "ankle_r"], [-1, 0, 1, 2, 0, 4, 5])
    feet = find_feet(rig)
    assert feet.contact_joints == (3, 6) and feet.toe == (-1, -1)
    assert find_feet(_skeleton(["Hips", "Spine", "Head"], [-1, 0, 1])) is None  # no legs, no feet
    # given by name (a rig or a spec that names them), and a wrong name is one line naming it
    named = find_feet(sk, {"L": ["Foot_L"], "R": ["Foot_R", "Toes_R"]})
    assert named.toe[0] == -1 and sk.names[named.toe[1]] == "Toes_R"
    with pytest.raises(InputError, match="no joint named 'Ankle_L'"):
        find_feet(sk, {"L": ["Ankle_L"], "R": ["Foot_R"]})
    # the feet a layer's recorded plants name: heel, then its toe when the next joint is below it
    assert feet_of_joints(sk, ("Foot_L", "Toes_L", "Foot_R", "Toes_R")) == find_feet(sk)
    heels = feet_of_joints(sk, ("Foot_L", "Foot_R"))
    assert heels.toe == (-1, -1) and [sk.names[j] for j in heels.heel] == ["Foot_L", "Foot_R"]
    assert feet_of_joints(sk, ("Foot_L", "Toes_L", "Foot_R", "Toes_R", "Hand_L")) is None
    assert feet_of_joints(sk, ("Foot_L", "Nope")) is None
    assert feet_of_joints(sk, ("Foot_R", "Toes_R", "Foot_L", "Toes_L")) is None  # not the order of Feet's plants


# Plants read off the BVH by hand (height above the joint's planted height and horizontal speed, frame
# by frame): first frame down, first frame up again. normal: the left toe is 2.3 cm up moving at 0.5 m/s
# at frame 9 and 0.4 cm up at 0.2 m/s at 10, stays down to 26 and lifts at 27 (1 cm, rising at 0.4 m/s);
# its heel lands with it at 10 (after sliding in at 1 cm, 0.4 m/s) and rises at 25 (1.5 cm); the right
# toe is down from 27 (0.5 cm, 0.05 m/s) to 43 and up at 44 (1.8 cm). sad: the left heel slows under
# 0.5 m/s within 2 cm of the floor at 59, rises past 3.5 cm at 91; its toe comes down at 61 (3 cm, 0.2
# m/s) and is off at 94 (2.9 cm, 0.4 m/s and rising).
HAND_CHECKED = {
    "normal": {"Toes_L": [(10, 27), (44, 61)], "Foot_L": [(10, 25)], "Toes_R": [(27, 44)]},
    "sad": {"Foot_L": [(59, 91)], "Toes_L": [(61, 94)]},
}


@pytest.mark.parametrize("style", sorted(HAND_CHECKED))
def test_plants_on_the_captures_match_a_hand_check(walks, style):
    contacts = detect_contacts(walks[style])
    assert contacts.timing == "detected"
    for joint, plants in HAND_CHECKED[style].items():
        k = contacts.joints.index(joint)
        starts, ends = runs(contacts.planted[:, k])
        for a, b in plants:
            i = int(np.argmin(np.abs(starts - a)))
            assert abs(starts[i] - a) <= 1 and abs(ends[i] - b) <= 1, (style, joint, (a, b), (starts[i], ends[i]))


def test_every_walk_plants_each_heel_and_toe_once_a_cycle(walks, spectra):
    for style, m in walks.items():
        contacts = detect_contacts(m)
        cycles = m.num_frames / m.fps * spectra[style].frequency
        for k in range(4):
            starts, _ = runs(contacts.planted[:, k])
            assert abs(len(starts) - cycles) <= 1.5, (style, contacts.joints[k])
        # the floor from the data: toe joints stand 4.2 cm above Bandai's y = 0, ankles 11.7 cm
        assert contacts.floor == pytest.approx(0.0425, abs=0.003)
        np.testing.assert_allclose(contacts.ground[[0, 2]], 0.1174, atol=0.01)
        # planted frames are low and slow; the frames well inside the swing are not planted
        pos = contact_positions(m, find_feet(m.skeleton))
        height = pos[..., 1] - contacts.ground
        assert (height[contacts.planted] < 0.035 + 1e-9).all()
        assert not contacts.planted[height > 0.05].any()


def test_hysteresis_and_short_plants():
    fps = 30.0
    h = np.full((40, 1), 0.10)
    v = np.zeros((40, 1))
    h[10:20] = 0.01  # down for 10 frames
    h[14] = 0.03  # a wobble within the release height: no break
    h[25:26] = 0.0  # one frame touching: too short for a plant
    h[30:36] = 0.03  # low but never under the plant height: never planted
    got = detect_plants(h, v, fps)[:, 0]
    assert got[10:20].all() and got.sum() == 10
    # a gap of one frame is closed; on a loop a plant over the seam is one plant
    mask = np.zeros((30, 1), bool)
    mask[3:10] = mask[11:18] = True
    assert tidy_plants(mask, fps)[3:18, 0].all()
    seam = np.zeros((30, 1), bool)
    seam[:4] = seam[27:] = True
    assert len(runs(tidy_plants(seam, fps, cyclic=True)[:, 0], cyclic=True)[0]) == 1


def test_plant_timing_blends_like_the_spectra(walks, spectra):
    std, sad = spectra["normal"], spectra["sad"]
    n = std.cycles
    for s in (std, sad):
        assert all(len(st) == n for st in s.feet.starts)  # one plant a cycle per joint, on the window
        assert all(((0 < ln) & (ln < 1)).all() for ln in s.feet.lengths)
    zero = blend_timing(std.feet, [(sad.feet, 0.0, 0.3)])
    for a, b in zip(zero.starts, std.feet.starts, strict=True):
        np.testing.assert_allclose(a, b)
    shift = time_shift(std, sad)  # the alignment the blend uses
    one = blend_timing(std.feet, [(sad.feet, 1.0, shift)])
    for k in range(4):  # w = 1: the comparison's own plants, in the standard's (aligned) phase
        want = np.sort(np.mod(sad.feet.starts[k] - shift, n))
        np.testing.assert_allclose(np.sort(one.starts[k]), want, atol=1e-9)
        np.testing.assert_allclose(np.sort(one.lengths[k]), np.sort(sad.feet.lengths[k]), atol=1e-9)
    np.testing.assert_allclose(one.ground, sad.feet.ground)


@pytest.mark.parametrize("style", STYLES)
def test_a_blends_plants_are_where_its_feet_are_down(walks, spectra, style):
    """At w = 1 the blend is the comparison in its own timing: the blended plants must agree with the
    plants detected on the (uncleaned) blend itself, frame for frame but for a couple at each end."""
    res = synthesize(spectra["normal"], [(spectra[style], 1.0)], feet="keep")
    assert res.contacts.timing == "blended" and res.info["contacts"] == "blended"
    found = detect_contacts(res.motion, ground=res.contacts.ground, cyclic=True)
    agree = (found.planted == res.contacts.planted).mean()
    assert agree > 0.93, agree
    assert res.contacts.planted.shape == (res.motion.num_frames, 4)

"""Retargeting on real rigs whose names, rest poses, local axes and proportions differ: CMU subject 131
onto the Bandai rig (whose zero pose lies on its side), the Bandai walks onto Khronos' CesiumMan (an
A-pose under a Z-up node), each motion onto its own skeleton, and a rig whose every joint frame is turned.
Bone directions are measured here from world positions (forward kinematics of both motions)."""

from __future__ import annotations

import numpy as np
import pytest
from impress import sample_data
from impress.characters.matching import match_joints
from impress.characters.model import rest_pose
from impress.characters.retarget import plan, retarget
from impress.motion import Motion, Skeleton
from impress.rotations import qmul, quat_from_matrix
from impress.usd.load import load_motion
from scipy.spatial.transform import Rotation

CMU_UNITS = "0.056444"  # the ASF length unit of the CMU database
WALKS = ["normal", "happy", "sad", "angry", "tired"]
LEGS = {  # hip, knee, ankle of each leg by name, to measure leg lengths independently of the matcher
    "bandai": [("UpperLeg_L", "LowerLeg_L", "Foot_L"), ("UpperLeg_R", "LowerLeg_R", "Foot_R")],
    "cmu": [("LeftHip", "LeftKnee", "LeftAnkle"), ("RightHip", "RightKnee", "RightAnkle")],
    "cesium": [("leg_joint_L_1", "leg_joint_L_2", "leg_joint_L_3"),
               ("leg_joint_R_1", "leg_joint_R_2", "leg_joint_R_3")],
}


@pytest.fixture(scope="module")
def cesium():
    from impress.characters.from_gltf import read_character

    return read_character(sample_data.character_file())


def bandai(style: str = "normal") -> Motion:
    return load_motion(sample_data.bvh_file(f"bandai/dataset-1_walk_{style}_001.bvh"))


def cmu() -> Motion:
    return load_motion(sample_data.bvh_file("cmu/131_01.bvh"), units=CMU_UNITS)


def leg_length(motion: Motion, rig: str) -> float:
    """Hip-knee-ankle length, both legs' mean."""
    pos = motion.world_positions()[0]
    total = 0.0
    for leg in LEGS[rig]:
        a, b, c = (motion.skeleton.index(n) for n in leg)
        total += float(np.linalg.norm(pos[b] - pos[a]) + np.linalg.norm(pos[c] - pos[b]))
    return total / len(LEGS[rig])


def check_follows(source: Motion, target_rest: Motion, out: Motion, mapping: dict[str, str], pl) -> None:
    """Every mapped joint with a mapped child is aimed, and its bone's world direction (to its primary
    child) is the source's: at most 1.5 degrees on average, 5 at worst."""
    tsk = target_rest.skeleton
    pairs = {tsk.index(t): source.skeleton.index(s) for t, s in mapping.items()}
    with_child = {j for j in pairs if any(c in pairs for c in tsk.children(j))}
    assert with_child <= set(pl.primary), [tsk.names[j] for j in with_child - set(pl.primary)]
    tpos, spos = out.world_positions(), source.world_positions()
    for j, b in pl.primary.items():
        tj, tc, sj, sc = pl.bones[b]
        assert (tj, sj) == (j, pairs[j]) and pairs[tc] == sc
        d_t, d_s = tpos[:, tc] - tpos[:, tj], spos[:, sc] - spos[:, sj]
        cos = np.sum(d_t * d_s, axis=-1) / (np.linalg.norm(d_t, axis=-1) * np.linalg.norm(d_s, axis=-1))
        angle = np.degrees(np.arccos(np.clip(cos, -1, 1)))
        assert angle.mean() <= 1.5 and angle.max() <= 5.0, (tsk.names[tj], tsk.names[tc], angle.max())


def check_travel(source: Motion, out: Motion, pl, ratio: float) -> None:
    """Root travel per second (horizontal path of the travelling joints) is the source's times the leg
    ratio, within 10%."""
    def per_second(motion: Motion, joint: int) -> float:
        xz = motion.world_positions()[:, joint][:, [0, 2]]
        return float(np.linalg.norm(np.diff(xz, axis=0), axis=1).sum() / motion.duration)

    got, want = per_second(out, pl.root), per_second(source, pl.root_source) * ratio
    assert want > 0.1 and abs(got - want) <= 0.1 * want, (got, want)


@pytest.mark.parametrize("which", ["bandai", "cmu", "cesium"])
def test_a_motion_onto_its_own_skeleton_comes_back(which, cesium):
    if which == "cesium":
        motion, rest = cesium.animations[0][1], cesium.rest_motion()
    else:
        motion = bandai() if which == "bandai" else cmu()
        rest = rest_pose(motion.skeleton)
    identity = {n: n for n in motion.skeleton.names}
    assert match_joints(rest.skeleton, motion.skeleton) == identity
    out = retarget(motion, rest, identity, target_motion=None if which == "cesium" else motion)
    sign = np.where(np.sum(out.rotations * motion.rotations, axis=-1, keepdims=True) < 0, -1.0, 1.0)
    np.testing.assert_allclose(out.rotations * sign, motion.rotations, atol=1e-6)
    np.testing.assert_allclose(out.translations, motion.translations, atol=1e-6)


def test_cmu_131_onto_the_bandai_rig_follows_every_bone():
    source, target = cmu(), bandai()
    rest = rest_pose(target.skeleton)
    mapping = match_joints(target.skeleton, source.skeleton, target.world_positions()[0], source.world_positions()[0])
    assert mapping["UpperArm_L"] == "LeftShoulder" and mapping["Shoulder_L"] == "LeftCollar"  # CMU's names
    assert len(mapping) == target.skeleton.num_joints - 1  # all but Bandai's fixed joint_Root
    pl = plan(source, rest, mapping, target_motion=target)
    out = retarget(source, rest, mapping, prepared=pl)
    assert out.num_frames == source.num_frames and out.fps == source.fps
    check_follows(source, rest, out, mapping, pl)
    ratio = leg_length(target, "bandai") / leg_length(source, "cmu")
    assert pl.leg_ratio == pytest.approx(ratio, rel=1e-6)
    check_travel(source, out, pl, ratio)
    # a standing figure: the head above the hips above the feet, as in the source
    pos = out.world_positions()
    head, hips, foot = (target.skeleton.index(n) for n in ("Head", "Hips", "Foot_L"))
    assert (pos[:, head, 1] > pos[:, hips, 1]).all() and (pos[:, hips, 1] > pos[:, foot, 1]).all()


@pytest.mark.parametrize("style", WALKS)
def test_the_bandai_walks_onto_cesiumman_follow_every_bone(style, cesium):
    source, rest = bandai(style), cesium.rest_motion()
    mapping = match_joints(rest.skeleton, source.skeleton, rest.world_positions()[0], source.world_positions()[0])
    assert len(mapping) == 19 and mapping["leg_joint_L_1"] == "UpperLeg_L" and mapping["Skeleton_arm_joint_R"] == \
        "UpperArm_R"
    pl = plan(source, rest, mapping)
    out = retarget(source, rest, mapping, prepared=pl)
    check_follows(source, rest, out, mapping, pl)
    ratio = leg_length(rest, "cesium") / leg_length(source, "bandai")
    assert pl.leg_ratio == pytest.approx(ratio, rel=1e-6)
    check_travel(source, out, pl, ratio)
    # the feet stay on the floor: the lowest foot at each frame near the ground, as the source's is
    foot = [rest.skeleton.index(n) for n in ("leg_joint_L_5", "leg_joint_R_5")]
    sfoot = [source.skeleton.index(n) for n in ("Toes_L", "Toes_R")]
    low, slow = out.world_positions()[:, foot, 1].min(axis=1), source.world_positions()[:, sfoot, 1].min(axis=1)
    assert np.abs(low - ratio * slow).max() < 0.05


def turned_frames(motion: Motion, seed: int = 3) -> tuple[Motion, np.ndarray]:
    """The same rig with every joint's local frame turned by a random rotation C_j (offsets expressed in
    the turned parent frames, so the skeleton's geometry is unchanged but its zero pose and local axes are
    not), and the motion re-expressed in it: world positions are the same."""
    sk = motion.skeleton
    c = Rotation.random(sk.num_joints, random_state=seed).as_matrix()
    parents = sk.parents
    offsets = np.array([sk.offsets[j] if p < 0 else c[p].T @ sk.offsets[j] for j, p in enumerate(parents)])
    turned = Skeleton(names=[f"{n}_t" for n in sk.names], parents=parents, offsets=offsets)
    cq = quat_from_matrix(c)
    cinv = quat_from_matrix(np.swapaxes(c, 1, 2))
    q = motion.rotations.copy()
    t = motion.translations.copy()
    for j, p in enumerate(parents):  # local' = C_p^T local C_j, translation' = C_p^T translation
        left = cinv[p] if p >= 0 else np.array([0, 0, 0, 1.0])
        q[:, j] = qmul(left, qmul(motion.rotations[:, j], cq[j]))
        if p >= 0:
            t[:, j] = motion.translations[:, j] @ c[p]
    return Motion(turned, motion.fps, t, q), c


def test_rest_poses_and_local_axes_do_not_matter():
    """Bandai onto a copy of itself whose every joint frame is turned (its zero pose is a tangle, its
    names new): the retargeted figure takes the source's joint positions exactly."""
    source = bandai()
    turned, _ = turned_frames(source)
    np.testing.assert_allclose(turned.world_positions(), source.world_positions(), atol=1e-9)
    rest = rest_pose(turned.skeleton)
    mapping = {f"{n}_t": n for n in source.skeleton.names}
    pl = plan(source, rest, mapping)
    out = retarget(source, rest, mapping, prepared=pl)
    assert pl.leg_ratio == pytest.approx(1.0)
    np.testing.assert_allclose(out.world_positions(), source.world_positions(), atol=1e-5)
    # rotation-wise too: each output joint frame is the source's up to a constant turn (its C_j)
    w_out = out.world_transforms()[0]
    w_src = source.world_transforms()[0]
    rel = np.swapaxes(w_src, -1, -2) @ w_out  # [F,J,3,3]
    spread = np.abs(rel - rel[:1]).max(axis=(0, 2, 3))
    assert spread.max() < 1e-4


def test_a_t_pose_target_and_an_a_pose_character_agree(cesium):
    """CesiumMan in its A-pose and the same skeleton with its arms raised to a T-pose as the rest: the
    retargeted bone directions are the source's either way."""
    source = bandai("happy")
    rest = cesium.rest_motion()
    tpose = rest.rotations.copy()
    for name, sign in (("Skeleton_arm_joint_L__4_", 1.0), ("Skeleton_arm_joint_R", -1.0)):
        j = rest.skeleton.index(name)
        lift = quat_from_matrix(Rotation.from_rotvec([0, 0, sign * np.radians(45)]).as_matrix())
        tpose[0, j] = qmul(tpose[0, j], lift)
    t_rest = Motion(rest.skeleton, rest.fps, rest.translations, tpose)
    mapping = match_joints(rest.skeleton, source.skeleton, rest.world_positions()[0], source.world_positions()[0])
    outs = []
    for r in (rest, t_rest):
        pl = plan(source, r, mapping)
        out = retarget(source, r, mapping, prepared=pl)
        check_follows(source, r, out, mapping, pl)
        outs.append(out.world_positions())
    np.testing.assert_allclose(outs[0], outs[1], atol=2e-3)


@pytest.fixture(scope="module")
def cesium_asset(tmp_path_factory):
    from impress.cli import main

    out = tmp_path_factory.mktemp("cesium_asset") / "CesiumMan.usda"
    assert main(["character", "import", str(sample_data.character_file()), "-o", str(out), "--no-animations"]) == 0
    return out


def test_retarget_onto_a_character_writes_a_layer_that_plays_it_and_its_map(cesium_asset, run_cli, tmp_path):
    from pxr import Gf, Usd, UsdGeom, UsdSkel

    walk = sample_data.bvh_file("bandai/dataset-1_walk_happy_001.bvh")
    out = tmp_path / "happy_on_cesium.usdc"
    rc, stdout, err = run_cli("retarget", walk, "--to", cesium_asset, "-o", out)
    assert rc == 0, err
    map_file = tmp_path / "happy_on_cesium.map.toml"
    assert map_file.is_file() and '"leg_joint_L_1" = "UpperLeg_L"' in map_file.read_text()
    assert '"leg_joint_L_1" = "UpperLeg_L"' in stdout  # the map used is printed
    # OUT references the character (mesh, skeleton, materials) and binds the retargeted animation
    stage = Usd.Stage.Open(str(out))
    root = stage.GetDefaultPrim()
    assert root.IsA(UsdSkel.Root) and root.GetPrimStack()[-1].layer.identifier == str(cesium_asset)
    motion = load_motion(out)
    source = load_motion(walk)
    assert motion.num_frames == source.num_frames and motion.fps == source.fps == stage.GetTimeCodesPerSecond()
    rest = load_rest_of(cesium_asset)
    expected = retarget(source, rest, match_joints(rest.skeleton, source.skeleton, rest.world_positions()[0],
                                                   source.world_positions()[0]))
    np.testing.assert_allclose(motion.world_positions(), expected.world_positions(), atol=1e-5)
    # opening OUT plays the character: UsdSkel skins its mesh by the retargeted walk
    assert UsdSkel.BakeSkinning(stage.Traverse(), Gf.Interval(0, 30))
    mesh = UsdGeom.Mesh(next(p for p in stage.Traverse() if p.IsA(UsdGeom.Mesh)))
    start, later = (np.array(mesh.GetPointsAttr().Get(float(f))) for f in (0, 30))
    travel = np.linalg.norm(motion.world_positions()[30, 0, [0, 2]] - motion.world_positions()[0, 0, [0, 2]])
    moved = np.linalg.norm((later - start).mean(axis=0)[[0, 2]])
    assert travel > 0.3 and abs(moved - travel) < 0.1 * travel  # the mesh walks with the root
    # the written map, edited by nobody and passed back, gives the same layer
    again = tmp_path / "again.usdc"
    rc, _, err = run_cli("retarget", walk, "--to", cesium_asset, "--map", map_file, "-o", again)
    assert rc == 0, err
    np.testing.assert_array_equal(load_motion(again).rotations, motion.rotations)


def load_rest_of(asset):
    from impress.usd.character import read_rest

    return read_rest(asset)[0]


def test_a_bad_map_is_one_line_naming_the_map_and_key_and_nothing_is_written(cesium_asset, run_cli, tmp_path):
    walk = sample_data.bvh_file("bandai/dataset-1_walk_happy_001.bvh")
    bad = tmp_path / "bad.toml"
    bad.write_text('[joints]\n"leg_joint_L_1" = "UpperLeg_L"\n"leg_joint_L_2" = "LowerLegg_L"\n')
    out = tmp_path / "out.usdc"
    rc, _, err = run_cli("retarget", walk, "--to", cesium_asset, "--map", bad, "-o", out)
    assert rc == 2 and len(err.strip().splitlines()) == 1
    assert str(bad) in err and 'joints."leg_joint_L_2"' in err and "LowerLegg_L" in err and "LowerLeg_L" in err
    assert not out.exists() and not (tmp_path / "out.map.toml").exists()


def test_retarget_onto_a_bvh_skeleton_writes_a_capture_layer_of_it(run_cli, tmp_path):
    source = sample_data.bvh_file("cmu/131_01.bvh")
    target = sample_data.bvh_file("bandai/dataset-1_walk_normal_001.bvh")
    out = tmp_path / "cmu_on_bandai.usda"
    rc, stdout, err = run_cli("retarget", source, "--units", CMU_UNITS, "--to", target, "--to-units", "cm", "-o", out)
    assert rc == 0, err
    motion = load_motion(out)
    assert motion.skeleton.names == bandai().skeleton.names and motion.num_frames == 994
    assert "joint_Root" in (tmp_path / "cmu_on_bandai.map.toml").read_text().split("[joints]")[1]  # left out, listed


MIXAMO = {"joint_Root": "mixamorig:Root", "Hips": "mixamorig:Hips", "Spine": "mixamorig:Spine",
          "Chest": "mixamorig:Spine1", "Neck": "mixamorig:Neck", "Head": "mixamorig:Head",
          "Shoulder_L": "mixamorig:LeftShoulder", "UpperArm_L": "mixamorig:LeftArm",
          "LowerArm_L": "mixamorig:LeftForeArm", "Hand_L": "mixamorig:LeftHand",
          "Shoulder_R": "mixamorig:RightShoulder", "UpperArm_R": "mixamorig:RightArm",
          "LowerArm_R": "mixamorig:RightForeArm", "Hand_R": "mixamorig:RightHand",
          "UpperLeg_L": "mixamorig:LeftUpLeg", "LowerLeg_L": "mixamorig:LeftLeg", "Foot_L": "mixamorig:LeftFoot",
          "Toes_L": "mixamorig:LeftToeBase", "UpperLeg_R": "mixamorig:RightUpLeg", "LowerLeg_R": "mixamorig:RightLeg",
          "Foot_R": "mixamorig:RightFoot", "Toes_R": "mixamorig:RightToeBase"}


def test_mixamo_names_are_matched_to_cmu_and_to_another_mixamo_rig():
    """Mixamo's scheme (`mixamorig:LeftShoulder` is the collar bone, `LeftArm` the upper arm) on the
    Bandai hierarchy, matched to CMU's (`LeftCollar`, `LeftShoulder`) by body part and to a rig of
    another Mixamo namespace by name."""
    walk = bandai()
    sk = walk.skeleton
    mixamo = Skeleton([MIXAMO[n] for n in sk.names], sk.parents, sk.offsets, sk.channels)
    pos = walk.world_positions()[0]
    source = cmu()
    mapping = match_joints(mixamo, source.skeleton, pos, source.world_positions()[0])
    expect = {"mixamorig:LeftShoulder": "LeftCollar", "mixamorig:LeftArm": "LeftShoulder",
              "mixamorig:LeftForeArm": "LeftElbow", "mixamorig:LeftHand": "LeftWrist",
              "mixamorig:RightUpLeg": "RightHip", "mixamorig:RightLeg": "RightKnee",
              "mixamorig:RightFoot": "RightAnkle", "mixamorig:Hips": "Hips", "mixamorig:Head": "Head"}
    assert {k: mapping.get(k) for k in expect} == expect
    other = Skeleton([n.replace("mixamorig:", "mixamorig1:") for n in mixamo.names], sk.parents, sk.offsets)
    assert match_joints(other, mixamo, pos, pos) == {n.replace("mixamorig:", "mixamorig1:"): n for n in mixamo.names}

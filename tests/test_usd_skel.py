"""USD capture layers: UsdSkel's own joint transforms equal our forward kinematics on every real take,
round trips are lossless, and the layers pass UsdValidation."""

from __future__ import annotations

import numpy as np
import pytest
from impress import sample_data
from impress.formats.bvh import parse_bvh, read_bvh
from impress.usd.skel import read_capture_layer, usd_world_positions, write_capture_layer
from pxr import Usd, UsdGeom, UsdSkel, UsdValidation

REAL = sample_data.all_bvh_files()


@pytest.mark.parametrize("path", REAL, ids=[p.name for p in REAL])
def test_usdskel_world_positions_equal_bvh_fk(path, tmp_path):
    motion = read_bvh(path)
    layer = write_capture_layer(motion, tmp_path / f"{path.stem}.usdc")
    stage = Usd.Stage.Open(str(layer))
    assert stage.GetTimeCodesPerSecond() == motion.fps
    assert stage.GetStartTimeCode() == 0 and stage.GetEndTimeCode() == motion.num_frames - 1
    assert UsdGeom.GetStageMetersPerUnit(stage) == 1.0 and UsdGeom.GetStageUpAxis(stage) == "Y"
    usd_pos = usd_world_positions(stage)
    assert usd_pos.shape == (motion.num_frames, motion.skeleton.num_joints, 3)
    assert np.abs(usd_pos - motion.world_positions()).max() < 1e-5


def test_usd_round_trip_is_lossless(tmp_path):
    motion = read_bvh(sample_data.bvh_file("bandai/dataset-1_walk_sad_001.bvh"))
    first = write_capture_layer(motion, tmp_path / "a.usdc")
    m1 = read_capture_layer(first)
    m2 = read_capture_layer(write_capture_layer(m1, tmp_path / "b.usda"))
    np.testing.assert_array_equal(m2.translations, m1.translations)
    np.testing.assert_array_equal(m2.rotations, m1.rotations)
    np.testing.assert_array_equal(m2.skeleton.offsets, m1.skeleton.offsets)
    assert m2.skeleton.names == m1.skeleton.names == motion.skeleton.names
    assert m2.skeleton.channels == motion.skeleton.channels
    assert m2.fps == motion.fps and m2.num_frames == motion.num_frames
    # and the float32 storage loses nothing a millimetre-scale test could see
    assert np.abs(m1.world_positions() - motion.world_positions()).max() < 1e-5


def validation_errors(layer) -> list[str]:
    stage = Usd.Stage.Open(str(layer))
    validators = UsdValidation.ValidationRegistry().GetOrLoadAllValidators()
    errors = UsdValidation.ValidationContext(validators).Validate(stage)
    return [f"{e.GetName()}: {e.GetMessage()}" for e in errors
            if e.GetType() == UsdValidation.ValidationErrorType.Error]


@pytest.mark.parametrize("suffix", [".usdc", ".usda"])
def test_layers_pass_usd_validation(tmp_path, suffix):
    motion = read_bvh(sample_data.bvh_file("cmu/131_01.bvh"))[:60]
    layer = write_capture_layer(motion, tmp_path / f"take{suffix}")
    assert validation_errors(layer) == []


MIXAMO = (
    "HIERARCHY\nROOT mixamorig:Hips\n{\n OFFSET 0 0 0\n CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation"
    " Yrotation\n JOINT mixamorig:Spine\n {\n  OFFSET 0 10 0\n  CHANNELS 3 Zrotation Xrotation Yrotation\n"
    "  JOINT 1st-finger.L\n  {\n   OFFSET 0 5 0\n   CHANNELS 3 Zrotation Xrotation Yrotation\n"
    "   End Site\n   {\n    OFFSET 0 1 0\n   }\n  }\n }\n}\nMOTION\nFrames: 2\nFrame Time: 0.04\n"
    "0 90 0 10 20 30 1 2 3 4 5 6\n1 91 0 11 21 31 2 3 4 5 6 7\n"
)


def test_joint_names_made_valid_and_originals_kept(tmp_path):
    motion = parse_bvh(MIXAMO.encode())
    layer = write_capture_layer(motion, tmp_path / "mixamo.usda", name="mixamo rig")
    stage = Usd.Stage.Open(str(layer))
    skel = UsdSkel.Skeleton(stage.GetPrimAtPath("/mixamo_rig/Skeleton"))
    assert list(skel.GetJointsAttr().Get()) == [
        "mixamorig_Hips", "mixamorig_Hips/mixamorig_Spine", "mixamorig_Hips/mixamorig_Spine/_1st_finger_L"]
    assert list(skel.GetJointNamesAttr().Get()) == ["mixamorig:Hips", "mixamorig:Spine", "1st-finger.L"]
    back = read_capture_layer(layer)
    assert back.skeleton.names == motion.skeleton.names
    assert np.abs(back.world_positions() - motion.world_positions()).max() < 1e-6
    assert validation_errors(layer) == []


def test_capture_layer_structure(tmp_path):
    motion = read_bvh(sample_data.bvh_file("bandai/dataset-1_walk_normal_001.bvh"))[:10]
    stage = Usd.Stage.Open(str(write_capture_layer(motion, tmp_path / "w.usdc", name="walker")))
    root = stage.GetDefaultPrim()
    assert root.GetPath() == "/walker" and root.IsA(UsdSkel.Root)
    skel = UsdSkel.Skeleton(stage.GetPrimAtPath("/walker/Skeleton"))
    anim_prim = UsdSkel.BindingAPI(skel.GetPrim()).GetAnimationSource()
    assert anim_prim.IsA(UsdSkel.Animation)
    anim = UsdSkel.Animation(anim_prim)
    for attr in (anim.GetTranslationsAttr(), anim.GetRotationsAttr(), anim.GetScalesAttr()):
        assert attr.HasAuthoredValue()
    assert len(anim.GetRotationsAttr().GetTimeSamples()) == 10
    bind = np.array(skel.GetBindTransformsAttr().Get())
    np.testing.assert_allclose(bind[:, 3, :3], motion.skeleton.rest_world_positions(), atol=1e-12)


def test_not_a_capture_layer_is_a_clear_error(tmp_path, run_cli):
    stage = Usd.Stage.CreateNew(str(tmp_path / "empty.usda"))
    stage.DefinePrim("/Thing", "Xform")
    stage.GetRootLayer().Save()
    rc, out, err = run_cli("inspect", tmp_path / "empty.usda")
    assert rc == 2 and "no Skeleton prim" in err and err.count("\n") == 1
    (tmp_path / "junk.usdc").write_bytes(b"not usd at all")
    rc, out, err = run_cli("inspect", tmp_path / "junk.usdc")
    assert rc == 2 and "junk.usdc" in err and err.count("\n") == 1

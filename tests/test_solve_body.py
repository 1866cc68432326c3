"""Full body from a real walk: a rigid 15-joint model of a Bandai walk wears the default rig's 16 virtual
sensors; a range-of-motion calibration take and the walk itself go through take folders, `impress
calibrate` and `impress ingest`, and come back within 1 cm (centres, bones) and 2 degrees (angles)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from impress.capture.simulate import (
    neutral_pose,
    range_of_motion,
    rigid_model,
    simulate_body_take,
    strap_sensors,
)
from impress.errors import InputError
from impress.formats.bvh import read_bvh
from impress.formats.rig import parse_rig
from impress.formats.take import write_take
from impress.solve import calibrate, default_rig, take_to_motion
from scipy.spatial.transform import Rotation

# Elbow and knee swing like hinges (little motion off their flexion axis): the prior must resolve them.
ROM_AMPLITUDE = {"elbow_l": (70, 40, 3), "elbow_r": (70, 0, 0), "knee_l": (70, 3, 3), "knee_r": (70, 0, 0)}


@pytest.fixture(scope="module")
def body(bvh_path, tmp_path_factory):
    walk = rigid_model(read_bvh(bvh_path("bandai/dataset-1_walk_normal_001.bvh")).resample(100.0))
    rom = range_of_motion(walk.skeleton, 40.0, 100.0, seed=1, rest=neutral_pose(walk), amplitude_deg=ROM_AMPLITUDE,
                          at=(0.0, 0.95, 1.0))
    att = strap_sensors(walk)
    root = tmp_path_factory.mktemp("body")
    cal_dir = write_take(simulate_body_take(rom, att, seed=2), root / "calib")
    walk_take = simulate_body_take(walk, att, seed=3, dropout={"forearm_r": (200, 212)})
    walk_dir = write_take(walk_take, root / "walk")
    cal = calibrate(cal_dir)
    return {"walk": walk, "rom": rom, "att": att, "cal": cal, "cal_dir": cal_dir, "walk_dir": walk_dir,
            "root": root}


def _sensor_of(att, joint):
    return next(s for s, a in att.items() if a.joint == joint)


def test_default_rig_matches_simulated_sensors(body):
    rig = default_rig()
    assert len(rig.joints) == 15 and rig.root.name == "pelvis"
    assert list(body["att"]) + list(rig.room_sensors) == rig.address_order
    assert all(body["att"][s.sensor].joint == rig.joint_moving(s.name).name for s in rig.segments.values())
    dof = {j.name: len(j.dof) for j in rig.joints[1:]}
    two = {"elbow_l", "elbow_r", "wrist_l", "wrist_r", "ankle_l", "ankle_r"}
    assert {n for n, d in dof.items() if d == 2} == two and all(d == 3 for n, d in dof.items() if n not in two)
    assert set(rig.gloves) == {"left", "right"}


def test_joint_centres_within_1cm(body):
    cal, att, sk = body["cal"], body["att"], body["rom"].skeleton
    assert set(cal["joints"]) == {j.name for j in default_rig().joints[1:]}
    for name, c in cal["joints"].items():
        k = sk.index(name)
        ap, ac = att[_sensor_of(att, sk.names[sk.parents[k]])], att[_sensor_of(att, name)]
        true_p = ap.rotation.T @ (sk.offsets[k] - ap.offset)
        true_c = ac.rotation.T @ -np.asarray(ac.offset)
        assert np.linalg.norm(np.array(c["center_in_parent"]) - true_p) < 0.01, name
        assert np.linalg.norm(np.array(c["center_in_child"]) - true_c) < 0.01, name
        assert 0.002 < c["rms_residual"] < 0.02, name
    hinge = {n: c["condition"] for n, c in cal["joints"].items() if n in ("elbow_r", "knee_r")}
    assert all(v > 50 for v in hinge.values()), hinge  # reported as ill-conditioned...
    assert all(cal["joints"][n]["prior_shift"] > 0 for n in hinge)  # ...and resolved by the prior
    assert cal["joints"]["hip_l"]["condition"] < 10


def test_bone_lengths_within_1cm(body):
    sk, bones = body["rom"].skeleton, body["cal"]["bones"]
    off = {n: sk.offsets[sk.index(n)] for n in sk.names}
    mid = (off["hip_l"] + off["hip_r"]) / 2  # the fitted root sits between the hips
    assert len(bones) == 14
    for name, length in bones.items():
        parent, child = name.split("-")
        true = np.linalg.norm(off[child] - mid) if parent == "pelvis" else np.linalg.norm(off[child])
        assert abs(length - true) < 0.01, (name, length, true)


def _true_local(walk, rom, joint, world):
    """Truth in the rig's convention: segment frames aligned with the calibration's world (`world` =
    world_from_transmitter) in the reference pose, the first frame of `rom`."""
    sk = walk.skeleton
    k, p = sk.index(joint), sk.parents[sk.index(joint)]
    r0 = rom.world_transforms()[0][0]
    rw = walk.world_transforms()[0]
    seg = world @ rw[:, k] @ r0[k].T @ world.T
    return seg if p < 0 else np.swapaxes(world @ rw[:, p] @ r0[p].T @ world.T, -1, -2) @ seg


def test_ingest_walk_angles_within_2deg(body, run_cli, tmp_path):
    cal_path = tmp_path / "cal.json"
    rc, out, err = run_cli("calibrate", body["cal_dir"], "-o", cal_path)
    assert rc == 0, err
    assert "elbow_l" in out and cal_path.is_file()
    cal = json.loads(cal_path.read_text())
    for j in cal["joints"].values():
        assert {"parent", "child", "center_in_parent", "center_in_child", "rms_residual", "condition"} <= set(j)
    motion = take_to_motion(body["walk_dir"], cal_path)
    walk, rom = body["walk"], body["rom"]
    assert motion.num_frames == walk.num_frames and motion.fps == pytest.approx(100.0)
    assert motion.metadata["sensor_count"] == 16 and motion.metadata["gaps"] == {"forearm_r": [[200, 212]]}
    assert set(motion.metadata["residuals"]) == set(cal["joints"])
    rig = default_rig()
    for j in rig.joints:
        full = (j.dof + "".join(a for a in "XYZ" if a not in j.dof))[:3]
        local = _true_local(walk, rom, j.name, np.array(cal["world"]["rotation"]))
        true = Rotation.from_matrix(local).as_euler(full, degrees=True)[:, : len(j.dof)]
        est = Rotation.from_quat(motion.rotations[:, motion.skeleton.index(j.name)]).as_euler(full, degrees=True)
        diff = (est[:, : len(j.dof)] - true + 180) % 360 - 180
        rms = np.sqrt((diff**2).mean(axis=0))
        assert np.all(rms < 2.0), (j.name, rms)
    # Angles are anatomical (relative to the standing reference pose): a walk flexes the knee 50-80
    # degrees (+X), stays within the rig's limits, and the gap in forearm_r was filled, not dropped.
    knee = Rotation.from_quat(motion.rotations[:, motion.skeleton.index("knee_l")]).as_euler("XZY", degrees=True)
    assert 50 < knee[:, 0].max() < 80 and knee[:, 0].min() > -5
    assert motion.metadata["limit_violations"] == {}
    # The root follows the pelvis: the midpoint of the true hip joints, within 1 cm.
    pos = walk.world_positions()
    mid = (pos[:, walk.skeleton.index("hip_l")] + pos[:, walk.skeleton.index("hip_r")]) / 2
    mid = mid @ np.array(cal["world"]["rotation"]).T
    assert np.sqrt(np.mean(np.sum((motion.root_translation - mid) ** 2, axis=1))) < 0.01
    # ... and the CLI writes the capture layer with CaptureAPI filled in.
    usd = tmp_path / "walk.usdc"
    rc, out, err = run_cli("ingest", body["walk_dir"], "--calibration", cal_path, "-o", usd)
    assert rc == 0, err
    from impress.usd import impression, skel

    stage = skel.open_stage(usd)
    anim = next(p for p in stage.Traverse() if p.GetTypeName() == "SkelAnimation")
    capture = impression.read_capture(anim)
    assert capture["sensor_count"] == 16 and "MotionStar" in capture["device"]
    facts = dict(stage.GetPrimAtPath("/walk").GetCustomDataByKey("impress"))
    assert facts["gap_ranges"] == "forearm_r:200-212" and facts["filled_samples"] == 12
    assert len(capture["residuals"]) == 14 and max(capture["residuals"]) < 0.02


def test_degenerate_calibrations_name_the_joint(body, tmp_path):
    walk, att = body["walk"], body["att"]
    still = range_of_motion(walk.skeleton, 8.0, 100.0, seed=4, rest=neutral_pose(walk), at=(0.0, 0.95, 1.0),
                            amplitude_deg={"elbow_l": (0, 0, 0)})
    with pytest.raises(InputError, match="joint 'elbow_l' never moves"):
        calibrate(simulate_body_take(still, att, seed=5))
    rom = body["rom"][:800]
    with pytest.raises(InputError, match=r"joint 'wrist_r': sensor 'hand_r' .*dropped out"):
        calibrate(simulate_body_take(rom, att, seed=6, dropout={"hand_r": (0, 800)}))
    with pytest.raises(InputError, match=r"joint '\w+': only 4 frames"):
        calibrate(simulate_body_take(rom[:4], att, seed=7))
    with pytest.raises(InputError, match=r"joint 'ankle_l': sensor 'foot_l' \(segment 'foot_l'\).*dropped out"):
        take_to_motion(simulate_body_take(walk[:50], att, seed=8, dropout={"foot_l": (0, 50)}), body["cal"])
    # A sensor missing at the start: the reference pose waits for the first moment all are valid.
    late = calibrate(simulate_body_take(body["rom"][:1500], att, seed=9, dropout={"head": (0, 30)}))
    np.testing.assert_allclose(late["segments"]["torso"]["alignment"], body["cal"]["segments"]["torso"]["alignment"],
                               atol=0.01)
    moving = calibrate(simulate_body_take(body["rom"][150:1500], att, seed=9))  # starts mid-swing
    assert any("reference frames" in w for w in moving["warnings"])
    assert body["cal"]["warnings"] == []


def test_rig_errors_name_the_key(tmp_path, run_cli):
    bad = tmp_path / "bad.toml"
    bad.write_text('[segments]\na = { sensor = "s1" }\n[joints]\nr = { child = "a" }\n'
                   'k = { parent = "a", child = "b" }\n')
    rc, out, err = run_cli("calibrate", tmp_path, "--rig", bad, "-o", tmp_path / "cal.json")
    assert rc == 2 and "joints.k" in err and "no segment named 'b'" in err and "Traceback" not in err
    assert not (tmp_path / "cal.json").exists()
    with pytest.raises(InputError, match="dof"):
        parse_rig({"segments": {"a": {"sensor": "s"}}, "joints": {"r": {"child": "a", "dof": "XXY"}}})


def test_gloves_drive_finger_joints_under_each_wrist(body):
    from impress.capture.simulate import synthetic_glove_angles

    walk, att, cal = body["walk"], body["att"], body["cal"]
    angles = synthetic_glove_angles(walk.num_frames, walk.fps, seed=9)
    take = simulate_body_take(walk, att, seed=10, gloves={"left": angles, "right": True})
    motion = take_to_motion(take, cal)
    sk = motion.skeleton
    assert sk.num_joints == 15 + 2 * 11
    assert motion.metadata["glove_joints"]["left"][0] == "thumb_cmc_l"
    assert sk.names[sk.parents[sk.index("index_mcp_r")]] == "wrist_r"
    # A PIP joint turns by its glove sensor's angle (the raw byte's 0.4-degree steps).
    pip = Rotation.from_quat(motion.rotations[:, sk.index("index_pip_l")]).magnitude()
    assert np.max(np.abs(pip - np.abs(angles[:, 5]))) < np.deg2rad(0.21)
    # Fingers hang beyond the wrist along the forearm: the middle MCP is 8-11 cm from the wrist centre.
    pos = motion.world_positions()
    d = np.linalg.norm(pos[:, sk.index("middle_mcp_l")] - pos[:, sk.index("wrist_l")], axis=1)
    assert np.all((d > 0.08) & (d < 0.11))
    elbow_to_wrist = pos[:, sk.index("wrist_l")] - pos[:, sk.index("elbow_l")]
    wrist_to_mcp = pos[:, sk.index("middle_mcp_l")] - pos[:, sk.index("wrist_l")]
    cos = np.sum(elbow_to_wrist * wrist_to_mcp, axis=1) / np.linalg.norm(elbow_to_wrist, axis=1) / d
    assert np.median(cos) > 0.7



def test_solved_motion_round_trips_through_bvh(body, tmp_path):
    """Joints come in BVH declaration order (depth first, fingers after their wrist), so the solved
    motion, gloves and all, survives write_bvh / read_bvh."""
    from impress.formats.bvh import write_bvh

    take = simulate_body_take(body["walk"][:100], body["att"], seed=13, gloves={"left": True, "right": True})
    motion = take_to_motion(take, body["cal"])
    back = read_bvh(write_bvh(motion, tmp_path / "solved.bvh"))
    assert back.skeleton.names == motion.skeleton.names
    assert np.abs(back.world_positions() - motion.world_positions()).max() < 2e-4


def test_the_real_walk_alone_calibrates_limbs_within_1cm(body):
    """No range-of-motion take at all: the walk's own 6.5 s (hinge-like knees and elbows, up to 4 m from
    the transmitter) still gives every limb joint's centre within 1 cm, thanks to the noise weights and
    the bone-radius prior; the spine, which a walk hardly bends, is flagged instead of trusted."""
    walk, att = body["walk"], body["att"]
    cal = calibrate(simulate_body_take(walk, att, seed=11), reference_frames=1)
    sk = walk.skeleton
    flagged = {w.split("'")[1] for w in cal["warnings"] if "moved only" in w}
    assert {"backbone", "neck"} <= flagged
    # Its first frame is mid-stride, not the neutral pose: the bent knee is flagged too.
    assert any("'knee_l' is bent" in w for w in cal["warnings"])
    for name, c in cal["joints"].items():
        if name in ("backbone", "neck"):
            continue
        k = sk.index(name)
        ap, ac = att[_sensor_of(att, sk.names[sk.parents[k]])], att[_sensor_of(att, name)]
        assert np.linalg.norm(np.array(c["center_in_parent"]) - ap.rotation.T @ (sk.offsets[k] - ap.offset)) < 0.01
        assert np.linalg.norm(np.array(c["center_in_child"]) + ac.rotation.T @ np.asarray(ac.offset)) < 0.01


def test_output_does_not_depend_on_how_the_transmitter_is_mounted(body):
    """A transmitter mounted Z-down and turned (as MotionStar's often is) gives the same Y-up motion: the
    world comes from the body in the reference pose, not from the transmitter's axes."""
    walk, rom, att = body["walk"], body["rom"][:1500], body["att"]
    turned = (np.array([1.0, 2.5, -0.5]), Rotation.from_euler("xz", [180, 30], degrees=True).as_matrix())
    out = []
    for tx in (None, turned):
        cal = calibrate(simulate_body_take(rom, att, noise=False, transmitter=tx))
        out.append(take_to_motion(simulate_body_take(walk[:200], att, noise=False, transmitter=tx), cal))
    a, b = out
    angle = (Rotation.from_quat(a.rotations.reshape(-1, 4)).inv() * Rotation.from_quat(b.rotations.reshape(-1, 4)))
    assert np.max(angle.magnitude()) < 1e-6
    shift = b.root_translation - a.root_translation  # only the origin (the transmitter) differs
    assert np.max(np.ptp(shift, axis=0)) < 1e-6
    np.testing.assert_allclose(a.skeleton.offsets, b.skeleton.offsets, atol=1e-6)


def test_emulated_devices_to_calibrate_to_ingest(body, tmp_path, run_cli):
    """The whole chain with the real drivers: BIRDNET and CyberGlove emulators driven by the simulated
    body, the journaled recorder, `impress calibrate` and `impress ingest` on the recorded folders."""
    from impress.capture.session import emulated_capture

    walk, rom, att = body["walk"], body["rom"], body["att"]
    emulated_capture(rom[:2000], tmp_path / "calib", duration=20.0, protocol="birdnet", gloves=(),
                     attachments=att, clock_scale=10.0)
    emulated_capture(walk, tmp_path / "take", duration=3.0, protocol="birdnet", attachments=att, clock_scale=3.0)
    rc, out, err = run_cli("calibrate", tmp_path / "calib", "-o", tmp_path / "cal.json")
    assert rc == 0, err
    cal = json.loads((tmp_path / "cal.json").read_text())
    sk = rom.skeleton
    for name, c in cal["joints"].items():
        k = sk.index(name)
        ap = att[_sensor_of(att, sk.names[sk.parents[k]])]
        assert np.linalg.norm(np.array(c["center_in_parent"]) - ap.rotation.T @ (sk.offsets[k] - ap.offset)) < 0.01
    rc, out, err = run_cli("ingest", tmp_path / "take", "--calibration", tmp_path / "cal.json", "-o",
                           tmp_path / "take.usdc")
    assert rc == 0, err
    assert "37 joints" in out  # 15 body joints + 11 finger joints under each wrist

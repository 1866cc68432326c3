"""The emulated stage the demo uses: a calibration take and a performance recorded through the real
recorder from emulators driven by a real Bandai motion, then solved by the solve stage."""

from __future__ import annotations

import numpy as np
import pytest
from impress.capture.session import emulated_capture
from impress.capture.simulate import range_of_motion, rigid_model, simulate_body_take, strap_sensors
from impress.formats.rig import default_rig
from impress.formats.take import read_take


@pytest.fixture(scope="module")
def body(bvh_path):
    from impress.formats.bvh import read_bvh

    return rigid_model(read_bvh(bvh_path("bandai/dataset-1_walk_normal_001.bvh")).resample(100.0))


def test_emulated_calibration_take_calibrates_like_the_simulation(tmp_path, body):
    from impress.solve.calibration import calibrate

    rom = range_of_motion(body.skeleton, 15.0, 100.0, seed=1, rest=body, at=(0.0, 0.95, 1.0),
                          amplitude_deg={"elbow_l": (70, 40, 3), "elbow_r": (70, 40, 3), "knee_l": (70, 3, 3),
                                         "knee_r": (70, 3, 3)})
    att = strap_sensors(body)
    take = emulated_capture(rom, tmp_path / "calib", duration=14.5, clock_scale=10.0, attachments=att, gloves=(),
                            protocol="flock", seed=4)
    assert take.sensors == default_rig().address_order and take.valid.all() and take.num_frames >= 1400
    got = calibrate(tmp_path / "calib")
    direct = calibrate(simulate_body_take(rom, att, seed=4))
    # the take holds the frames from wherever the stream started (a loaded machine starts it later in the
    # looped range of motion), so its residuals match the full simulation's to a few per cent, not exactly
    for name, joint in direct["joints"].items():
        assert got["joints"][name]["rms_residual"] == pytest.approx(joint["rms_residual"], rel=0.1, abs=2e-4), name
        np.testing.assert_allclose(got["joints"][name]["center_in_parent"], joint["center_in_parent"], atol=2e-3)


def test_emulated_demo_takes_calibrate_and_ingest(tmp_path, bvh_path, run_cli):
    from impress.capture.session import emulated_demo_takes
    from impress.formats.bvh import read_bvh

    motion = read_bvh(bvh_path("bandai/dataset-1_walk_normal_001.bvh"))
    calib, take = emulated_demo_takes(tmp_path, motion, calibration_seconds=12.0, take_seconds=0.8, clock_scale=12.0)
    rc, out, err = run_cli("calibrate", calib, "-o", tmp_path / "cal.json")
    assert rc == 0, err
    rc, out, err = run_cli("ingest", take, "--calibration", tmp_path / "cal.json", "-o", tmp_path / "take.usdc")
    assert rc == 0, err
    # The layer holds the performance as solved: every frame of the take, the calibrated 15-joint body
    # with its fingers, finite values, and a pelvis that walks (the Bandai walk: about 1 m in 0.8 s).
    from impress.usd.load import load_motion

    got = load_motion(tmp_path / "take.usdc")
    assert got.num_frames == read_take(take).num_frames
    assert {"pelvis", "backbone", "neck", "knee_l", "ankle_r", "wrist_l"} <= set(got.skeleton.names)
    assert np.isfinite(got.translations).all() and np.isfinite(got.rotations).all()
    travel = np.linalg.norm(got.root_translation[-1, [0, 2]] - got.root_translation[0, [0, 2]])
    assert 0.5 < travel < 1.5, travel


def test_emulated_performance_with_gloves(tmp_path, body):
    take = emulated_capture(body, tmp_path / "take", duration=1.0, clock_scale=2.0)
    again = read_take(tmp_path / "take")
    assert again.sensors == default_rig().address_order and again.valid.all() and again.num_frames >= 90
    assert set(again.gloves) == {"left", "right"} and len(again.gloves["left"].time) >= 90
    assert again.info["devices"]["body"]["protocol"] == "birdnet"
    assert take.num_frames == again.num_frames


def test_the_demo_records_its_takes_anew_on_a_second_run(tmp_path):
    """`make demo` twice into the same folder: the second run's capture step replaces the first run's
    takes (the recorder alone refuses a folder that holds one) and leaves the rest of the stage alone."""
    from impress.demo import step_capture

    first = step_capture(tmp_path, calibration_seconds=3.0, take_seconds=0.5)
    mine = tmp_path / "stage" / "notes.txt"
    mine.write_text("kept")
    stamps = [(p / "take.json").stat().st_mtime_ns for p in first]
    second = step_capture(tmp_path, calibration_seconds=3.0, take_seconds=0.5)
    assert second == first
    assert all((p / "take.json").stat().st_mtime_ns > s for p, s in zip(second, stamps, strict=True))
    assert mine.read_text() == "kept"

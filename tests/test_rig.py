"""The rig TOML is the one source of the rig's facts: the sensor names in address order, where each sensor
is strapped, and the CyberGlove calibration defaults. The recorder (`--names default-rig`), the simulator,
the glove decoder and the solver all take them from it through impress.formats.rig: change the file and
every one of them follows."""

from __future__ import annotations

import re
import tomllib

import numpy as np
import pytest
from impress.capture import cyberglove, recorder
from impress.capture.simulate import neutral_pose, range_of_motion, rigid_model, simulate_body_take, strap_sensors
from impress.errors import InputError
from impress.formats import rig as rigfile
from impress.formats.bvh import read_bvh
from impress.formats.take import write_take


@pytest.fixture(scope="module")
def walk(bvh_path):
    return rigid_model(read_bvh(bvh_path("bandai/dataset-1_walk_normal_001.bvh")).resample(100.0))


@pytest.fixture
def other_default_rig(tmp_path, monkeypatch):
    """The bundled rig with every sensor renamed and another glove calibration, installed as the default."""
    text = rigfile.default_rig_path().read_text()
    text = re.sub(r'sensor = "(\w+)"', r'sensor = "s_\1"', text)
    text = text.replace('room_sensors = ["reference"]', 'room_sensors = ["stand"]')
    text = re.sub(r"(?m)^offset = 50 ", "offset = 60 ", text)
    text = re.sub(r"(?m)^gain = 0.4 ", "gain = 0.5 ", text)
    path = tmp_path / "rig.toml"
    path.write_text(text)
    monkeypatch.setattr(rigfile, "default_rig_path", lambda: path)
    rigfile.default_glove_calibration.cache_clear()
    yield rigfile.default_rig()
    monkeypatch.undo()
    rigfile.default_glove_calibration.cache_clear()


def test_the_default_rig_toml_holds_the_sensors_in_address_order_and_the_glove_defaults():
    data = tomllib.loads(rigfile.default_rig_path().read_text())
    rig = rigfile.default_rig()
    assert rig.address_order == [s["sensor"] for s in data["segments"].values()] + data["room_sensors"]
    assert len(rig.address_order) == 16 and rig.address_order[-1] == "reference"
    glove = data["glove_calibration"]
    assert rigfile.default_glove_calibration() == (glove["offset"], glove["gain"])
    assert all(s.placement is not None for s in rig.segments.values())


def test_every_consumer_follows_the_rig_file(other_default_rig, walk):
    names = other_default_rig.address_order
    assert names[0] == "s_pelvis" and names[-1] == "stand"
    assert recorder.sensor_names(16, ["default-rig"]) == names
    assert recorder.sensor_names(3, ["default-rig"]) == names[:3]
    with pytest.raises(InputError, match="16 sensors, --sensors is 17"):
        recorder.sensor_names(17, ["default-rig"])
    cal = cyberglove.Calibration()
    assert np.all(cal.offset == 60.0) and np.all(cal.gain == 0.5)
    assert np.all(cyberglove.load_calibration(None).offset == 60.0)
    assert np.all(cyberglove.Calibration.from_dict({"gain": 0.25}).offset == 60.0)
    assert list(strap_sensors(walk)) == names[:-1]
    take = simulate_body_take(walk[:30], seed=1, gloves={"left": True})
    assert take.sensors == names
    raw = take.gloves["left"].raw.astype(np.float64)
    np.testing.assert_allclose(take.gloves["left"].angles, np.deg2rad((raw - 60.0) * 0.5))


def test_the_bundled_glove_default_is_the_protocols_convention():
    # device-protocols.md section 4: angle = (raw - offset) x gain, defaults offset 50, gain 0.4 degrees
    cal = cyberglove.Calibration()
    raw = np.array([[50] * 18, [60] * 18], dtype=np.uint8)
    np.testing.assert_allclose(cal.angles(raw)[:, 0], [0.0, np.deg2rad(4.0)])


@pytest.mark.parametrize(("segment", "key", "message"), [
    ({"sensor": "s", "on": "inside", "toward": "up", "at": 0.1}, "segments.a.on", "on must be one of"),
    ({"sensor": "s", "on": "left", "toward": "up"}, "segments.a", "on, toward and at together"),
    ({"sensor": "s", "on": "left", "toward": "elsewhere", "at": 0.5}, "segments.a.toward", "neither a joint"),
    ({"sensor": "s", "on": "left", "toward": "up", "at": -1}, "segments.a.at", "a number >= 0"),
])
def test_placement_mistakes_name_the_key(segment, key, message):
    with pytest.raises(InputError, match=message) as exc:
        rigfile.parse_rig({"segments": {"a": segment}, "joints": {"r": {"child": "a"}}}, "rig.toml")
    assert exc.value.where == key


@pytest.mark.parametrize(("table", "key"), [({"offset": 50, "gain": 0}, "gain"), ({"gain": 0.4}, "offset"),
                                            ({"offset": "50", "gain": 0.4}, "offset"), (7, "offset")])
def test_glove_calibration_mistakes_name_the_key(table, key):
    with pytest.raises(InputError, match=f"needs {key}") as exc:
        rigfile.parse_rig({"segments": {"a": {"sensor": "s"}}, "joints": {"r": {"child": "a"}},
                           "glove_calibration": table}, "rig.toml")
    assert exc.value.where == f"glove_calibration.{key}"


def test_the_rig_round_trips_through_its_dict_form():
    rig = rigfile.default_rig()
    back = rigfile.parse_rig(rigfile.rig_to_dict(rig), "CAL.json")
    assert back.address_order == rig.address_order and back.glove_calibration == rig.glove_calibration
    assert [s.placement for s in back.segments.values()] == [s.placement for s in rig.segments.values()]
    assert [s.radius for s in back.segments.values()] == [s.radius for s in rig.segments.values()]
    assert [(j.name, j.parent, j.child, j.dof) for j in back.joints] == [(j.name, j.parent, j.child, j.dof)
                                                                          for j in rig.joints]


def test_calibrate_takes_a_studio_rig_without_placements_or_glove_table(tmp_path, walk, run_cli):
    """A rig file need not say where sensors sit or how gloves read: only the simulator needs those."""
    text = rigfile.default_rig_path().read_text()
    text = re.sub(r',\s+on = "\w+",\s+toward = "\w+",\s+at = [\d.]+', "", text)
    text = text[: text.index("[glove_calibration]")]
    studio = tmp_path / "studio.toml"
    studio.write_text(text)
    rig = rigfile.load_rig(studio)
    assert rig.glove_calibration is None and all(s.placement is None for s in rig.segments.values())
    with pytest.raises(ValueError, match="needs on, toward, at"):
        strap_sensors(walk, rig)
    rom = range_of_motion(walk.skeleton, 8.0, 100.0, seed=1, rest=neutral_pose(walk), at=(0.0, 0.95, 1.0))
    write_take(simulate_body_take(rom, strap_sensors(walk), seed=2), tmp_path / "calib")
    rc, out, err = run_cli("calibrate", tmp_path / "calib", "--rig", studio, "-o", tmp_path / "cal.json")
    assert rc == 0, err
    assert "14 joint centres" in out

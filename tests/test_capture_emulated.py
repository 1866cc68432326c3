"""The capture path through real ptys and loopback sockets: drivers against emulators, the recorder
into take folders, faults, hostile devices, and the `impress capture` command."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest
from impress.capture import birdnet, flock, ports
from impress.capture.emulators.base import Faults
from impress.capture.emulators.birdnet import BirdnetEmulator
from impress.capture.emulators.flock import FlockEmulator
from impress.capture.emulators.glove import GloveEmulator
from impress.capture.recorder import BodyOptions, GloveOptions, record_take
from impress.capture.records import FORMATS, INCH, fractions_to_pose
from impress.capture.session import stage_poses
from impress.formats.take import read_take
from scipy.spatial.transform import Rotation

FS36 = 36 * INCH


@pytest.fixture(scope="module")
def stage(bvh_path):
    """The default rig's 16 sensors on a real Bandai walk (noisy, as a tracker sees it), at 100 Hz; the
    emulators loop it."""
    from impress.formats.bvh import read_bvh

    motion = read_bvh(bvh_path("bandai/dataset-1_walk_normal_001.bvh"))[60:130]  # within 144 in of the centre
    return stage_poses(motion, 100.0, 16, seed=1, transmitter="centre")


def _random_poses(frames, sensors, reach=0.85, seed=0):
    rng = np.random.default_rng(seed)
    pos = rng.uniform(-reach, reach, (frames, sensors, 3))
    rot = Rotation.random(frames * sensors, random_state=seed).as_matrix().reshape(frames, sensors, 3, 3)
    return pos, rot


def _read_for(port, seconds):
    end, buf = time.monotonic() + seconds, bytearray()
    while time.monotonic() < end:
        buf += port.read(65536)
    return bytes(buf)


@pytest.mark.parametrize("name", list(FORMATS))
def test_every_flock_format_through_a_pty_equals_truth(name):
    fmt = FORMATS[name]
    pos, rot = _random_poses(120, 4, seed=fmt.code)
    em = FlockEmulator(pos, rot, rate=100.0, clock_scale=5.0).start()
    try:
        port = ports.open_port(em.address, 115200, timeout=0.05)
        drv = flock.FlockDriver(port, sensors=4, fmt=name, settle_s=0.0)
        settings = drv.configure()
        assert settings.pos_scale_in == 36.0 and settings.measurement_rate == pytest.approx(100.0, abs=0.01)
        drv.start_stream()
        data = _read_for(port, 0.25)
        drv.stop_stream()
        port.close()
    finally:
        em.stop()
    batch, garbage = flock.decode_stream(data, fmt, 4)
    assert garbage == 0 and len(batch.slot) >= 4 * 50
    tp, tr = em.truth()
    frame, sensor = batch.slot // 4, batch.slot % 4
    dec = fractions_to_pose(fmt, batch.words / 32768.0, FS36)
    if fmt.has_position:
        assert np.abs(dec.position - tp[frame, sensor]).max() <= FS36 / 8192
    if fmt.orientation == "matrix":
        assert np.abs(dec.raw_orientation - tr[frame, sensor]).max() <= 1 / 8192
    elif fmt.orientation == "angles":  # azimuth, elevation, roll: 180 degrees full scale
        ang = Rotation.from_matrix(tr[frame, sensor]).as_euler("ZYX", degrees=True)
        assert np.abs((dec.raw_orientation - ang + 180) % 360 - 180).max() <= 180 / 8192
    elif fmt.orientation == "quaternion":
        assert np.abs(dec.rotation - tr[frame, sensor]).max() <= 4 / 8192


@pytest.mark.parametrize("name", list(FORMATS))
def test_every_birdnet_format_over_a_socket_equals_truth(name):
    fmt = FORMATS[name]
    pos, rot = _random_poses(120, 3, reach=3.0, seed=fmt.code)
    em = BirdnetEmulator(pos, rot, rate=144.0, clock_scale=3.0)
    em.listen()
    em.start()
    try:
        port = ports.open_port(em.address, timeout=0.05)
        drv = birdnet.BirdnetDriver(port, 3, name, timeout=1.0)
        settings = drv.configure()
        assert settings.measurement_rate == 144.0 and settings.pos_scale_in == 144.0
        drv.start_stream()
        data = _read_for(port, 0.2)
        drv.stop_stream()
        port.close()
    finally:
        em.stop()
    dec = birdnet.BirdnetDecoder(3)
    batch = dec.feed(data)
    assert len(batch.slot) >= 3 * 50 and dec.garbage == 0 and dec.bad == 0
    got, _ = birdnet.decode_pose(batch, fmt, 144.0)
    tp, tr = em.truth()
    frame, sensor = batch.slot // 3, batch.slot % 3
    if fmt.has_position:
        assert np.abs(got.position - tp[frame, sensor]).max() <= 144 * INCH / 32767
    if fmt.orientation == "matrix":
        assert np.abs(got.raw_orientation - tr[frame, sensor]).max() <= 1 / 32768
    elif fmt.orientation == "angles":
        ang = Rotation.from_matrix(tr[frame, sensor]).as_euler("ZYX", degrees=True)
        assert np.abs((got.raw_orientation - ang + 180) % 360 - 180).max() <= 180 / 32767
    elif fmt.orientation == "quaternion":
        assert np.abs(got.rotation - tr[frame, sensor]).max() <= 4 / 32768


def test_point_mode_returns_one_group_record_per_bird():
    pos, rot = _random_poses(50, 3)
    with FlockEmulator(pos, rot, rate=100.0) as em:
        port = ports.open_port(em.address, 38400, timeout=0.05)
        drv = flock.FlockDriver(port, sensors=3, fmt="POSITION/QUATERNION", settle_s=0.0)
        drv.configure()
        data = drv.poll()
        port.close()
    assert len(data) == 3 * 15
    batch, _ = flock.decode_stream(data, FORMATS["POSITION/QUATERNION"], 3)
    dec = fractions_to_pose(FORMATS["POSITION/QUATERNION"], batch.words / 32768.0, FS36)
    np.testing.assert_allclose(dec.position, pos[em.emitted[-1]], atol=FS36 / 8192)


def _record(tmp_path, body_em, glove_ems=(), duration=1.0, **body_kw):
    kw = {"sensors": body_em.birds, "settle_s": 0.0, "timeout": 0.5, **body_kw}
    body = BodyOptions(body_em.address, **kw)
    gloves = [GloveOptions(side, g.address) for side, g in glove_ems]
    return record_take(tmp_path / "take", body, gloves, duration, progress=False)


def test_recorded_take_equals_truth_with_gloves_on_one_clock(tmp_path, stage):
    names, pos, rot, angles = stage
    body_em = BirdnetEmulator(pos, rot, rate=100.0, full_scale_in=180, clock_scale=3.0)
    body_em.listen()
    gl = GloveEmulator(angles["left"], rate=100.0, clock_scale=3.0)
    gr = GloveEmulator(angles["right"], rate=100.0, clock_scale=3.0)
    for em in (body_em, gl, gr):
        em.start()
    try:
        take = _record(tmp_path, body_em, [("left", gl), ("right", gr)], duration=0.6, protocol="birdnet",
                       names=names)
    finally:
        for em in (body_em, gl, gr):
            em.stop()
    assert take.sensors == names and take.fps == 100.0
    f = take.num_frames
    assert f >= 120 and take.valid.all() and take.info["dropped"]["body"] == 0
    tp, tr = body_em.truth()
    assert np.abs(take.position - tp[:f]).max() <= 180 * INCH / 32767
    assert np.abs(take.rotation - tr[:f]).max() <= 2 / 8192
    # frame times are on the take clock: the device clock runs 3x fast here, so 1/300 s apart
    np.testing.assert_allclose(np.diff(take.time), 0.01 / 3, rtol=0.05)
    for side, em in (("left", gl), ("right", gr)):
        g = take.gloves[side]
        n = len(g.time)
        assert n >= 100
        np.testing.assert_array_equal(g.raw, em.raw[np.array(em.emitted[:n])])
        np.testing.assert_allclose(np.rad2deg(g.angles - angles[side][np.array(em.emitted[:n])]), 0, atol=0.2 + 1e-9)
        # one clock: glove and body times overlap on the take clock
        assert abs(g.time[0] - take.time[0]) < 0.2 and np.all(np.diff(g.time) >= 0)
    again = read_take(tmp_path / "take")
    np.testing.assert_array_equal(again.position, take.position)
    meta = json.loads((tmp_path / "take" / "take.json").read_text())
    assert meta["devices"]["body"]["protocol"] == "birdnet" and meta["devices"]["glove_left"]["sensors"] == 18


def test_flock_take_with_line_faults_drops_only_damaged_records(tmp_path, stage):
    names, pos, rot, _ = stage
    em = FlockEmulator(pos, rot, rate=100.0, ert=True, clock_scale=4.0, faults=Faults(damage=0.02, seed=3))
    em.start()
    try:
        take = _record(tmp_path, em, duration=0.5, names=names, pos_scale_in=144.0, baud=115200)
    finally:
        em.stop()
    f = take.num_frames
    damaged = em.damaged_mask()
    lost = ~take.valid
    assert damaged[:f].sum() > 10
    assert not np.any(lost & ~damaged[:f]), "an undamaged record was lost"
    assert lost.sum() >= 0.8 * damaged[:f].sum()
    # drops are counted between the first and the last record received (a take that stops mid-frame
    # has not dropped the rest of that frame)
    flat = take.valid.ravel()
    span = np.flatnonzero(flat)
    assert take.info["dropped"]["body"] == (~flat[span[0] : span[-1] + 1]).sum()
    tp, tr = em.truth()
    ok = take.valid
    assert np.abs(take.position[ok] - tp[:f][ok]).max() <= 144 * INCH / 8192
    assert np.abs(take.rotation[ok] - tr[:f][ok]).max() <= 2 / 8192
    assert take.info["capture"]["body"]["garbage_bytes"] > 0


def test_device_that_never_answers_is_a_clear_error(tmp_path, run_cli):
    pos, rot = _random_poses(10, 2)
    with FlockEmulator(pos, rot, respond=False) as em:
        t = time.monotonic()
        with pytest.raises(flock.DeviceError, match="no reply to EXAMINE VALUE 10"):
            _record(tmp_path, em)
        # it gives up after its reply timeout (0.5 s here) instead of waiting on: a hang bound, not a speed
        assert time.monotonic() - t < 20 * 0.5
        rc, out, err = run_cli("capture", "--body", em.address, "--sensors", "2", "--settle", "0", "--timeout", "0.3",
                               "-o", tmp_path / "t2")
    assert rc == 2 and "no reply" in err and "Traceback" not in err
    assert not (tmp_path / "t2" / "take.json").exists()


def test_birdnet_server_that_sends_garbage_is_a_clear_error(tmp_path):
    import socket
    import threading

    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)

    def serve():
        conn, _ = srv.accept()
        conn.recv(64)
        conn.sendall(b"HTTP/1.1 400 Bad Request\r\n\r\n")
        time.sleep(1)
        conn.close()

    threading.Thread(target=serve, daemon=True).start()
    port = ports.open_port(f"socket://127.0.0.1:{srv.getsockname()[1]}")
    with pytest.raises(flock.DeviceError, match="not a BIRDNET packet"):
        birdnet.BirdnetDriver(port, 4, timeout=0.5).configure()
    port.close()
    srv.close()


def test_disconnect_mid_take_keeps_what_arrived(tmp_path, stage):
    names, pos, rot, _ = stage
    em = FlockEmulator(pos[:, :4], rot[:, :4], rate=100.0, ert=True, clock_scale=4.0,
                       faults=Faults(disconnect_after=1.2))
    em.start()
    try:
        t = time.monotonic()
        take = _record(tmp_path, em, duration=30.0, pos_scale_in=144.0, names=names[:4])
        # the take ends at the disconnect (0.3 s of wall time in), not after the 30 s it was asked for
        assert time.monotonic() - t < 30.0 / 2
    finally:
        em.stop()
    assert em.disconnected
    assert "disconnect" in (take.info["capture"]["body"]["disconnect"] or "")
    sent = len(em.truth()[0])
    assert take.num_frames >= 30 and take.valid[:-1].all()
    assert take.num_frames >= sent - 2, f"{sent} frames sent before the disconnect, {take.num_frames} kept"
    assert read_take(tmp_path / "take").num_frames == take.num_frames


def test_unplugged_glove_records_are_counted(tmp_path, stage):
    names, pos, rot, angles = stage
    body = FlockEmulator(pos[:, :2], rot[:, :2], rate=100.0, ert=True, clock_scale=4.0)
    glove = GloveEmulator(angles["left"], rate=100.0, unplug_after=0.8, clock_scale=4.0)
    for em in (body, glove):
        em.start()
    try:
        take = _record(tmp_path, body, [("left", glove)], duration=0.5, pos_scale_in=144.0)
    finally:
        for em in (body, glove):
            em.stop()
    info = take.info["capture"]["glove_left"]
    assert info["errors"]["glove"] > 20 and info["error_records"] == info["errors"]["glove"]
    kept = len(take.gloves["left"].time)
    assert kept >= 40 and kept + info["error_records"] >= 120  # 0.5 s at 4x of a 100 Hz glove: about 200


def test_glove_not_plugged_in_at_start(tmp_path):
    pos, rot = _random_poses(10, 1)
    body = FlockEmulator(pos, rot).start()
    glove = GloveEmulator(np.zeros((10, 18)), plugged=False).start()
    try:
        with pytest.raises(flock.DeviceError, match="no glove plugged in"):
            _record(tmp_path, body, [("left", glove)])
    finally:
        body.stop()
        glove.stop()


def test_cli_capture_then_replay(tmp_path, run_cli, stage):
    names, pos, rot, _ = stage
    out = tmp_path / "take"
    with FlockEmulator(pos[:, :3], rot[:, :3], rate=100.0, ert=True, clock_scale=3.0) as em:
        rc, stdout, err = run_cli("capture", "--body", em.address, "--sensors", "3", "--duration", "0.4",
                                  "--settle", "0", "--scale-in", "144", "--format", "POSITION/ANGLES",
                                  "--names", ",".join(names[:3]), "-o", out)
    assert rc == 0, err
    assert "frames at 100 Hz x 3 sensors" in stdout
    take = read_take(out)
    assert take.sensors == names[:3] and take.valid.all()
    (out / "sensors.npz").unlink()
    rc, stdout, err = run_cli("capture", "--replay", out)
    assert rc == 0, err
    again = read_take(out)
    np.testing.assert_array_equal(again.position, take.position)
    np.testing.assert_array_equal(again.rotation, take.rotation)
    # a second take into the same folder is refused, nothing is touched
    rc, _, err = run_cli("capture", "--body", em.address, "-o", out)
    assert rc == 2 and "already holds a take" in err


@pytest.mark.parametrize("args, message", [
    (["--duration", "1"], "needs --body PORT and -o TAKE_DIR"),
    (["--body", "/dev/does-not-exist", "-o", "{tmp}/x"], "cannot open port"),
    (["--body", "loop://", "--format", "ANGLES", "-o", "{tmp}/x"], "a take needs one of"),
    (["--replay", "{tmp}"], "no journal/body.bin"),
])
def test_cli_capture_bad_input(tmp_path, run_cli, args, message):
    rc, _, err = run_cli("capture", *[a.replace("{tmp}", str(tmp_path)) for a in args])
    assert rc == 2 and message in err and "Traceback" not in err


def test_a_loop_url_without_a_device_times_out(tmp_path, run_cli):
    # loop:// echoes what is written: the "device" answers with our own commands, never a valid reply
    rc, _, err = run_cli("capture", "--body", "loop://", "--sensors", "2", "--settle", "0", "--timeout", "0.3",
                         "-o", tmp_path / "x")
    assert rc == 2 and "error" in err


class _Noise(FlockEmulator):
    """A 'device' that answers nothing and spews random bytes (a wrong baud rate, a wrong device)."""

    def on_bytes(self, data):
        pass

    def produce(self, t):
        if self.pending < 4096:
            self.send(self.rng.integers(0, 256, 512, dtype=np.uint8).tobytes())

    def next_due(self):
        return self.device_time() + 0.005


@pytest.mark.parametrize("kind", ["flock", "glove"])
def test_a_device_spewing_random_bytes_is_refused_quickly(tmp_path, kind):
    pos, rot = _random_poses(10, 2)
    noise = _Noise(pos, rot).start()
    body = FlockEmulator(pos, rot).start()
    try:
        t = time.monotonic()
        with pytest.raises(flock.DeviceError, match="keeps sending" if kind == "flock" else "query .G answered"):
            if kind == "flock":
                _record(tmp_path, noise)
            else:
                _record(tmp_path, body, [("left", noise)])
        assert time.monotonic() - t < 20 * 0.5  # refused after its reply timeout, not left running: a hang bound
    finally:
        noise.stop()
        body.stop()


def test_glove_calibration_file_from_the_cli(tmp_path, run_cli, stage):
    names, pos, rot, angles = stage
    cal = tmp_path / "left.json"
    cal.write_text('{"offset": 30, "gain": 0.5}')
    body = FlockEmulator(pos[:, :2], rot[:, :2], rate=100.0, ert=True, clock_scale=2.0).start()
    glove = GloveEmulator(angles["left"], rate=100.0, clock_scale=2.0).start()  # sends default-calibrated bytes
    try:
        rc, out, err = run_cli("capture", "--body", body.address, "--sensors", "2", "--scale-in", "144",
                               "--settle", "0", "--glove-left", glove.address, "--glove-calibration",
                               f"left={cal}", "--duration", "0.3", "-o", tmp_path / "take")
    finally:
        body.stop()
        glove.stop()
    assert rc == 0, err
    g = read_take(tmp_path / "take").gloves["left"]
    np.testing.assert_allclose(g.angles, np.deg2rad((g.raw - 30.0) * 0.5))
    rc, _, err = run_cli("capture", "--body", "loop://", "--glove-calibration", "middle=x.json", "-o", tmp_path / "y")
    assert rc == 2 and "left=FILE or right=FILE" in err


@pytest.mark.parametrize("protocol", ["flock", "birdnet"])
def test_point_mode_recording_with_progress_lines(tmp_path, stage, protocol):
    names, pos, rot, _ = stage
    if protocol == "flock":
        em = FlockEmulator(pos[:, :5], rot[:, :5], rate=100.0, ert=True).start()
    else:
        em = BirdnetEmulator(pos[:, :5], rot[:, :5], rate=100.0, full_scale_in=180)
        em.listen()
        em.start()
    lines: list[str] = []
    try:
        body = BodyOptions(em.address, protocol, 5, poll_hz=40.0, pos_scale_in=144.0 if protocol == "flock" else None,
                           settle_s=0.0, timeout=0.5)
        take = record_take(tmp_path / "take", body, duration=0.6, on_progress=lines.append, progress_every=0.2)
    finally:
        em.stop()
    assert take.fps == 40.0 and take.info["devices"]["body"]["poll_hz"] == 40.0
    assert 18 <= take.num_frames <= 26 and take.valid.all()
    assert np.all(np.diff(take.time) > 0.02)
    tp, _ = em.truth(streamed=False) if protocol == "flock" else em.truth()
    if protocol == "flock":
        tp = tp[1:]  # the POINT that configure() sends first (to stop any stream) was answered and drained
    scale = 144 * INCH / 8192 if protocol == "flock" else 180 * INCH / 32767
    assert np.abs(take.position - tp[: take.num_frames]).max() <= scale
    assert any("rec/s" in line and "dropped 0" in line for line in lines), lines


class _StuckFormat(FlockEmulator):
    """A unit that ignores output-format commands (stays in POSITION/ANGLES): wrong record lengths."""

    def _execute(self, cmd):
        if cmd[0] in (0x56, 0x57, 0x58, 0x59, 0x5A, 0x5C, 0x5D):
            self._target = None
            return
        super()._execute(cmd)


def test_records_of_the_wrong_length_are_reported(tmp_path, stage):
    names, pos, rot, _ = stage
    em = _StuckFormat(pos[:, :3], rot[:, :3], rate=100.0, ert=True, clock_scale=2.0).start()
    lines: list[str] = []
    try:
        body = BodyOptions(em.address, sensors=3, pos_scale_in=144.0, settle_s=0.0)
        take = record_take(tmp_path / "take", body, duration=1.3, on_progress=lines.append, progress=False)
    finally:
        em.stop()
    assert take.num_frames == 0 and take.info["capture"]["body"]["garbage_bytes"] > 5000
    assert any("no valid record" in line and "wrong record format" in line for line in lines), lines


def test_rts_reset_on_a_port_without_rts_is_a_clear_error(tmp_path, run_cli):
    pos, rot = _random_poses(10, 2)
    with FlockEmulator(pos, rot) as em:
        rc, _, err = run_cli("capture", "--body", em.address, "--sensors", "2", "--rts-reset", "-o", tmp_path / "x")
    assert rc == 2 and "cannot drive RTS" in err

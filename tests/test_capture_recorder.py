"""The recorder under stress: 16 sensors in group mode at 100 Hz for 60 s of device time with nothing
lost, SIGKILL mid-take then --replay, and Ctrl-C ending a take cleanly (the recorder in a subprocess)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from impress.capture import flock
from impress.capture.emulators.flock import FlockEmulator
from impress.capture.journal import read_stream
from impress.capture.recorder import BodyOptions, record_take
from impress.capture.records import FORMATS, INCH
from impress.capture.session import stage_poses
from impress.formats.take import read_take


@pytest.fixture(scope="module")
def stage16(bvh_path):
    """The default rig on a real Bandai take, the body kept within the Flock's range."""
    from impress.formats.bvh import read_bvh

    motion = read_bvh(bvh_path("bandai/dataset-1_walk_happy_001.bvh"))
    names, pos, rot, _ = stage_poses(motion, 100.0, 16, seed=2, gloves=(), transmitter="centre")
    keep = np.all(np.abs(pos) < 140 * INCH, axis=(1, 2))
    return names, pos[keep], rot[keep]


def test_16_sensors_100hz_60s_group_mode_nothing_lost(tmp_path, stage16):
    names, pos, rot = stage16
    scale = 20.0  # 60 s of device time in about 3 s of wall time (a pty has no baud limit)
    em = FlockEmulator(pos, rot, rate=100.0, ert=True, clock_scale=scale).start()
    try:
        take = record_take(tmp_path / "take", BodyOptions(em.address, sensors=16, names=names, pos_scale_in=144.0,
                                                          settle_s=0.0), duration=60.0 / scale, progress=False)
    finally:
        em.stop()
    tp, tr = em.truth()
    sent = len(tp)
    assert sent >= 5900
    # every frame the device sent before the stop command is in the take, complete and exact
    assert take.num_frames >= sent - 1 and take.num_frames <= sent
    assert take.valid.all() and take.info["dropped"]["body"] == 0
    assert take.info["capture"]["body"]["garbage_bytes"] == 0
    f = take.num_frames
    assert np.abs(take.position - tp[:f]).max() <= 144 * INCH / 8192
    assert np.abs(take.rotation - tr[:f]).max() <= 2 / 8192
    assert np.all(np.diff(take.time) > 0)


def _spawn(args, env_extra=None):
    env = {**os.environ, "PYTHONUNBUFFERED": "1", **(env_extra or {})}
    return subprocess.Popen([sys.executable, "-m", "impress.cli", *map(str, args)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, env=env, cwd=os.getcwd())


def _wait_for_stream(journal, min_bytes, proc, timeout=20.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if journal.exists() and journal.stat().st_size > min_bytes:
            return
        if proc.poll() is not None:
            raise AssertionError(f"recorder exited early: {proc.stderr.read().decode()}")
        time.sleep(0.05)
    raise AssertionError("the recorder never streamed")


def test_sigkill_then_replay_recovers_every_journaled_record(tmp_path, stage16, run_cli):
    names, pos, rot = stage16
    out = tmp_path / "take"
    with FlockEmulator(pos, rot, rate=100.0, ert=True, clock_scale=2.0) as em:
        proc = _spawn(["capture", "--body", em.address, "--sensors", 16, "--settle", 0, "--scale-in", 144,
                       "--quiet", "-o", out])
        try:
            _wait_for_stream(out / "journal" / "body.bin", 150_000, proc)
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait(timeout=10)
        finally:
            if proc.poll() is None:
                proc.kill()
        assert proc.returncode == -signal.SIGKILL
    assert not (out / "take.json").exists()  # killed before the arrays were written
    # what reached the journal, counted independently: clean 25-byte records after the stream marker
    data = read_stream(out / "journal" / "body.bin").data
    complete = len(data) // 25
    assert complete >= 4000
    rc, stdout, err = run_cli("capture", "--replay", out)
    assert rc == 0, err
    take = read_take(out)
    assert int(take.valid.sum()) in (complete, complete - 1)  # the last record waits for its successor
    tp, tr = em.truth()
    f = take.num_frames
    ok = take.valid
    assert np.abs(take.position[ok] - tp[:f][ok]).max() <= 144 * INCH / 8192
    assert take.sensors == [f"sensor{i:02d}" for i in range(1, 17)]


def test_ctrl_c_ends_a_take_cleanly(tmp_path, stage16):
    names, pos, rot = stage16
    out = tmp_path / "take"
    with FlockEmulator(pos[:, :4], rot[:, :4], rate=100.0, ert=True) as em:
        proc = _spawn(["capture", "--body", em.address, "--sensors", 4, "--settle", 0, "--scale-in", 144, "-o", out])
        try:
            _wait_for_stream(out / "journal" / "body.bin", 5_000, proc)
            time.sleep(0.3)
            proc.send_signal(signal.SIGINT)
            stdout, stderr = proc.communicate(timeout=20)
        finally:
            if proc.poll() is None:
                proc.kill()
    assert proc.returncode == 0, stderr.decode()
    assert b"frames at 100 Hz x 4 sensors" in stdout
    take = read_take(out)
    assert take.num_frames >= 30 and take.valid[:-1].all()
    batch, _ = flock.decode_stream(read_stream(out / "journal" / "body.bin").data, FORMATS["POSITION/MATRIX"], 4)
    assert take.valid.sum() == len(batch.slot)

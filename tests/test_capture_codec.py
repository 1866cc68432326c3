"""Capture codecs without a line: 14-bit Flock words, BIRDNET packets, CyberGlove records; resync after
damage; hypothesis fuzzing of every decoder with hostile bytes."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from impress.capture import birdnet, cyberglove, flock
from impress.capture.emulators.base import Faults, damage_records
from impress.capture.records import FORMATS, INCH, fractions_to_pose, pose_to_fractions
from scipy.spatial.transform import Rotation

FS = 36 * INCH


def _poses(n, seed=0, reach=0.85):
    rng = np.random.default_rng(seed)
    return rng.uniform(-reach, reach, (n, 3)), Rotation.random(n, random_state=seed).as_matrix()


def test_word_encoding_matches_the_protocol_examples():
    # device-protocols.md 1.3: +12 in at FS 36 -> AA 15 (first word); -90 deg at FS 180 -> 00 60;
    # 0 as first word -> 80 00; -36 in -> 00 40.
    assert bytes(flock.encode_words(np.array([[12 / 36]]))) == b"\xaa\x15"
    assert bytes(flock.encode_words(np.array([[0.0, -90 / 180]])))[2:] == b"\x00\x60"
    assert bytes(flock.encode_words(np.array([[0.0]]))) == b"\x80\x00"
    assert bytes(flock.encode_words(np.array([[0.0, -1.0]])))[2:] == b"\x00\x40"
    raw = flock.decode_words(np.frombuffer(b"\xaa\x15", np.uint8)[None])
    assert raw[0, 0] / 32768 * 36 == pytest.approx(11.997, abs=1e-3)


@pytest.mark.parametrize("name", list(FORMATS))
def test_flock_round_trip_within_quantisation(name):
    fmt = FORMATS[name]
    pos, rot = _poses(500, seed=len(name))
    frac = pose_to_fractions(fmt, pos, rot, FS)
    rec = flock.encode_words(frac)
    assert rec.shape == (500, fmt.flock_bytes)
    assert np.all(rec[:, 0] & 0x80) and not np.any(rec[:, 1:] & 0x80)  # the phasing bit
    dec = fractions_to_pose(fmt, flock.decode_words(rec) / 32768.0, FS)
    lsb = 1 / 8192
    if fmt.has_position:
        assert np.abs(dec.position - pos).max() <= FS * lsb
    if fmt.orientation == "matrix":
        assert np.abs(dec.raw_orientation - rot).max() <= lsb
        assert np.abs(dec.rotation - rot).max() <= 2 * lsb
    elif fmt.orientation == "quaternion":
        xyzw = Rotation.from_matrix(np.swapaxes(rot, 1, 2)).as_quat()
        wxyz = np.concatenate([xyzw[:, 3:], xyzw[:, :3]], 1) * np.sign(xyzw[:, 3:])
        assert np.abs(dec.raw_orientation - wxyz).max() <= lsb
        assert np.abs(dec.rotation - rot).max() <= 4 * lsb
    elif fmt.orientation == "angles":
        ang = Rotation.from_matrix(rot).as_euler("ZYX", degrees=True)
        diff = (dec.raw_orientation - ang + 180) % 360 - 180
        assert np.abs(diff).max() <= 180 * lsb
    assert dec.ok.all()


def test_angles_follow_the_zyx_convention():
    fmt = FORMATS["ANGLES"]
    az, el, roll = 30.0, -20.0, 10.0
    r = Rotation.from_euler("ZYX", [az, el, roll], degrees=True).as_matrix()
    manual = (Rotation.from_euler("z", az, degrees=True) * Rotation.from_euler("y", el, degrees=True)
              * Rotation.from_euler("x", roll, degrees=True)).as_matrix()
    np.testing.assert_allclose(r, manual, atol=1e-12)
    dec = fractions_to_pose(fmt, pose_to_fractions(fmt, np.zeros(3), r, FS), FS)
    np.testing.assert_allclose(dec.raw_orientation[0], [az, el, roll], atol=180 / 8192)


def test_matrix_words_are_r_transpose_in_column_order():
    # M = R^T, sent m11, m21, m31, m12, ...: the first three words are M's first column = R's first row.
    r = Rotation.from_euler("z", 90, degrees=True).as_matrix()  # sensor x -> transmitter y
    frac = pose_to_fractions(FORMATS["MATRIX"], np.zeros(3), r, FS)[0]
    m = r.T
    np.testing.assert_allclose(frac, [m[0, 0], m[1, 0], m[2, 0], m[0, 1], m[1, 1], m[2, 1], m[0, 2], m[1, 2], m[2, 2]])


def _group_stream(fmt, n, frames, seed=0):
    pos, rot = _poses(n * frames, seed)
    rec = flock.encode_words(pose_to_fractions(fmt, pos, rot, FS))
    addr = np.tile(np.arange(1, n + 1, dtype=np.uint8), frames)[:, None]
    return np.concatenate([rec, addr], axis=1), pos, rot


def test_group_decoder_resyncs_and_drops_only_damaged_records():
    fmt = FORMATS["POSITION/MATRIX"]
    n, frames = 16, 300
    recs, pos, _ = _group_stream(fmt, n, frames, seed=3)
    rng = np.random.default_rng(5)
    data, damaged = damage_records(recs, Faults(damage=0.03, seed=5), rng)
    assert damaged.sum() > 50
    batch, garbage = flock.decode_stream(b"\x13\x37garbage" + data, fmt, n)
    kept = np.zeros(n * frames, bool)
    kept[batch.slot] = True
    assert not np.any(kept & ~recs.any(axis=1))
    assert np.all(kept | damaged), "an undamaged record was lost"
    assert (~kept).sum() <= damaged.sum() and (~kept).sum() > 0.8 * damaged.sum()
    dec = fractions_to_pose(fmt, batch.words / 32768.0, FS)
    assert np.abs(dec.position - pos[batch.slot]).max() <= FS / 8192  # every kept record is exact
    assert garbage > 0


def test_lost_phasing_byte_keeps_the_previous_record():
    fmt = FORMATS["POSITION/ANGLES"]
    recs, _, _ = _group_stream(fmt, 4, 3)
    data = bytearray(recs.tobytes())
    L = recs.shape[1]
    del data[5 * L]  # the phasing byte of record 5: records 4 and 5 merge
    batch, _ = flock.decode_stream(bytes(data), fmt, 4)
    assert sorted(batch.slot.tolist()) == [s for s in range(12) if s != 5]


def test_incremental_feed_equals_one_shot():
    fmt = FORMATS["POSITION/QUATERNION"]
    recs, _, _ = _group_stream(fmt, 5, 200, seed=9)
    data, _ = damage_records(recs, Faults(damage=0.05, seed=2), np.random.default_rng(2))
    whole, _ = flock.decode_stream(data, fmt, 5)
    dec = flock.FlockDecoder(fmt, 5)
    cuts = np.sort(np.random.default_rng(1).integers(0, len(data), 40))
    parts = [dec.feed(data[a:b]) for a, b in zip(np.r_[0, cuts], np.r_[cuts, len(data)], strict=True)]
    parts.append(dec.finish())
    np.testing.assert_array_equal(np.concatenate([p.slot for p in parts]), whole.slot)
    np.testing.assert_array_equal(np.concatenate([p.words for p in parts]), whole.words)


def test_baud_check_names_a_report_rate_that_fits():
    fmt = FORMATS["POSITION/MATRIX"]
    assert flock.baud_check(1, fmt, 100.0, 115200, group=False) is None
    msg = flock.baud_check(16, fmt, 100.0, 115200)
    assert "400000 bit/s" in msg and "every 8th" in msg and "12.5 Hz" in msg
    assert "no report rate fits" in flock.baud_check(16, fmt, 144.0, 9600)


def test_rate_count_round_trip():
    for rate in (20.0, 100.0, 144.0):
        assert flock.rate_from_count(flock.count_for_rate(rate, 25), 25) == pytest.approx(rate, rel=1e-3)


def test_birdnet_records_round_trip_and_data_info_either_order():
    for name, fmt in FORMATS.items():
        pos, rot = _poses(50, seed=fmt.code, reach=3.0)
        fs = 144 * INCH
        rec = birdnet.encode_records(pose_to_fractions(fmt, pos, rot, fs), fmt, np.arange(1, 51) % 16 + 1)
        words = rec[:, 2:].copy().view(">i2").astype(np.int16)
        dec = fractions_to_pose(fmt, birdnet.words_to_fractions(words, fmt), fs)
        if fmt.has_position:
            assert np.abs(dec.position - pos).max() <= fs / 32767, name
        assert birdnet.parse_data_info(birdnet.data_info(fmt)) is fmt
        swapped = ((birdnet.data_info(fmt) & 0x0F) << 4) | (birdnet.data_info(fmt) >> 4)
        assert birdnet.parse_data_info(swapped) is fmt
    assert birdnet.data_info(FORMATS["POSITION/MATRIX"]) == 0xC5


def test_birdnet_status_blocks_round_trip():
    system = birdnet.SystemStatus(rate=103.5, chassis_devices=2)
    birds = [birdnet.BirdStatus(status=4, address=a, data_format=0xC5) for a in (1, 2)]
    s2, b2 = birdnet.parse_status_block(birdnet.status_block(system, birds))
    assert s2.rate == pytest.approx(103.5) and s2.chassis_devices == 2
    assert [b.address for b in b2] == [1, 2] and b2[0].full_scale_in == 144.0


def test_glove_decoder_reads_errors_and_resyncs():
    cal = cyberglove.Calibration()
    raw = cal.raw(np.deg2rad(np.linspace(0, 80, 18))[None].repeat(4, 0))
    good = b"S" + raw[0].tobytes() + b"\x00"
    err = b"S" + raw[1].tobytes() + b"eseg\x00"
    data = b"\x07junk\x00" + good + err + good[:-5] + good + b"G" + raw[2].tobytes() + b"\x00"
    batch, dec = cyberglove.decode_stream(data)
    assert batch.raw.shape == (3, 18)
    assert batch.ok.tolist() == [True, False, True]
    assert batch.errors == {"sample": 1, "glove": 1}
    assert dec.bad == 2
    np.testing.assert_allclose(np.rad2deg(cal.angles(batch.raw[0])), np.linspace(0, 80, 18), atol=0.2 + 1e-9)


def test_glove_calibration_file(tmp_path):
    p = tmp_path / "cal.json"
    p.write_text('{"offset": 40, "gain": [0.5, 0.5, 0.5, 0.5, 0.5, 0.5, 0.5, 0.5, 0.5, 0.5, 0.5, 0.5, 0.5, 0.5, '
                 '0.5, 0.5, 0.5, 1.0]}')
    cal = cyberglove.load_calibration(p)
    assert cal.offset[0] == 40 and cal.gain[-1] == 1.0
    np.testing.assert_allclose(np.rad2deg(cal.angles(np.full((1, 18), 60, np.uint8)))[0, [0, 17]], [10, 20])
    p.write_text('{"offset": [1, 2], "gain": 0.4}')
    with pytest.raises(cyberglove.InputError, match="offset"):
        cyberglove.load_calibration(p)


# ---- fuzzing -------------------------------------------------------------------------------------
_fuzz = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@_fuzz
@given(st.binary(max_size=3000), st.sampled_from(list(FORMATS)), st.integers(1, 30), st.booleans())
def test_fuzz_flock_decoder_never_crashes(data, name, n, group):
    fmt = FORMATS[name]
    batch, garbage = flock.decode_stream(data, fmt, n, group)
    assert batch.words.shape == (len(batch.slot), fmt.words)
    assert np.all(np.diff(batch.slot) > 0)
    assert 0 <= garbage <= len(data)
    assert len(batch.slot) * fmt.flock_bytes <= len(data)
    fractions_to_pose(fmt, batch.words / 32768.0, FS)


@_fuzz
@given(st.binary(max_size=400), st.integers(0, 2000), st.integers(1, 16))
# Found by this test: the record's head and the junk's 0x01 passed for bird 1's record, its address
# byte behind the junk's 0x80 was dropped, and every later slot was a cycle off (FlockDecoder._forged).
@example(junk=b"\x01\x80", at=324, n=5)
def test_fuzz_flock_garbage_inside_a_clean_stream(junk, at, n):
    fmt = FORMATS["POSITION/MATRIX"]
    recs, pos, _ = _group_stream(fmt, n, 8)
    clean = recs.tobytes()
    at = min(at, len(clean))
    batch, _ = flock.decode_stream(clean[:at] + junk + clean[at:], fmt, n)
    dec = fractions_to_pose(fmt, batch.words / 32768.0, FS)
    # Whatever survived is a true record of its sensor (unless the junk itself forged one); its frame
    # is exact while the junk is shorter than half a group cycle (the address byte disambiguates the
    # rest), and counts from the first record kept (a damaged first frame shifts everything by one).
    truth = pos.reshape(8, n, 3)
    sensor = batch.slot % n
    err = np.abs(dec.position[:, None] - truth[:, sensor].transpose(1, 0, 2)).max(axis=2)  # [R, frames]
    allowed = len(junk) // fmt.flock_bytes + 1
    assert (err.min(axis=1) <= FS / 8192).sum() >= len(batch.slot) - allowed
    if len(junk) < n * (fmt.flock_bytes + 1) / 2:
        best = 0
        for shift in (0, 1):
            frame = batch.slot // n + shift
            inside = frame < 8
            best = max(best, int((err[np.flatnonzero(inside), frame[inside]] <= FS / 8192).sum()))
        assert best >= len(batch.slot) - allowed


@_fuzz
@given(st.binary(max_size=3000), st.integers(1, 16))
def test_fuzz_birdnet_decoder_never_crashes(data, n):
    dec = birdnet.BirdnetDecoder(n)
    batch = dec.feed(data)
    assert batch.words.shape == (len(batch.slot), 12)
    assert dec.garbage + len(dec._pending) <= len(data)


@_fuzz
@given(st.binary(max_size=3000))
def test_fuzz_glove_decoder_never_crashes(data):
    batch, dec = cyberglove.decode_stream(data)
    assert batch.raw.shape == (len(batch.end), 18)
    assert np.all(batch.raw > 0)


def test_birdnet_stream_decoder_fast_and_slow_paths_agree():
    fmt = FORMATS["POSITION/QUATERNION"]
    n, frames = 4, 30
    pos, rot = _poses(n * frames, seed=4, reach=3.0)
    rec = birdnet.encode_records(pose_to_fractions(fmt, pos, rot, 144 * INCH), fmt,
                                 np.tile(np.arange(1, n + 1), frames)).reshape(frames, -1)
    packets = [birdnet.Packet(k + 1, 0, k, birdnet.DATA_PACKET_MULTI, data=row.tobytes()).pack()
               for k, row in enumerate(rec)]
    bad = bytearray(packets[7])
    bad[16 + 2 * (2 + 2 * fmt.words)] = 0  # third record's address: 0, so that packet keeps two
    packets[7] = bytes(bad)
    del packets[12]  # a lost packet: its sequence number is missing
    data = b"\x00junk" + b"".join(packets[:20]) + birdnet.message(birdnet.RSP_STOP_DATA) + b"".join(packets[20:])
    dec = birdnet.BirdnetDecoder(n)
    cut = len(data) // 2
    a, b = dec.feed(data[:cut]), dec.feed(data[cut:])
    slot = np.concatenate([a.slot, b.slot])
    expect = [s for s in range(n * frames) if s // n != 12 and s not in (7 * n + 2, 7 * n + 3)]
    assert slot.tolist() == expect
    words = np.concatenate([a.words, b.words])[:, : fmt.words]
    got = fractions_to_pose(fmt, birdnet.words_to_fractions(words, fmt), 144 * INCH)
    assert np.abs(got.position - pos[slot]).max() <= 144 * INCH / 32767
    assert dec.dropped == n + 2 and dec.replies == [birdnet.RSP_STOP_DATA] and dec.garbage == 5

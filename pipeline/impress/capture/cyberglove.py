"""CyberGlove over serial: 18-sensor binary records, the resynchronising stream decoder, the per-sensor
calibration (offset, gain; defaults from the rig TOML's [glove_calibration]) and the host driver.

A record is `'G'` (polled) or `'S'` (streamed), 18 sensor bytes (1..254, never 0), then a tail: 0x00
on success, or error pairs `'e' 's'` (sample error) / `'e' 'g'` (glove unplugged) before the 0x00
(device-protocols.md 3.3). Because no sensor byte is ever 0, the terminator is the sync point: the
decoder splits the stream at zero bytes and keeps the pieces of the right shape.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from impress.capture.flock import DeviceError
from impress.errors import InputError, read_json
from impress.formats.rig import default_glove_calibration
from impress.formats.take import GLOVE_SENSORS

SENSORS = GLOVE_SENSORS
ABORT, REINIT, REBOOT = b"\x03", b"\x09", b"\x12"
TERMINATOR = 0
# CG_MASK18 = 0x007BBB3F: bit 4*group + joint; groups thumb, index, middle, ring, pinky, carpus.
MASK18 = 0x007BBB3F
SENSOR_NAMES = (
    "thumb_mcp", "thumb_pip", "thumb_dip", "thumb_abduct",
    "index_mcp", "index_pip",
    "middle_mcp", "middle_pip", "middle_abduct",
    "ring_mcp", "ring_pip", "ring_abduct",
    "pinky_mcp", "pinky_pip", "pinky_abduct",
    "palm_arch", "wrist_pitch", "wrist_yaw",
)


# ---- calibration ------------------------------------------------------------------------------------
@dataclass
class Calibration:
    """angle (degrees) = (raw - offset) * gain, per sensor; by default the default rig's
    [glove_calibration] (counts, degrees per count) for every sensor."""

    offset: np.ndarray = field(default_factory=lambda: np.full(SENSORS, default_glove_calibration()[0]))
    gain: np.ndarray = field(default_factory=lambda: np.full(SENSORS, default_glove_calibration()[1]))

    def angles(self, raw: np.ndarray) -> np.ndarray:
        """uint8 [G,18] -> radians [G,18]."""
        return np.deg2rad((np.asarray(raw, dtype=np.float64) - self.offset) * self.gain)

    def raw(self, angles: np.ndarray) -> np.ndarray:
        """radians [G,18] -> the bytes a glove would send (clipped to 1..254)."""
        counts = np.rad2deg(np.asarray(angles, dtype=np.float64)) / self.gain + self.offset
        return np.clip(np.rint(counts), 1, 254).astype(np.uint8)

    def to_dict(self) -> dict:
        return {"offset": self.offset.tolist(), "gain": self.gain.tolist(), "unit": "degrees per count"}

    @classmethod
    def from_dict(cls, d: dict, source: object = "calibration") -> Calibration:
        out = []
        for key, default in zip(("offset", "gain"), default_glove_calibration(), strict=True):
            v = d.get(key, default)
            arr = np.asarray(v, dtype=np.float64) if isinstance(v, (int, float, list)) else None
            if arr is None or arr.ndim > 1 or (arr.ndim == 1 and arr.size != SENSORS) or not np.isfinite(arr).all():
                raise InputError(f"{key!r} must be a number or a list of {SENSORS} numbers", source, key)
            out.append(np.broadcast_to(arr, (SENSORS,)).astype(np.float64).copy())
        if np.any(out[1] == 0):
            raise InputError("a gain of 0 maps every reading to one angle", source, "gain")
        return cls(out[0], out[1])


def load_calibration(path: str | Path | None) -> Calibration:
    """Read a calibration JSON file {"offset": [18] | number, "gain": [18] | number (degrees/count)};
    None, or a key left out, gives the default rig's [glove_calibration]."""
    if path is None:
        return Calibration()
    path = Path(path)
    d = read_json(path)
    if not isinstance(d, dict):
        raise InputError("expected a JSON object with 'offset' and 'gain'", path)
    return Calibration.from_dict(d, path)


# ---- stream decoder --------------------------------------------------------------------------------
@dataclass
class GloveBatch:
    end: np.ndarray  # [R] absolute offset one past the record's terminator
    raw: np.ndarray  # [R, 18] uint8
    ok: np.ndarray  # [R] bool: False for records with an error tail
    errors: dict  # {"sample": n, "glove": n}


@dataclass
class GloveDecoder:
    """Incremental decoder: feed() bytes; pieces between 0x00 terminators of the shape head + 18 bytes
    (+ error pairs) are records; anything else is counted in `garbage` (bytes) and `bad` (pieces)."""

    sensors: int = SENSORS
    garbage: int = 0
    bad: int = 0
    records: int = 0
    _pending: bytearray = field(default_factory=bytearray)
    _at: int = 0

    def feed(self, data: bytes) -> GloveBatch:
        self._pending += data
        buf = np.frombuffer(bytes(self._pending), dtype=np.uint8)
        zeros = np.flatnonzero(buf == TERMINATOR)
        n = self.sensors
        if zeros.size == 0:
            return GloveBatch(np.zeros(0, np.int64), np.zeros((0, n), np.uint8), np.zeros(0, bool),
                              {"sample": 0, "glove": 0})
        starts = np.concatenate([[0], zeros[:-1] + 1])
        lengths = zeros - starts
        head = buf[starts]
        is_head = (head == ord("G")) | (head == ord("S"))
        good = is_head & (lengths == 1 + n)
        errs = {"sample": 0, "glove": 0}
        err_rec = np.zeros_like(good)
        for pairs in (1, 2):
            cand = is_head & (lengths == 1 + n + 2 * pairs)
            for p in range(pairs):
                e = buf[np.minimum(starts + 1 + n + 2 * p, buf.size - 1)]
                c = buf[np.minimum(starts + 2 + n + 2 * p, buf.size - 1)]
                cand &= (e == ord("e")) & ((c == ord("s")) | (c == ord("g")))
            err_rec |= cand
        for idx in np.flatnonzero(err_rec):
            tail = bytes(buf[starts[idx] + 1 + n : zeros[idx]])
            errs["sample"] += tail.count(b"es")
            errs["glove"] += tail.count(b"eg")
        keep = good | err_rec
        bad = ~keep & (lengths > 0)
        self.bad += int(bad.sum())
        self.garbage += int(lengths[~keep].sum())
        s = starts[keep]
        raw = buf[s[:, None] + 1 + np.arange(n)] if s.size else np.zeros((0, n), np.uint8)
        end = zeros[keep].astype(np.int64) + 1 + self._at
        used = int(zeros[-1]) + 1
        del self._pending[:used]
        self._at += used
        self.records += int(s.size)
        return GloveBatch(end, raw.astype(np.uint8), good[keep], errs)


def decode_stream(data: bytes) -> tuple[GloveBatch, GloveDecoder]:
    """Decode a whole glove stream; a trailing piece without its terminator counts as garbage."""
    dec = GloveDecoder()
    batch = dec.feed(data)
    dec.garbage += len(dec._pending)
    return batch, dec


# ---- driver ----------------------------------------------------------------------------------------
@dataclass
class GloveSettings:
    side: str
    sensors: int
    baud: int
    calibration: dict

    def to_dict(self) -> dict:
        return {"protocol": "cyberglove", **self.__dict__, "sensor_names": list(SENSOR_NAMES)}


class CyberGloveDriver:
    """Host side of a CyberGlove interface unit on a pyserial port."""

    def __init__(self, port, side: str = "right", calibration: Calibration | None = None,
                 timeout: float = 1.0, name: str | None = None) -> None:
        if side not in ("left", "right"):
            raise InputError(f"glove side {side!r}: left or right")
        self.port = port
        self.side = side
        self.calibration = calibration or Calibration()
        self.timeout = timeout
        self.name = name or getattr(port, "name", "glove")

    def send(self, data: bytes) -> None:
        self.port.write(data)
        self.port.flush()

    def read_reply(self, minimum: int, what: str) -> bytes:
        """Read until a 0x00 terminator at or after `minimum` bytes (or time out)."""
        out = bytearray()
        deadline = time.monotonic() + self.timeout
        while time.monotonic() < deadline:
            self.port.timeout = min(0.05, max(deadline - time.monotonic(), 0.001))
            out += self.port.read(max(1, minimum - len(out)))
            if len(out) >= minimum and out[-1] == TERMINATOR:
                return bytes(out)
        got = f"{len(out)} bytes" if out else "nothing"
        raise DeviceError(f"no reply to {what} within {self.timeout:g} s (got {got}): is the CyberGlove "
                          f"interface on, on this port and at {getattr(self.port, 'baudrate', '?')} baud?", self.name)

    def query(self, letter: bytes, nbytes: int) -> bytes:
        self.send(b"?" + letter)
        reply = self.read_reply(2 + nbytes + 1, f"query ?{letter.decode()}")
        if reply[:2] != b"?" + letter:
            raise DeviceError(f"query ?{letter.decode()} answered {reply[:8].hex(' ')}", self.name)
        return reply[2 : 2 + nbytes]

    def configure(self, baud: int = 115200) -> GloveSettings:
        self.send(ABORT)  # a stream left running from a previous session
        time.sleep(0.05)
        self.port.reset_input_buffer()
        status = self.query(b"G", 1)[0]
        if not status & 0x02:
            raise DeviceError("the interface unit reports no glove plugged in (?G status "
                              f"0x{status:02x})", self.name)
        if not status & 0x01:
            self.send(REINIT)
            self.read_reply(1, "re-initialize (^I)")
        n = self.query(b"N", 1)[0]
        if n != SENSORS:
            self.send(b"N" + bytes([SENSORS]))
            self.read_reply(3, "set number of values (N)")
        return GloveSettings(self.side, SENSORS, int(baud), self.calibration.to_dict())

    def start_stream(self) -> None:
        self.send(b"S")

    def stop_stream(self) -> None:
        self.send(ABORT)

    def poll(self) -> GloveBatch:
        """One 'G' record, decoded."""
        self.send(b"G")
        batch, dec = decode_stream(self.read_reply(2 + SENSORS, "G (one record)"))
        if batch.raw.shape[0] != 1:
            raise DeviceError("G reply is not one 18-sensor record", self.name)
        return batch

"""Ascension MotionStar over Ethernet (BIRDNET, TCP): the 16-byte header, the status/setup blocks,
DATA_PACKET_MULTI records, a resynchronising stream decoder and the host driver.

Packet = header `u16 sequence, u16 milliseconds, u8 time[4], u8 type, u8 xtype, u8 protocol (3),
u8 error_code, u16 error_code_extension, u16 number_bytes` (big-endian), then number_bytes of data
(device-protocols.md section 2). Data records are `u8 address, u8 data_info, words (int16 BE)`.

Conventions this module fixes where the sources disagree: data_info is written like the status
`dataFormat` byte (high nibble = number of words, low nibble = format code; packet-birdnet.c); the
decoder also accepts the swapped order VRJ reads, which no format can be confused with. `time` is
the device's seconds (u32 BE) and `milliseconds` the fraction. Positions are pos_scale x int16 / 32767,
angles 180 x int16 / 32767 degrees, matrix and quaternion int16 / 32768.
"""

from __future__ import annotations

import struct
import time
from dataclasses import dataclass, field

import numpy as np

from impress.capture.flock import DeviceError
from impress.capture.frames import frames_from_slots
from impress.capture.records import (
    BY_CODE,
    FORMATS,
    INCH,
    Decoded,
    RecordFormat,
    fractions_to_pose,
    requested_format,
)
from impress.errors import InputError

HEADER = struct.Struct(">HH4sBBBBHH")
PROTOCOL = 3
MSG_WAKE_UP, RSP_WAKE_UP = 10, 20
MSG_SHUT_DOWN, RSP_SHUT_DOWN = 11, 21
MSG_GET_STATUS, RSP_GET_STATUS = 101, 201
MSG_SEND_SETUP, RSP_SEND_SETUP = 102, 202
MSG_SINGLE_SHOT = 103
MSG_RUN_CONTINUOUS, RSP_RUN_CONTINUOUS = 104, 204
MSG_STOP_DATA, RSP_STOP_DATA = 105, 205
DATA_PACKET_MULTI = 210
RSP_ILLEGAL, RSP_UNKNOWN = 40, 50
MSG_SYNC_SEQUENCE, RSP_SYNC_SEQUENCE = 30, 31
TYPES = {10, 20, 11, 21, 101, 201, 102, 202, 103, 104, 204, 105, 205, 210, 40, 50, 30, 31}
MAX_DATA = 8192
SYSTEM = struct.Struct(">BBBBB6sBBB2s")  # all, error, flock, server, transmitter, rate, chassis, devices, first, rev
# status, id, rev, error, setup, dataFormat, reportRate, scaling, hemisphere, address, transmitter, spare1, spare2
BIRD = struct.Struct(">BBHBBBB2sBBBBH")
assert SYSTEM.size == 16 and BIRD.size == 16
SENSOR_PRESENT, BIRD_RUNNING = 0x04, 0x40


@dataclass
class Packet:
    sequence: int
    milliseconds: int
    seconds: int
    type: int
    xtype: int = 0
    error: int = 0
    error_ext: int = 0
    data: bytes = b""

    def pack(self) -> bytes:
        t = (self.seconds & 0xFFFFFFFF).to_bytes(4, "big")
        return HEADER.pack(self.sequence & 0xFFFF, self.milliseconds & 0xFFFF, t, self.type, self.xtype, PROTOCOL,
                           self.error, self.error_ext, len(self.data)) + self.data


def message(kind: int, data: bytes = b"", sequence: int = 0, xtype: int = 0) -> bytes:
    return Packet(sequence, 0, 0, kind, xtype, data=data).pack()


def data_info(fmt: RecordFormat) -> int:
    """The dataFormat / data_info byte: words << 4 | code (0xC5 for POSITION/MATRIX)."""
    return (fmt.words << 4) | fmt.code


def parse_data_info(byte: int) -> RecordFormat | None:
    """Either nibble order (see the module docstring); None when neither names a known format."""
    for words, code in ((byte >> 4, byte & 0x0F), (byte & 0x0F, byte >> 4)):
        fmt = BY_CODE.get(code)
        if fmt is not None and fmt.words == words:
            return fmt
    return None


# ---- status blocks -----------------------------------------------------------------------------------
@dataclass
class SystemStatus:
    all: int = 0
    error: int = 0
    flock_number: int = 0
    server_number: int = 1
    transmitter_number: int = 0
    rate: float = 100.0
    chassis_number: int = 0
    chassis_devices: int = 0
    first_address: int = 1
    revision: bytes = b"\x03\x00"

    def pack(self) -> bytes:
        return SYSTEM.pack(self.all, self.error, self.flock_number, self.server_number, self.transmitter_number,
                           f"{self.rate * 1000:06.0f}".encode()[:6], self.chassis_number, self.chassis_devices,
                           self.first_address, self.revision)

    @classmethod
    def unpack(cls, data: bytes) -> SystemStatus:
        v = SYSTEM.unpack_from(data)
        try:
            rate = float(v[5].decode("ascii")) / 1000.0
        except (UnicodeDecodeError, ValueError):
            rate = float("nan")
        return cls(v[0], v[1], v[2], v[3], v[4], rate, v[6], v[7], v[8], v[9])


@dataclass
class BirdStatus:
    status: int = 0
    id: int = 0
    revision: int = 0
    error: int = 0
    setup: int = 0
    data_format: int = 0
    report_rate: int = 1
    scaling: bytes = b"\x00\x90"  # inches (high nibble 0), full scale 144
    hemisphere: int = 0
    address: int = 1
    transmitter_type: int = 0
    spare1: int = 0
    spare2: int = 0

    def pack(self) -> bytes:
        return BIRD.pack(self.status, self.id, self.revision, self.error, self.setup, self.data_format,
                         self.report_rate, self.scaling, self.hemisphere, self.address, self.transmitter_type,
                         self.spare1, self.spare2)

    @classmethod
    def unpack(cls, data: bytes, offset: int = 0) -> BirdStatus:
        return cls(*BIRD.unpack_from(data, offset))

    @property
    def full_scale_in(self) -> float:
        """Position full scale in inches: the low 12 bits of scaling (the high nibble is the unit, 0 =
        inches, the only unit the sources show)."""
        return float(((self.scaling[0] & 0x0F) << 8) | self.scaling[1])


def status_block(system: SystemStatus, birds: list[BirdStatus]) -> bytes:
    return system.pack() + b"".join(b.pack() for b in birds)


def parse_status_block(data: bytes) -> tuple[SystemStatus, list[BirdStatus]]:
    if len(data) < SYSTEM.size or (len(data) - SYSTEM.size) % BIRD.size:
        raise ValueError(f"status block of {len(data)} bytes is not 16 + 16 x birds")
    system = SystemStatus.unpack(data)
    count = (len(data) - SYSTEM.size) // BIRD.size
    birds = [BirdStatus.unpack(data, SYSTEM.size + i * BIRD.size) for i in range(count)]
    return system, birds


# ---- data records ------------------------------------------------------------------------------------
def encode_records(frac: np.ndarray, fmt: RecordFormat, addresses: np.ndarray) -> np.ndarray:
    """[N, words] fractions -> [N, 2 + 2 words] record bytes (positions and angles x 32767, the rest x 32768)."""
    frac = np.asarray(frac, dtype=np.float64)
    mult = np.full(fmt.words, 32768.0)
    if fmt.has_position:
        mult[:3] = 32767.0
    if fmt.orientation == "angles":
        mult[-3:] = 32767.0
    w = np.clip(np.rint(frac * mult), -32768, 32767).astype(">i2")
    out = np.empty((frac.shape[0], 2 + 2 * fmt.words), dtype=np.uint8)
    out[:, 0] = addresses
    out[:, 1] = data_info(fmt)
    out[:, 2:] = w.view(np.uint8).reshape(frac.shape[0], -1)
    return out


def words_to_fractions(words: np.ndarray, fmt: RecordFormat) -> np.ndarray:
    div = np.full(fmt.words, 32768.0)
    if fmt.has_position:
        div[:3] = 32767.0
    if fmt.orientation == "angles":
        div[-3:] = 32767.0
    return words.astype(np.float64) / div


@dataclass
class DataBatch:
    """Records from DATA_PACKET_MULTI packets: slot = frame * sensors + (address - 1), frame counted
    from the packet sequence numbers (16-bit, unwrapped)."""

    end: np.ndarray
    slot: np.ndarray
    fmt_code: np.ndarray
    words: np.ndarray  # [R, max words] int16 (format POSITION/MATRIX has 12)
    device_time: np.ndarray


@dataclass
class BirdnetDecoder:
    """Incremental decoder of a BIRDNET byte stream: packets by header, resynchronising on garbage."""

    sensors: int
    records: int = 0
    garbage: int = 0
    bad: int = 0  # packets or records that did not parse
    dropped: int = 0
    replies: list = field(default_factory=list)
    _pending: bytearray = field(default_factory=bytearray)
    _at: int = 0
    _seq0: int | None = None
    _last_seq: int = 0
    _frame: int = -1

    def feed(self, data: bytes) -> DataBatch:
        self._pending += data
        buf = self._pending
        pos, n = 0, len(buf)
        pk_start, pk_len, pk_frame, pk_time, pk_end = [], [], [], [], []
        while n - pos >= HEADER.size:  # headers one by one (cheap); records below, vectorised
            seq, ms, tt, kind, _x, proto, _e, _ee, nbytes = HEADER.unpack_from(buf, pos)
            if proto != PROTOCOL or kind not in TYPES or nbytes > MAX_DATA or ms > 999:
                pos += 1
                self.garbage += 1
                continue
            if n - pos < HEADER.size + nbytes:
                break
            start = pos + HEADER.size
            pos = start + nbytes
            if kind != DATA_PACKET_MULTI:
                self.replies.append(kind)
                continue
            if self._seq0 is None:
                self._seq0, self._last_seq, self._frame = seq, seq, 0
            else:
                step = (seq - self._last_seq) & 0xFFFF
                if step == 0 or step > 0x8000:
                    self.bad += 1
                    continue
                self._frame += step
                self._last_seq = seq
                self.dropped += (step - 1) * self.sensors  # whole packets lost
            pk_start.append(start)
            pk_len.append(nbytes)
            pk_frame.append(self._frame)
            pk_time.append(int.from_bytes(tt, "big") + ms / 1000.0)
            pk_end.append(self._at + pos)
        arr = np.frombuffer(bytes(buf[:pos]), dtype=np.uint8)
        del self._pending[:pos]
        self._at += pos
        parts = self._vectorised(arr, pk_start, pk_len, pk_frame, pk_time, pk_end)
        if not parts:
            return DataBatch(np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0, np.int64),
                             np.zeros((0, 12), np.int16), np.zeros(0))
        order = np.argsort(np.concatenate([p[0] for p in parts]), kind="stable")
        cols = [np.concatenate([p[i] for p in parts])[order] for i in range(1, 6)]
        return DataBatch(cols[0], cols[1], cols[2], cols[3], cols[4])

    def _vectorised(self, arr, pk_start, pk_len, pk_frame, pk_time, pk_end) -> list[tuple]:
        """Packets of one size whose records all share the first record's format are decoded as one
        [K, records, bytes] array; any other packet goes record by record. Returns parts of
        (sort key, end, slot, format code, words, time, unused)."""
        parts = []
        if not pk_start:
            return parts
        starts, lens = np.asarray(pk_start), np.asarray(pk_len)
        frames, tms, ends = np.asarray(pk_frame), np.asarray(pk_time), np.asarray(pk_end)
        slow = np.ones(len(starts), bool)
        for size in np.unique(lens):
            idx = np.flatnonzero(lens == size)
            fmt = parse_data_info(int(arr[starts[idx[0]] + 1])) if size >= 2 else None
            if fmt is None or size % (2 + 2 * fmt.words):
                continue
            rl = 2 + 2 * fmt.words
            k, r = len(idx), size // rl
            block = arr[starts[idx][:, None] + np.arange(size)].reshape(k, r, rl)
            addr = block[:, :, 0] & 0x7F
            fine = np.all(block[:, :, 1] == data_info(fmt), axis=1) & np.all((addr >= 1) & (addr <= self.sensors), 1)
            if not fine.any():
                continue
            good = idx[fine]
            slow[good] = False
            b = block[fine]
            words = np.zeros((len(good), r, 12), np.int16)
            words[:, :, : fmt.words] = b[:, :, 2:].copy().view(">i2").astype(np.int16)
            key = (good[:, None] * 4096 + np.arange(r)).ravel()
            slot = (frames[good][:, None] * self.sensors + addr[fine].astype(np.int64) - 1).ravel()
            m = len(key)
            parts.append((key, np.repeat(ends[good], r), slot, np.full(m, fmt.code), words.reshape(m, 12),
                          np.repeat(tms[good], r), None))
            self.records += m
            self.dropped += int(np.sum(self.sensors - r))
        for i in np.flatnonzero(slow):
            e, sl, cd, wd, tm = [], [], [], [], []
            body = arr[starts[i] : starts[i] + lens[i]].tobytes()
            got = self._records(body, int(frames[i]), float(tms[i]), int(ends[i]), e, sl, cd, wd, tm)
            self.dropped += self.sensors - got
            if got:
                parts.append((i * 4096 + np.arange(got), np.asarray(e, np.int64), np.asarray(sl, np.int64),
                              np.asarray(cd, np.int64), np.stack(wd), np.asarray(tm), None))
        return parts

    def _records(self, body: bytes, frame: int, t: float, end: int, ends, slots, codes, words, times) -> int:
        pos, got = 0, 0
        while pos + 2 <= len(body):
            addr, info = body[pos] & 0x7F, body[pos + 1]
            fmt = parse_data_info(info)
            if fmt is None or pos + 2 + 2 * fmt.words > len(body) or not 1 <= addr <= self.sensors:
                self.bad += 1
                return got
            w = np.zeros(12, np.int16)
            w[: fmt.words] = np.frombuffer(body, ">i2", fmt.words, pos + 2)
            pos += 2 + 2 * fmt.words
            ends.append(end)
            slots.append(frame * self.sensors + addr - 1)
            codes.append(fmt.code)
            words.append(w)
            times.append(t)
            got += 1
            self.records += 1
        return got


def decode_pose(batch: DataBatch, fmt: RecordFormat, pos_scale_in: float) -> tuple[Decoded, np.ndarray]:
    """Records in `fmt` -> Decoded; records in any other format are marked not ok."""
    same = batch.fmt_code == fmt.code
    dec = fractions_to_pose(fmt, words_to_fractions(batch.words[:, : fmt.words], fmt), pos_scale_in * INCH)
    dec.ok &= same
    return dec, same


# ---- driver -----------------------------------------------------------------------------------------
@dataclass
class BirdnetSettings:
    sensors: int
    format: str
    pos_scale_in: float
    measurement_rate: float
    report_every: int = 1

    @property
    def fps(self) -> float:
        return self.measurement_rate / self.report_every

    def to_dict(self) -> dict:
        return {"protocol": "birdnet", **self.__dict__, "fps": self.fps, "group": True}


class BirdnetDriver:
    """Host side of a MotionStar server reached over TCP (socket://host:6000 through pyserial)."""

    def __init__(self, port, sensors: int = 16, fmt: str = "POSITION/MATRIX", rate: float | None = None,
                 timeout: float = 2.0, name: str | None = None) -> None:
        self.port = port
        self.sensors = sensors
        self.fmt = requested_format(fmt)
        self.rate = rate
        self.timeout = timeout
        self.name = name or "birdnet"
        self.seq = 0

    def request(self, kind: int, data: bytes = b"", expect: int | None = None) -> Packet:
        self.seq += 1
        self.port.write(message(kind, data, self.seq))
        self.port.flush()
        deadline = time.monotonic() + self.timeout
        while True:
            pkt = self._read_packet(deadline, kind)
            if pkt.type == DATA_PACKET_MULTI:
                continue  # stream still draining
            if pkt.type in (RSP_ILLEGAL, RSP_UNKNOWN):
                why = "illegal" if pkt.type == RSP_ILLEGAL else "unknown"
                raise DeviceError(f"MotionStar refused message {kind} ({why}, error {pkt.error})", self.name)
            if expect is None or pkt.type == expect:
                return pkt

    def _read_exact(self, n: int, deadline: float, kind: int) -> bytes:
        out = bytearray()
        while len(out) < n:
            left = deadline - time.monotonic()
            if left <= 0:
                raise DeviceError(f"no reply to BIRDNET message {kind} within {self.timeout:g} s "
                                  f"(got {len(out)} bytes): is the MotionStar server up at this address?", self.name)
            self.port.timeout = min(left, 0.1)
            out += self.port.read(n - len(out))
        return bytes(out)

    def _read_packet(self, deadline: float, kind: int) -> Packet:
        head = self._read_exact(HEADER.size, deadline, kind)
        seq, ms, tt, t, x, proto, e, ee, nbytes = HEADER.unpack(head)
        if proto != PROTOCOL or nbytes > MAX_DATA:
            raise DeviceError(f"reply is not a BIRDNET packet (protocol {proto}, {nbytes} bytes)", self.name)
        data = self._read_exact(nbytes, deadline, kind)
        return Packet(seq, ms, int.from_bytes(tt, "big"), t, x, e, ee, data)

    def configure(self) -> BirdnetSettings:
        self.request(MSG_WAKE_UP, expect=RSP_WAKE_UP)
        status = self.request(MSG_GET_STATUS, expect=RSP_GET_STATUS)
        try:
            system, birds = parse_status_block(status.data)
        except ValueError as exc:
            raise DeviceError(f"status reply: {exc}", self.name) from None
        if len(birds) < self.sensors:
            raise DeviceError(f"the MotionStar reports {len(birds)} birds, --sensors asks {self.sensors}", self.name)
        missing = [b.address for b in birds[: self.sensors] if not b.status & SENSOR_PRESENT]
        if missing:
            raise DeviceError(f"bird(s) {', '.join(map(str, missing))} have no sensor attached", self.name)
        if self.rate is not None:
            if not 20.0 <= self.rate <= 144.0:
                raise InputError(f"--rate {self.rate}: a MotionStar runs at 20..144 Hz")
            system.rate = float(self.rate)
        for i, b in enumerate(birds):
            b.data_format = data_info(self.fmt) if i < self.sensors else 0
            b.report_rate = 1
        reply = self.request(MSG_SEND_SETUP, status_block(system, birds), expect=RSP_SEND_SETUP)
        system, birds = parse_status_block(reply.data)
        bad = [b.address for b in birds[: self.sensors] if b.data_format != data_info(self.fmt)]
        if bad:
            raise DeviceError(f"bird(s) {', '.join(map(str, bad))} did not take format {self.fmt.name}", self.name)
        return BirdnetSettings(self.sensors, self.fmt.name, birds[0].full_scale_in, round(system.rate, 4))

    def start_stream(self) -> None:
        self.seq += 1
        self.port.write(message(MSG_RUN_CONTINUOUS, sequence=self.seq))
        self.port.flush()

    def request_one(self) -> None:
        """MSG_SINGLE_SHOT: one DATA_PACKET_MULTI, not waited for (the recorder's point mode)."""
        self.seq += 1
        self.port.write(message(MSG_SINGLE_SHOT, sequence=self.seq))
        self.port.flush()

    def stop_stream(self) -> None:
        self.seq += 1
        self.port.write(message(MSG_STOP_DATA, sequence=self.seq))
        self.port.flush()

    def shut_down(self) -> None:
        self.request(MSG_SHUT_DOWN, expect=RSP_SHUT_DOWN)


def decode_journal_stream(stream, meta: dict) -> dict:
    """A body journal's stream -> the take's body arrays (see recorder.frames_from_slots)."""
    n = int(meta["sensors"])
    dec = BirdnetDecoder(n)
    batch = dec.feed(stream.data)
    fmt = FORMATS[meta["format"]]
    pose, _ = decode_pose(batch, fmt, float(meta["pos_scale_in"]))
    out = frames_from_slots(batch.slot, n, stream.time_of(batch.end), float(meta["fps"]), pose.ok,
                            pose.position if pose.position is not None else np.zeros((len(batch.slot), 3)),
                            pose.rotation)
    out["garbage"] = dec.garbage + len(dec._pending)
    out["bad"] += dec.bad
    return out

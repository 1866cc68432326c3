"""Ascension Flock of Birds over RS-232: the 14-bit word codec, a resynchronising stream decoder and the
host driver (configure, examine values, stream or poll).

Wire format (device-protocols.md 1.3): a record is a run of 16-bit words, each sent as two bytes LSB
first with 7 data bits per byte; bit 7 is set only on the first byte of a record (the phasing bit). In
group mode each record is followed by one address byte (the bird's FBB address, 1..30). The decoder
splits the byte stream at phasing bits, keeps only pieces of exactly the record length (whose address
byte, in group mode, names a configured bird), and counts the rest as dropped. Everything is numpy:
a second of the largest stream decodes in well under a millisecond.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from impress.capture.records import (
    FORMATS,
    INCH,
    Decoded,
    RecordFormat,
    fractions_to_pose,
    requested_format,
)
from impress.errors import InputError

# Command bytes (device-protocols.md 1.2)
STREAM, STREAM_STOP, POINT, RUN, SLEEP = b"@", b"?", b"B", b"F", b"G"
HEMISPHERE, EXAMINE, CHANGE = b"L", b"O", b"P"
REPORT_RATE = {1: b"Q", 2: b"R", 8: b"S", 32: b"T"}  # every n-th measurement
HEMISPHERES = {
    "forward": b"\x00\x00", "aft": b"\x00\x01", "lower": b"\x0c\x00",
    "upper": b"\x0c\x01", "right": b"\x06\x00", "left": b"\x06\x01",
}
# EXAMINE/CHANGE parameter numbers
P_STATUS, P_REVISION, P_CRYSTAL, P_POS_SCALE, P_RATE_COUNT = 0, 1, 2, 3, 6
P_ERROR, P_MODEL, P_EXP_ERROR, P_GROUP, P_SYSTEM_STATUS, P_AUTOCONFIG = 10, 15, 16, 35, 36, 50
MAX_BIRDS = 30
ERROR_TEXT = {
    0: "no error", 1: "system RAM test", 2: "non-volatile storage write", 3: "system EEPROM config corrupt",
    4: "transmitter EEPROM corrupt", 5: "receiver EEPROM corrupt", 6: "invalid RS232 command",
    7: "not an FBB master", 8: "no 6DFOBs active", 9: "6DFOB not initialized", 10: "FBB receive error (intra bird bus)",
    11: "RS232 overrun/framing", 12: "FBB receive error (host bus)", 13: "no FBB command response",
    14: "invalid FBB host command", 15: "FBB run time error", 16: "invalid CPU speed", 17: "slave no data",
    18: "illegal baud rate", 19: "slave acknowledge", 28: "CRT synchronization", 29: "transmitter not active",
    30: "ERC extended range transmitter not attached", 31: "CPU time overflow", 32: "receiver saturated",
    33: "slave configuration", 34: "ERC watchdog", 35: "ERC overtemp",
}


# ---- the 14-bit word codec -----------------------------------------------------------------------
def encode_words(frac: np.ndarray) -> np.ndarray:
    """[N, W] fractions of full scale -> [N, 2W] bytes with the phasing bit on each record's first byte.

    w = clamp(round(v * 32768)); the 14-bit word is w >> 2, sent LSB (7 bits) then MSB (7 bits)."""
    frac = np.asarray(frac, dtype=np.float64)
    w = np.clip(np.rint(frac * 32768.0), -32768, 32767).astype(np.int32)
    u = (w >> 2) & 0x3FFF
    out = np.empty(frac.shape[:-1] + (2 * frac.shape[-1],), dtype=np.uint8)
    out[..., 0::2] = u & 0x7F
    out[..., 1::2] = (u >> 7) & 0x7F
    out[..., 0] |= 0x80
    return out


def decode_words(rec: np.ndarray) -> np.ndarray:
    """[N, 2W] record bytes -> [N, W] int16: the 14-bit word left-justified, as VRJ's rawToFloat does."""
    rec = np.asarray(rec, dtype=np.uint16)
    raw = ((rec[..., 1::2] & 0x7F) << 9) | ((rec[..., 0::2] & 0x7F) << 2)
    return raw.astype(np.uint16).view(np.int16)


def prefix(address: int) -> bytes:
    """RS232-TO-FBB prefix for a bird: 0xF0 + a (1..15), expanded 0xE0 + (a - 16) (16..30)."""
    if not 1 <= address <= MAX_BIRDS:
        raise ValueError(f"FBB address {address} out of 1..{MAX_BIRDS}")
    return bytes([0xF0 + address if address < 16 else 0xE0 + address - 16])


def rate_from_count(count: int, crystal_mhz: int) -> float:
    """Measurement rate in Hz from EXAMINE 6 (count) and EXAMINE 2 (crystal MHz), VRPN's formula."""
    return 1000.0 / (4.0 * (count * (8.0 / crystal_mhz) / 1000.0) + 0.3)


def count_for_rate(rate_hz: float, crystal_mhz: int) -> int:
    """The inverse of rate_from_count, rounded: what a unit stores for a measurement rate."""
    return int(round(((1000.0 / rate_hz) - 0.3) / 4.0 * 1000.0 / (8.0 / crystal_mhz)))


def baud_check(sensors: int, fmt: RecordFormat, rate_hz: float, baud: int, report_every: int = 1,
               group: bool = True) -> str | None:
    """None when the stream fits the line (10 bits a byte), else a warning that says which report rate
    would fit (or that none does)."""
    rec = fmt.flock_bytes + (1 if group else 0)
    need = sensors * rec * 10 * rate_hz / report_every
    if need <= baud:
        return None
    fits = [n for n in sorted(REPORT_RATE) if n >= report_every and sensors * rec * 10 * rate_hz / n <= baud]
    what = f"{fmt.name}{' + address' if group else ''}"
    head = (f"{sensors} sensors x {rec} B ({what}) at {rate_hz / report_every:.4g} Hz "
            f"need {need:.0f} bit/s, more than {baud} baud")
    if fits:
        n = fits[0]
        return (f"{head}: report every {n}{'nd' if n == 2 else 'th'} measurement "
                f"({REPORT_RATE[n].decode()}, {rate_hz / n:.4g} Hz) would fit (a pty or socket has no baud limit)")
    return (f"{head}: no report rate fits; use fewer sensors, a faster line or BIRDNET "
            "(a pty or socket has no baud limit)")


# ---- the stream decoder ----------------------------------------------------------------------------
@dataclass
class RecordBatch:
    """Records found in a byte stream: absolute end offset (bytes), slot (running record number
    across group cycles: frame = slot // sensors, sensor = slot % sensors) and their words."""

    end: np.ndarray  # [R] int64 offset one past the record's last byte
    slot: np.ndarray  # [R] int64
    words: np.ndarray  # [R, W] int16

    @classmethod
    def empty(cls, words: int) -> RecordBatch:
        return cls(np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, words), np.int16))


@dataclass
class FlockDecoder:
    """Incremental, resynchronising decoder of a Flock record stream (one format for every bird).

    feed() bytes as they arrive; records are released once the next phasing bit confirms their end
    (finish() releases the last). Counters: `garbage` bytes discarded, `records` kept."""

    fmt: RecordFormat
    sensors: int
    group: bool = True
    records: int = 0
    garbage: int = 0
    _pending: bytearray = field(default_factory=bytearray)
    _pending_at: int = 0  # absolute offset of _pending[0]
    _last_start: int = -1  # absolute start of the last kept record
    _last_slot: int = -1
    _last_addr: int = 0
    _last_len: tuple[int, int] = (0, 0)  # lengths of the last two pieces scanned
    _last_byte: int = 0  # first byte of the last piece scanned

    @property
    def length(self) -> int:
        return self.fmt.flock_bytes + (1 if self.group else 0)

    def feed(self, data: bytes) -> RecordBatch:
        self._pending += data
        return self._scan(final=False)

    def finish(self) -> RecordBatch:
        return self._scan(final=True)

    def _steps(self, start: np.ndarray, addr: np.ndarray, prev_start: np.ndarray, prev_addr: np.ndarray
               ) -> np.ndarray:
        """Group mode: slots from one kept record to the next, from their address bytes (the step modulo
        the flock size) and their byte distance (how many whole cycles lie between)."""
        n, L = self.sensors, self.length
        da = (addr - prev_addr) % n
        k = np.rint((np.maximum(start - prev_start, L) / L - da) / n).astype(np.int64)
        return da + n * np.maximum(k, np.where(da == 0, 1, 0))

    def _forged(self, start: np.ndarray, addr: np.ndarray) -> np.ndarray:
        """Group mode: records forged by a garbage byte with bit 7 set just before a record's address
        byte (the record's head and the garbage byte before it pass for a record of another bird). The
        byte distances into and out of such a record both disagree with its address by whole records,
        while the step from the record before it to the one after it agrees: dropped, or every slot
        after it would be off by a cycle. (A record still to come decides the last one: it is kept.)"""
        L = self.length
        start, addr = start.astype(np.int64), addr.astype(np.int64)
        prev_start = np.concatenate([[self._last_start], start[:-1]])
        prev_addr = np.concatenate([[self._last_addr], addr[:-1]])
        off = np.abs((start - prev_start) / L - self._steps(start, addr, prev_start, prev_addr))
        around = np.abs((start[1:] - prev_start[:-1]) / L
                        - self._steps(start[1:], addr[1:], prev_start[:-1], prev_addr[:-1]))
        out = np.zeros(start.size, bool)
        out[:-1] = (off[:-1] >= 0.5) & (off[1:] >= 0.5) & (around < 0.5)
        if self._last_start < 0 and out.size:
            out[0] = False  # no record before the first one to judge it by
        return out

    def _scan(self, final: bool) -> RecordBatch:
        buf = np.frombuffer(bytes(self._pending), dtype=np.uint8)
        n, L = self.sensors, self.length
        starts = np.flatnonzero(buf & 0x80)
        if starts.size == 0:
            if final:
                self.garbage += buf.size
                self._pending_at += buf.size
                self._pending.clear()
            return RecordBatch.empty(self.fmt.words)
        ends = np.append(starts[1:], buf.size)
        keep_to = buf.size if final else int(starts[-1])
        if not final:
            starts, ends = starts[:-1], ends[:-1]
        lengths = ends - starts
        self.garbage += int(np.flatnonzero(buf & 0x80)[0])  # bytes before the first phasing bit
        good = lengths == L
        if self.group:
            last = buf[np.minimum(starts + L - 1, buf.size - 1)]
            addr_ok = (last >= 1) & (last <= n)
            # A lost or cleared phasing bit merges a record with the next one(s): recover the first when
            # its address byte and the piece's last byte are valid addresses the right distance apart.
            tail = buf[np.maximum(ends - 1, 0)].astype(np.int64)
            follow = np.rint((lengths - L) / L).astype(np.int64)
            merged = (lengths >= 2 * L - 1) & addr_ok & (tail >= 1) & (tail <= n)
            merged &= (tail - last.astype(np.int64)) % n == follow % n
            good = (good & addr_ok) | merged
        # A garbage byte with bit 7 set right after a record's first byte splits it into a 1-byte piece and
        # a piece of the right length that starts with the garbage: a forged record. Keep no record that
        # follows a 1-byte piece, unless the two pieces before it make one record whose address byte got
        # bit 7 set (L-1 bytes, then the address). At worst an intact record after a lone garbage byte
        # is dropped too.
        prev_len = np.concatenate([[self._last_len[1]], lengths[:-1]])
        prev2_len = np.concatenate([self._last_len, lengths[:-2]])[: lengths.size]
        exempt = prev2_len == L - 1
        if self.group:  # ... and the lone byte, less bit 7, is the address of the bird before
            lone = np.concatenate([[self._last_byte], buf[starts[:-1]]]).astype(np.int64) & 0x7F
            exempt &= lone == (buf[np.minimum(starts + L - 1, buf.size - 1)].astype(np.int64) - 2) % n + 1
        good &= (prev_len != 1) | exempt
        if lengths.size:
            self._last_len = (self._last_len + tuple(int(x) for x in lengths[-2:]))[-2:]
            self._last_byte = int(buf[starts[-1]])
        if self.group and good.any():  # ... nor one forged from a record's head and a garbage address
            good[good] = ~self._forged(starts[good] + self._pending_at, buf[starts[good] + L - 1])
        # discarded pieces, and the bytes of recovered merged pieces beyond their first record
        self.garbage += int(lengths[~good].sum()) + int((lengths[good] - L).sum())
        s = starts[good]
        rec = buf[s[:, None] + np.arange(L - (1 if self.group else 0))]
        words = decode_words(rec)
        abs_start = s.astype(np.int64) + self._pending_at
        if self.group:
            addr = buf[s + L - 1].astype(np.int64)
            prev_addr = np.concatenate([[self._last_addr], addr[:-1]])
            prev_start = np.concatenate([[self._last_start], abs_start[:-1]])
            dslot = self._steps(abs_start, addr, prev_start, prev_addr)
            if self._last_start < 0 and dslot.size:
                dslot[0] = addr[0] - 1 - self._last_slot  # first record: slot = address - 1
        else:
            prev_start = np.concatenate([[self._last_start], abs_start[:-1]])
            dslot = np.maximum(np.rint((abs_start - prev_start) / L).astype(np.int64), 1)
            if self._last_start < 0 and dslot.size:
                dslot[0] = 1
        slot = self._last_slot + np.cumsum(dslot)
        if s.size:
            self._last_start, self._last_slot = int(abs_start[-1]), int(slot[-1])
            if self.group:
                self._last_addr = int(addr[-1])
        del self._pending[:keep_to]
        self._pending_at += keep_to
        self.records += int(s.size)
        return RecordBatch(abs_start + L, slot, words)


def decode_stream(data: bytes, fmt: RecordFormat, sensors: int, group: bool = True) -> tuple[RecordBatch, int]:
    """Decode a whole byte stream at once -> (records, garbage bytes)."""
    dec = FlockDecoder(fmt, sensors, group)
    a = dec.feed(data)
    b = dec.finish()
    return RecordBatch(np.concatenate([a.end, b.end]), np.concatenate([a.slot, b.slot]),
                       np.concatenate([a.words, b.words])), dec.garbage


# ---- the host driver --------------------------------------------------------------------------------
class DeviceError(InputError):
    """A device that does not answer, answers wrongly or reports an error (exit status 2 in the CLI)."""


@dataclass
class FlockSettings:
    """What the driver configured and read back; goes into the journal meta and take.json."""

    sensors: int
    format: str
    group: bool
    hemisphere: str
    report_every: int
    pos_scale_in: float
    measurement_rate: float
    crystal_mhz: int
    baud: int

    @property
    def fps(self) -> float:
        """The nominal report rate (to 0.01 Hz; the unit's count gives e.g. 100.0016 Hz, kept in
        measurement_rate, and the take's times follow the real clock)."""
        return round(self.measurement_rate / self.report_every, 2)

    def to_dict(self) -> dict:
        return {"protocol": "flock", **self.__dict__, "fps": self.fps}

    @classmethod
    def from_dict(cls, d: dict) -> FlockSettings:
        return cls(**{k: d[k] for k in cls.__dataclass_fields__})


class FlockDriver:
    """Host side of a Flock of Birds on a pyserial port (any URL pyserial opens).

    configure() puts the flock in group mode with one output format and hemisphere per bird, asks the
    position scale (O 3) and the measurement rate (O 2, O 6) and checks the flock status (O 36)."""

    def __init__(self, port, sensors: int = 16, fmt: str = "POSITION/MATRIX", hemisphere: str = "forward",
                 report_every: int = 1, pos_scale_in: float | None = None, settle_s: float = 0.6,
                 timeout: float = 1.0, name: str | None = None) -> None:
        if not 1 <= sensors <= MAX_BIRDS:
            raise InputError(f"--sensors {sensors}: a flock has 1..{MAX_BIRDS} birds")
        if hemisphere not in HEMISPHERES:
            raise InputError(f"hemisphere {hemisphere!r}: choose from {', '.join(HEMISPHERES)}")
        if report_every not in REPORT_RATE:
            raise InputError(f"report rate every {report_every}: choose from 1, 2, 8, 32")
        self.port = port
        self.sensors = sensors
        self.fmt = requested_format(fmt)
        self.hemisphere = hemisphere
        self.report_every = report_every
        self.pos_scale_override = pos_scale_in
        self.settle_s = settle_s
        self.timeout = timeout
        self.name = name or getattr(port, "name", None) or getattr(port, "port", "port")
        self.group = sensors > 1

    # -- low level
    def send(self, data: bytes) -> None:
        self.port.write(data)
        self.port.flush()

    def read_exact(self, n: int, what: str) -> bytes:
        deadline = time.monotonic() + self.timeout
        out = bytearray()
        while len(out) < n:
            left = deadline - time.monotonic()
            if left <= 0:
                break
            self.port.timeout = min(left, 0.1)
            out += self.port.read(n - len(out))
        if len(out) < n:
            got = f"{len(out)} of {n} bytes" if out else "nothing"
            raise DeviceError(f"no reply to {what} within {self.timeout:g} s (got {got}): is the Flock powered, "
                              f"on this port and at {getattr(self.port, 'baudrate', '?')} baud?", self.name)
        return bytes(out)

    def drain(self, quiet_s: float = 0.05, limit_s: float = 1.0) -> int:
        """Discard input until the line is quiet for quiet_s (a stream still flowing, stale replies);
        DeviceError if it never is."""
        n = 0
        end = time.monotonic() + limit_s
        self.port.timeout = quiet_s
        while True:
            chunk = self.port.read(4096)
            if not chunk:
                return n
            n += len(chunk)
            if time.monotonic() >= end:
                raise DeviceError(f"the line keeps sending ({n} bytes in {limit_s:g} s) after POINT (B), which stops "
                                  "a Flock's stream: wrong baud rate, or not a Flock?", self.name)

    def examine(self, param: int, nbytes: int, address: int | None = None) -> bytes:
        self.send((prefix(address) if address else b"") + EXAMINE + bytes([param]))
        return self.read_exact(nbytes, f"EXAMINE VALUE {param} (O {param})")

    def change(self, param: int, data: bytes, address: int | None = None) -> None:
        self.send((prefix(address) if address else b"") + CHANGE + bytes([param]) + data)

    def check_error(self) -> None:
        code = self.examine(P_ERROR, 1)[0]
        if code:
            text = ERROR_TEXT.get(code, "internal CPU error (call factory)")
            raise DeviceError(f"the Flock reports error {code}: {text}", self.name)

    def reset_rts(self, hold_s: float = 1.0, after_s: float = 1.0) -> None:
        """Hardware reset over RTS (device-protocols.md 1.1): RTS high holds the bird in reset for
        hold_s, then low and wait after_s, then flush. Only where the RTS line is wired."""
        try:
            self.port.set_rts(True)
            time.sleep(hold_s)
            self.port.set_rts(False)
        except (OSError, ValueError, AttributeError) as exc:
            raise DeviceError(f"cannot drive RTS on this port ({exc}); leave out --rts-reset", self.name) from None
        time.sleep(after_s)
        self.port.reset_input_buffer()

    # -- configuration
    def configure(self, baud: int = 38400) -> FlockSettings:
        self.send(POINT)  # leaves stream mode if a previous session left it streaming
        time.sleep(0.05)
        self.drain()
        self.port.reset_input_buffer()
        if self.group:
            self.change(P_AUTOCONFIG, bytes([self.sensors]))
            time.sleep(self.settle_s)
            self.change(P_GROUP, b"\x01")
        for a in range(1, self.sensors + 1):
            pre = prefix(a) if self.group else b""
            self.send(pre + bytes([self.fmt.command]) + pre + HEMISPHERE + HEMISPHERES[self.hemisphere])
        self.send(REPORT_RATE[self.report_every])
        self.check_error()
        if self.group:
            status = self.examine(P_SYSTEM_STATUS, 14 if self.sensors <= 14 else 30)
            missing = [a for a in range(1, self.sensors + 1) if (status[a - 1] & 0xE0) != 0xE0]
            if missing:
                raise DeviceError(f"bird(s) {', '.join(map(str, missing))} not accessible, running and with a "
                                  f"receiver (flock status {status.hex(' ')}): check cables and --sensors", self.name)
        if self.pos_scale_override:
            scale = float(self.pos_scale_override)
        else:
            word = int.from_bytes(self.examine(P_POS_SCALE, 2), "little")
            if word not in (0, 1):
                raise DeviceError(f"EXAMINE VALUE 3 (position scaling) returned {word}, expected 0 or 1", self.name)
            scale = 72.0 if word else 36.0
        crystal = self.examine(P_CRYSTAL, 2)[0]
        count = int.from_bytes(self.examine(P_RATE_COUNT, 2), "little")
        if crystal == 0 or count == 0:
            raise DeviceError(f"implausible crystal {crystal} MHz / rate count {count}", self.name)
        return FlockSettings(self.sensors, self.fmt.name, self.group, self.hemisphere, self.report_every,
                             scale, round(rate_from_count(count, crystal), 4), int(crystal), int(baud))

    def start_stream(self) -> None:
        self.send(STREAM)

    def stop_stream(self) -> None:
        self.send(POINT)

    def request_one(self) -> None:
        """Ask for one group record (POINT) without waiting for it (the recorder's point mode)."""
        self.send(POINT)

    def sleep(self) -> None:
        self.send(SLEEP)

    def poll(self) -> bytes:
        """One POINT request: N records back to back (each with its address byte in group mode)."""
        self.send(POINT)
        n = self.sensors * (self.fmt.flock_bytes + (1 if self.group else 0))
        return self.read_exact(n, "POINT (B)")


def decode_pose(batch: RecordBatch, settings: FlockSettings) -> Decoded:
    """Words of a batch -> records.Decoded (metres, rotations)."""
    return fractions_to_pose(FORMATS[settings.format], batch.words / 32768.0, settings.pos_scale_in * INCH)

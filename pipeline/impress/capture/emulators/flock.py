"""A Flock of Birds on a pty: answers the RS-232 command set of device-protocols.md section 1 and
streams (or, on POINT, sends) records of sensor poses it is given.

Driven by arrays sampled at the measurement rate: position [F,S,3] metres and rotation [F,S,3,3]
(sensor -> transmitter) for S birds; each '@' starts the source at its frame 0 and it loops.
Ground truth for tests: `emitted` lists the source frame of every frame sent, `damaged` the
(frame number, bird index) pairs that line faults touched. Not modelled: the hemisphere ambiguity
(positions are sent as given, saturating at the full scale) and baud-rate pacing (a pty has none).
"""

from __future__ import annotations

import numpy as np

from impress.capture import flock
from impress.capture.emulators.base import Faults, LinkEmulator, damage_records

__all__ = ["FlockEmulator", "Faults"]
from impress.capture.records import FORMATS, INCH, pose_to_fractions

_CHANGE_ARGS = {3: 2, 6: 2, 11: 1, 19: 1, 21: 1, 35: 1, 50: 1}
_FORMAT_BYTES = {f.command: f for f in FORMATS.values()}
_REPORT = {b"Q"[0]: 1, b"R"[0]: 2, b"S"[0]: 8, b"T"[0]: 32}


class FlockEmulator(LinkEmulator):
    """The device. rate: measurement rate in Hz (what EXAMINE 2/6 report); ert: an extended range
    transmitter (144 inch full scale)."""

    def __init__(self, position: np.ndarray, rotation: np.ndarray, rate: float = 100.0, crystal_mhz: int = 25,
                 ert: bool = False, clock_scale: float = 1.0, faults: Faults | None = None,
                 respond: bool = True) -> None:
        super().__init__(clock_scale, faults)
        self.position, self.rotation = self.sensor_poses(position, rotation)
        f, s = self.position.shape[:2]
        if not 1 <= s <= flock.MAX_BIRDS:
            raise ValueError(f"a flock has 1..{flock.MAX_BIRDS} birds, got {s}")
        self.birds = s
        self.crystal_mhz = crystal_mhz
        self.count = flock.count_for_rate(rate, crystal_mhz)
        self.rate = flock.rate_from_count(self.count, crystal_mhz)  # what the unit really runs at
        self.ert = ert
        self.respond = respond  # False: a device that never answers
        self.scale_word = 0
        self.group = False
        self.formats = [FORMATS["POSITION/ANGLES"]] * s
        self.hemispheres = [b"\x00\x00"] * s
        self.report_every = 1
        self.units = 0  # auto-configured units (0: standalone)
        self.asleep = False
        self.streaming = False
        self.err_code = 0
        self.err_extra = 0
        self._target: int | None = None
        self._in = bytearray()
        self._next_m = 0
        self._cache: dict[tuple[str, float, bool], np.ndarray] = {}
        self.emitted: list[int] = []
        self.damaged: list[tuple[int, int]] = []
        self.stream_starts: list[int] = []  # index into emitted where each '@' began
        self.commands: list[bytes] = []

    @property
    def pos_scale_in(self) -> float:
        return 144.0 if self.ert else (72.0 if self.scale_word else 36.0)

    # ---- command parsing
    def on_bytes(self, data: bytes) -> None:
        self._in += data
        while self._in:
            n = self._needed(self._in)
            if n is None or len(self._in) < n:
                return
            cmd = bytes(self._in[:n])
            del self._in[:n]
            self.commands.append(cmd)
            if self.respond:
                self._execute(cmd)

    def _needed(self, buf: bytearray) -> int | None:
        c = buf[0]
        if 0xF1 <= c <= 0xFF or 0xE0 <= c <= 0xEE:
            return 1
        if c == 0xA0:
            return 2
        if c == ord("P"):
            return None if len(buf) < 2 else 2 + _CHANGE_ARGS.get(buf[1], 0)
        if c in (ord("O"), ord("A"), ord("0")):
            return 2
        if c == ord("L"):
            return 3
        return 1

    def _execute(self, cmd: bytes) -> None:
        c = cmd[0]
        target = self._target
        self._target = None
        if 0xF1 <= c <= 0xFF:
            self._target = c - 0xF0
        elif 0xE0 <= c <= 0xEE:
            self._target = c - 0xE0 + 16
        elif c == 0xA0:
            self._target = cmd[1]
        elif c == ord("P"):
            self._change(cmd[1], cmd[2:])
        elif c == ord("O"):
            self._examine(cmd[1], target)
        elif c == ord("L"):
            if self._bird_ok(target):
                self.hemispheres[(target or 1) - 1] = cmd[1:3]
        elif c in _FORMAT_BYTES:
            if self._bird_ok(target):
                self.formats[(target or 1) - 1] = _FORMAT_BYTES[c]
                self._cache.clear()
        elif c in _REPORT:
            self.report_every = _REPORT[c]
        elif c == ord("@"):
            if not self.asleep:
                self.streaming = True
                self.stream_starts.append(len(self.emitted))
                self._next_m = int(np.floor(self.device_time() * self.rate)) + 1
                self.stream_started(self._next_m, self.device_time())
        elif c == ord("B"):
            if self.streaming:
                self.streaming = False
            elif not self.asleep:
                self._emit([int(np.floor(self.device_time() * self.rate))])
        elif c == ord("?"):
            self.streaming = False
        elif c == ord("F"):
            self.asleep = False
        elif c == ord("G"):
            self.asleep, self.streaming = True, False
        elif c == ord("/"):
            self.units, self.group = 0, False
        elif c in (ord("A"), ord("0")):
            pass
        else:
            self.err_code = 6  # invalid RS232 command

    def _bird_ok(self, target: int | None) -> bool:
        if target is not None and target > self.birds:
            self.err_code, self.err_extra = 13, target & 0x0F
            return False
        return True

    def _change(self, param: int, arg: bytes) -> None:
        if param == flock.P_POS_SCALE:
            word = arg[0] | arg[1] << 8
            if word in (0, 1):
                self.scale_word = word
                self._cache.clear()
            else:
                self.err_code = 6
        elif param == flock.P_GROUP:
            self.group = bool(arg[0])
        elif param == flock.P_AUTOCONFIG:
            if arg[0] > self.birds:
                self.err_code, self.err_extra = 13, (self.birds + 1) & 0x0F
            self.units = min(arg[0], self.birds)
        elif param == flock.P_RATE_COUNT:
            self.count = max(1, arg[0] | arg[1] << 8)
            self.rate = flock.rate_from_count(self.count, self.crystal_mhz)
        elif param not in _CHANGE_ARGS:
            self.err_code = 6

    def _examine(self, param: int, target: int | None) -> None:
        expanded = self.birds > 14
        if param == flock.P_STATUS:
            word = (0x8000 if (target or 1) == 1 else 0) | 0x4000 | (0 if self.asleep else 0x1000)
            word |= (0x0400 if expanded else 0) | (0 if self.streaming else 0x0001)
            self.send(word.to_bytes(2, "little"))
        elif param == flock.P_REVISION:
            self.send(bytes([3, 67]))
        elif param == flock.P_CRYSTAL:
            self.send(bytes([self.crystal_mhz, 0]))
        elif param == flock.P_POS_SCALE:
            self.send(self.scale_word.to_bytes(2, "little"))
        elif param == flock.P_RATE_COUNT:
            self.send(self.count.to_bytes(2, "little"))
        elif param == flock.P_ERROR:
            self.send(bytes([self.err_code]))
            self.err_code = 0
        elif param == flock.P_MODEL:
            self.send(b"6DFOB     ")
        elif param == flock.P_EXP_ERROR:
            self.send(bytes([self.err_code, self.err_extra]))
            self.err_code = 0
        elif param == 19:
            self.send(bytes([1 if expanded else 0]))
        elif param == 21:
            self.send(bytes([target or 1]))
        elif param == flock.P_GROUP:
            self.send(bytes([int(self.group)]))
        elif param == flock.P_SYSTEM_STATUS:
            size = 30 if expanded else 14
            st = bytearray(size)
            for a in range(1, min(self.birds, size) + 1):
                running = (self.units >= a or (self.units == 0 and a == 1)) and not self.asleep
                st[a - 1] = 0x80 | (0x40 if running else 0) | 0x20 | (0x01 if a == 1 else 0)
            self.send(bytes(st))
        elif param == flock.P_AUTOCONFIG:
            self.send(bytes([self.units]))
        else:
            self.err_code = 6

    # ---- records
    def _encoded(self, fmt) -> np.ndarray:
        """All source frames encoded in one format: [F, S, record bytes + address] (cached)."""
        key = (fmt.name, self.pos_scale_in, self.group)
        if key not in self._cache:
            f, s = self.position.shape[:2]
            frac = pose_to_fractions(fmt, self.position.reshape(-1, 3), self.rotation.reshape(-1, 3, 3),
                                     self.pos_scale_in * INCH)
            rec = flock.encode_words(frac).reshape(f, s, -1)
            if self.group:
                addr = np.broadcast_to(np.arange(1, s + 1, dtype=np.uint8)[None, :, None], (f, s, 1))
                rec = np.concatenate([rec, addr], axis=2)
            self._cache[key] = rec
        return self._cache[key]

    def _emit(self, measurements: list[int]) -> None:
        if not measurements:
            return
        f = self.position.shape[0]
        src = (np.asarray(measurements, dtype=np.int64) - self.origin) % f
        n_birds = max(1, min(self.units, self.birds)) if self.group else 1
        fmts = {self.formats[b].name for b in range(n_birds)}
        if len(fmts) == 1:
            recs = self._encoded(self.formats[0])[src, :n_birds]
        else:  # birds in different formats: records differ in length, send bird by bird
            recs = None
        start = len(self.emitted)
        if recs is not None:
            k, b, length = recs.shape
            data, damaged = damage_records(recs.reshape(k * b, length), self.faults, self.rng)
            for i in np.flatnonzero(damaged):
                self.damaged.append((start + int(i) // b, int(i) % b))
        else:
            parts = []
            for j, m in enumerate(src):
                for bird in range(n_birds):
                    one = self._encoded(self.formats[bird])[m, bird][None]
                    d, dmg = damage_records(one, self.faults, self.rng)
                    parts.append(d)
                    if dmg[0]:
                        self.damaged.append((start + j, bird))
            data = b"".join(parts)
        self.emitted.extend(int(m) for m in src)
        self.send(data)

    def produce(self, t: float) -> None:
        if not self.streaming:
            return
        last = int(np.floor(t * self.rate))
        if last < self._next_m:
            return
        step = self.report_every
        ms = list(range(self._next_m, last + 1, step))[:2000]
        if ms:
            self._emit(ms)
            self._next_m = ms[-1] + step

    def next_due(self) -> float | None:
        return self._next_m / self.rate if self.streaming else None

    # ---- ground truth for tests
    def truth(self, streamed: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """Poses of the frames emitted since the last '@' (every frame sent if not streamed):
        position [K,S,3], rotation [K,S,3,3]."""
        start = self.stream_starts[-1] if streamed and self.stream_starts else 0
        idx = np.asarray(self.emitted[start:], dtype=np.int64)
        return self.position[idx], self.rotation[idx]

    def damaged_mask(self, streamed: bool = True) -> np.ndarray:
        """[K,S] bool: records of the frames in truth() that line faults touched."""
        start = self.stream_starts[-1] if streamed and self.stream_starts else 0
        mask = np.zeros((len(self.emitted) - start, self.birds), bool)
        for frame, bird in self.damaged:
            if frame >= start:
                mask[frame - start, bird] = True
        return mask


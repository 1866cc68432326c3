"""A CyberGlove interface unit on a pty: answers polls (`G`), streams (`S`, stopped by ^C), the queries
`?G ?N ?S ?R ?M ?K ?v ?i` and the set commands, with 18 sensors driven by finger angles.

Driven by angles [G,18] radians sampled at `rate` (each `S` starts at row 0; it loops); the bytes follow a
Calibration (default: the default rig's [glove_calibration]). `unplug_after` device seconds into the
first stream the glove comes unplugged (records then carry the `e g` error pair); `plugged=False`
starts without a glove on the interface unit. Line faults (dropped or inserted bytes)
come from Faults; flipping bit 7 is not offered because nothing in a glove record could detect it.
Ground truth: `emitted` (source rows sent), `damaged` (record numbers touched by faults).
"""

from __future__ import annotations

import numpy as np

from impress.capture.cyberglove import SENSORS, Calibration
from impress.capture.emulators.base import Faults, LinkEmulator, damage_records

_SET_ARGS = {"B": 1, "C": 3, "M": 3, "N": 1, "P": 3, "T": 4, "D": 1, "F": 1, "J": 1, "L": 1, "U": 1, "W": 1, "Y": 1}


class GloveEmulator(LinkEmulator):
    def __init__(self, angles: np.ndarray, rate: float = 100.0, calibration: Calibration | None = None,
                 right_handed: bool = True, unplug_after: float | None = None, plugged: bool = True,
                 clock_scale: float = 1.0,
                 faults: Faults | None = None) -> None:
        faults = faults or Faults()
        if "flip" in faults.kinds:
            faults = Faults(faults.damage, tuple(k for k in faults.kinds if k != "flip") or ("drop",), faults.seed,
                            faults.disconnect_after)
        super().__init__(clock_scale, faults)
        angles = np.asarray(angles, dtype=np.float64)
        if angles.ndim != 2 or angles.shape[1] != SENSORS:
            raise ValueError(f"glove angles must be [G,{SENSORS}], got {angles.shape}")
        self.calibration = calibration or Calibration()
        self.raw = self.calibration.raw(angles)
        self.rate = float(rate)
        self.right_handed = right_handed
        self.unplug_after = unplug_after
        self.initially_plugged = plugged
        self.values = SENSORS
        self.streaming = False
        self._k = 0
        self._in = bytearray()
        self.emitted: list[int] = []
        self.damaged: list[int] = []

    def plugged(self, t: float) -> bool:
        if not self.initially_plugged:
            return False
        return self.unplug_after is None or self.stream_t0 is None or t - self.stream_t0 < self.unplug_after

    def on_bytes(self, data: bytes) -> None:
        self._in += data
        while self._in:
            c = chr(self._in[0])
            if c == "?":
                if len(self._in) < 2:
                    return
                self._query(chr(self._in[1]))
                del self._in[:2]
            elif c in _SET_ARGS:
                n = _SET_ARGS[c]
                if len(self._in) < 1 + n:
                    return
                arg = bytes(self._in[1 : 1 + n])
                del self._in[: 1 + n]
                if c == "N":
                    self.values = max(1, min(arg[0], SENSORS))
                self.send(c.encode() + arg[:1] + b"\x00")
            else:
                del self._in[:1]
                self._command(c)

    def _command(self, c: str) -> None:
        t = self.device_time()
        if c == "G":
            self._emit([int(t * self.rate)], b"G")
        elif c == "S":
            self.streaming = True
            self._k = int(t * self.rate) + 1
            self.stream_started(self._k, t)
        elif c == "\x03":
            self.streaming = False
        elif c == "\x09":
            self.send(b"\x09\x00")
        elif c == "\x12":
            self.streaming = False
            self.send(b"\x12\r\n\x00")

    def _query(self, c: str) -> None:
        t = self.device_time()
        data = {
            "G": bytes([0x01 | (0x02 if self.plugged(t) else 0)]),
            "N": bytes([self.values]),
            "S": bytes([SENSORS]),
            "R": bytes([int(self.right_handed)]),
            "M": (0x007BBB3F).to_bytes(3, "little"),
            "K": (0x007BBB3F).to_bytes(3, "little"),
            "v": b"impress glove emulator 1.0",
            "i": b"CyberGlove (emulated), 18 sensors",
        }.get(c)
        if data is None:
            self.send(b"?" + c.encode() + b"e?\x00")  # unknown query
        else:
            self.send(b"?" + c.encode() + data + b"\x00")

    def _emit(self, ks: list[int], head: bytes) -> None:
        k = np.asarray(ks, dtype=np.int64)
        rows = (k - self.origin) % self.raw.shape[0]
        t = self.device_time()
        n = len(rows)
        recs = np.empty((n, 2 + SENSORS), dtype=np.uint8)
        recs[:, 0] = head[0]
        recs[:, 1 : 1 + SENSORS] = self.raw[rows]
        recs[:, -1] = 0
        if self.plugged(t):
            data, dmg = damage_records(recs, self.faults, self.rng)
        else:
            unplugged = np.concatenate([recs[:, :-1], np.tile(np.frombuffer(b"eg\x00", np.uint8), (n, 1))], axis=1)
            data, dmg = unplugged.tobytes(), np.zeros(n, bool)
        start = len(self.emitted)
        self.damaged.extend(start + int(i) for i in np.flatnonzero(dmg))
        self.emitted.extend(int(r) for r in rows)
        self.send(data)

    def produce(self, t: float) -> None:
        if not self.streaming:
            return
        last = int(t * self.rate)
        if last >= self._k:
            ks = list(range(self._k, last + 1))[:2000]
            self._emit(ks, b"S")
            self._k = ks[-1] + 1

    def next_due(self) -> float | None:
        return self._k / self.rate if self.streaming else None

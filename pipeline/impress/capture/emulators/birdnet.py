"""A MotionStar BIRDNET server on a loopback TCP socket: wake-up, status, setup, single shot,
run-continuous and stop messages, streaming DATA_PACKET_MULTI packets of the poses it is given.

Driven like the Flock emulator (position [F,S,3] m, rotation [F,S,3,3] at the measurement rate;
run-continuous starts the source at its frame 0 and it loops). `emitted` lists the source frame of
every data packet sent.
"""

from __future__ import annotations

import numpy as np

from impress.capture import birdnet as bn
from impress.capture.emulators.base import Faults, LinkEmulator
from impress.capture.records import INCH, pose_to_fractions


class BirdnetEmulator(LinkEmulator):
    def __init__(self, position: np.ndarray, rotation: np.ndarray, rate: float = 100.0, full_scale_in: int = 144,
                 clock_scale: float = 1.0, faults: Faults | None = None) -> None:
        super().__init__(clock_scale, faults)
        self.position, self.rotation = self.sensor_poses(position, rotation)
        f, s = self.position.shape[:2]
        self.birds = s
        self.rate = float(rate)
        self.full_scale_in = int(full_scale_in)
        self.system = bn.SystemStatus(rate=self.rate, chassis_devices=s, transmitter_number=1)
        self.bird_status = [bn.BirdStatus(status=bn.SENSOR_PRESENT | (0x02 if a == 1 else 0), id=a, address=a,
                                          data_format=0, scaling=self.full_scale_in.to_bytes(2, "big"))
                            for a in range(1, s + 1)]
        self.awake = False
        self.streaming = False
        self._seq = 0  # replies
        self._data_seq = 0  # data packets: the host counts frames by it
        self._next_m = 0
        self._in = bytearray()
        self._cache: dict[int, np.ndarray] = {}
        self.emitted: list[int] = []
        self.messages: list[int] = []

    def on_connect(self) -> None:
        self._in.clear()
        self.streaming = False

    def _reply(self, kind: int, data: bytes = b"", error: int = 0) -> None:
        t = self.device_time()
        self._seq += 1
        self.send(bn.Packet(self._seq, int((t % 1) * 1000), int(t), kind, 0, error, 0, data).pack())

    def on_bytes(self, data: bytes) -> None:
        self._in += data
        while len(self._in) >= bn.HEADER.size:
            _seq, _ms, _t, kind, _x, proto, _e, _ee, nbytes = bn.HEADER.unpack_from(self._in)
            if proto != bn.PROTOCOL or nbytes > bn.MAX_DATA:
                del self._in[:1]  # resynchronise on the next plausible header
                continue
            if len(self._in) < bn.HEADER.size + nbytes:
                return
            body = bytes(self._in[bn.HEADER.size : bn.HEADER.size + nbytes])
            del self._in[: bn.HEADER.size + nbytes]
            self.messages.append(kind)
            self._handle(kind, body)

    def _handle(self, kind: int, body: bytes) -> None:
        if kind == bn.MSG_WAKE_UP:
            self.awake = True
            self._reply(bn.RSP_WAKE_UP)
        elif kind == bn.MSG_SHUT_DOWN:
            self.awake = self.streaming = False
            self._reply(bn.RSP_SHUT_DOWN)
        elif kind == bn.MSG_GET_STATUS:
            self._reply(bn.RSP_GET_STATUS, bn.status_block(self.system, self.bird_status))
        elif kind == bn.MSG_SEND_SETUP:
            if not self.awake:
                return self._reply(bn.RSP_ILLEGAL)
            try:
                system, birds = bn.parse_status_block(body)
            except ValueError:
                return self._reply(bn.RSP_ILLEGAL, error=1)
            if np.isfinite(system.rate) and 20.0 <= system.rate <= 144.0:
                self.system.rate = self.rate = system.rate
            for mine, theirs in zip(self.bird_status, birds, strict=False):
                if theirs.data_format == 0 or bn.parse_data_info(theirs.data_format) is not None:
                    mine.data_format = theirs.data_format
                mine.report_rate = max(1, theirs.report_rate)
                mine.hemisphere = theirs.hemisphere
            self._cache.clear()
            self._reply(bn.RSP_SEND_SETUP, bn.status_block(self.system, self.bird_status))
        elif kind == bn.MSG_RUN_CONTINUOUS:
            if not self.awake:
                return self._reply(bn.RSP_ILLEGAL)
            self._reply(bn.RSP_RUN_CONTINUOUS)
            self.streaming = True
            self._next_m = int(np.floor(self.device_time() * self.rate)) + 1
            self.stream_started(self._next_m, self.device_time())
        elif kind == bn.MSG_SINGLE_SHOT:
            if not self.awake:
                return self._reply(bn.RSP_ILLEGAL)
            self._emit([int(np.floor(self.device_time() * self.rate))])
        elif kind == bn.MSG_STOP_DATA:
            self.streaming = False
            self._reply(bn.RSP_STOP_DATA)
        elif kind == bn.MSG_SYNC_SEQUENCE:
            self._reply(bn.RSP_SYNC_SEQUENCE)
        else:
            self._reply(bn.RSP_UNKNOWN)

    def _encoded(self, bird: int) -> np.ndarray:
        """All source frames of one bird encoded in its format: [F, record bytes]."""
        if bird not in self._cache:
            fmt = bn.parse_data_info(self.bird_status[bird].data_format)
            frac = pose_to_fractions(fmt, self.position[:, bird], self.rotation[:, bird], self.full_scale_in * INCH)
            self._cache[bird] = bn.encode_records(frac, fmt, np.full(len(frac), bird + 1))
        return self._cache[bird]

    def _emit(self, measurements: list[int]) -> None:
        src = (np.asarray(measurements, dtype=np.int64) - self.origin) % self.position.shape[0]
        birds = [b for b in range(self.birds) if self.bird_status[b].data_format]
        if not birds:
            return
        payload = np.concatenate([self._encoded(b)[src] for b in birds], axis=1)  # [K, bytes]
        out = []
        for m, row in zip(measurements, payload, strict=True):
            t = m / self.rate
            self._data_seq += 1
            out.append(bn.Packet(self._data_seq, int((t % 1) * 1000), int(t), bn.DATA_PACKET_MULTI,
                                 data=row.tobytes()).pack())
        self.emitted.extend(int(s) for s in src)
        self.send(b"".join(out))

    def produce(self, t: float) -> None:
        if not self.streaming:
            return
        last = int(np.floor(t * self.rate))
        if last >= self._next_m:
            ms = list(range(self._next_m, last + 1))[:2000]
            self._emit(ms)
            self._next_m = ms[-1] + 1

    def next_due(self) -> float | None:
        return self._next_m / self.rate if self.streaming else None

    def truth(self, streamed: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """Poses of every data packet sent: position [K,S,3], rotation [K,S,3,3]."""
        idx = np.asarray(self.emitted, dtype=np.int64)
        return self.position[idx], self.rotation[idx]

"""The device side of a link: a pseudo-terminal (os.openpty) or a loopback TCP socket served by one
thread, with a device clock that may run faster than the wall clock, and fault injection.

A subclass implements on_bytes() (parse host commands, queue replies with send()) and produce(t)
(queue whatever the device emits up to device time t, e.g. stream records) and next_due().
Output is written only when the line can take it (select), so a slow host slows the device down
instead of losing bytes; a real UART would overrun, a pty or socket does not.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import select
import socket
import struct
import termios
import threading
import time
import tty
from dataclasses import dataclass

import numpy as np


@dataclass
class Faults:
    """Line faults: each record is damaged with probability `damage` (one byte dropped, one garbage
    byte inserted between two of its bytes, or bit 7 of one byte flipped); `disconnect_after` device
    seconds into the first stream the device drops the line (the pty or socket closes)."""

    damage: float = 0.0
    kinds: tuple[str, ...] = ("drop", "insert", "flip")
    seed: int = 0
    disconnect_after: float | None = None


def damage_records(recs: np.ndarray, faults: Faults, rng: np.random.Generator) -> tuple[bytes, np.ndarray]:
    """[N, L] record bytes -> (stream bytes with faults, damaged [N] bool). At most one fault a record."""
    n, length = recs.shape
    damaged = rng.random(n) < faults.damage if faults.damage > 0 else np.zeros(n, bool)
    if not damaged.any():
        return recs.tobytes(), damaged
    pieces = []
    last = 0
    for i in np.flatnonzero(damaged):
        kind = faults.kinds[rng.integers(len(faults.kinds))]
        rec = bytearray(recs[i].tobytes())
        if kind == "drop":
            del rec[int(rng.integers(length))]
        elif kind == "insert":
            rec.insert(int(rng.integers(1, length)), int(rng.integers(256)))  # inside the record
        else:
            rec[int(rng.integers(length))] ^= 0x80
        pieces.append(recs[last:i].tobytes())
        pieces.append(bytes(rec))
        last = i + 1
    pieces.append(recs[last:].tobytes())
    return b"".join(pieces), damaged


class LinkEmulator:
    """Serve a device on a pty (`open_pty()`, returns the slave path) or a loopback socket
    (`listen()`, returns socket://127.0.0.1:PORT); start() runs it in a daemon thread, stop() ends it."""

    def __init__(self, clock_scale: float = 1.0, faults: Faults | None = None) -> None:
        self.clock_scale = float(clock_scale)
        self.faults = faults or Faults()
        self.rng = np.random.default_rng(self.faults.seed)
        self._out = bytearray()
        self._fd: int | None = None
        self._slave: int | None = None
        self._server: socket.socket | None = None
        self._conn: socket.socket | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._t0 = time.monotonic()
        self.address: str | None = None
        self.disconnected = False
        self.origin = 0  # measurement index of the last stream start: the source's frame 0
        self.stream_t0: float | None = None  # device time of the first stream start
        self.error: BaseException | None = None

    @staticmethod
    def sensor_poses(position: np.ndarray, rotation: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The emulated sensors' poses as float arrays, position [F,S,3] and rotation [F,S,3,3]."""
        position = np.asarray(position, dtype=np.float64)
        rotation = np.asarray(rotation, dtype=np.float64)
        if position.ndim != 3 or rotation.shape != position.shape[:2] + (3, 3):
            raise ValueError("rotation must be [F,S,3,3] matching position [F,S,3]")
        return position, rotation

    # -- transport
    def open_pty(self) -> str:
        master, slave = os.openpty()
        tty.setraw(slave)
        os.set_blocking(master, False)
        self._fd, self._slave = master, slave
        self.address = os.ttyname(slave)
        return self.address

    def listen(self, host: str = "127.0.0.1", port: int = 0) -> str:
        srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        srv.bind((host, port))
        srv.listen(1)
        srv.setblocking(False)
        self._server = srv
        self.address = f"socket://{host}:{srv.getsockname()[1]}"
        return self.address

    def start(self) -> LinkEmulator:
        if self.address is None:
            self.open_pty()
        self._t0 = time.monotonic()
        self._thread = threading.Thread(target=self._run, name=type(self).__name__, daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)
        self._close_all()

    def __enter__(self) -> LinkEmulator:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def device_time(self) -> float:
        return (time.monotonic() - self._t0) * self.clock_scale

    def stream_started(self, m: int, t: float) -> None:
        """Subclasses call this when a stream starts at measurement m: the source restarts there."""
        self.origin = m
        if self.stream_t0 is None:
            self.stream_t0 = t

    def send(self, data: bytes) -> None:
        self._out += data

    @property
    def pending(self) -> int:
        return len(self._out)

    # -- hooks
    def on_bytes(self, data: bytes) -> None:  # pragma: no cover - overridden
        pass

    def produce(self, t: float) -> None:
        pass

    def next_due(self) -> float | None:
        """Device time of the next scheduled output, or None."""
        return None

    def on_connect(self) -> None:
        pass

    # -- loop
    def _run(self) -> None:
        try:
            self._loop()
        except BaseException as exc:  # surfaced to tests via .error
            self.error = exc
        finally:
            self._close_all()

    def _loop(self) -> None:
        while not self._stop.is_set():
            t = self.device_time()
            if (self.faults.disconnect_after is not None and self.stream_t0 is not None
                    and t - self.stream_t0 >= self.faults.disconnect_after):
                self._drain(deadline=time.monotonic() + 2.0)
                self.disconnected = True
                return
            fd = self._active_fd()
            if fd is None:
                if self._server is not None:
                    r, _, _ = select.select([self._server], [], [], 0.05)
                    if r:
                        self._conn, _ = self._server.accept()
                        self._conn.setblocking(False)
                        self._conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                        self._out.clear()
                        self.on_connect()
                continue
            if len(self._out) < (1 << 18):
                self.produce(t)
            due = self.next_due()
            wait = 0.05 if due is None else min(0.05, max(0.0, (due - t) / self.clock_scale))
            r, w, _ = select.select([fd], [fd] if self._out else [], [], wait if not self._out else min(wait, 0.05))
            if r:
                try:
                    data = os.read(fd, 4096)
                except OSError:
                    data = b""
                if data:
                    self.on_bytes(data)
                elif self._conn is not None:  # the host closed the socket: wait for the next one
                    self._drop_conn()
                    continue
            if w and self._out:
                try:
                    self._send_some(fd)
                except OSError:
                    if self._conn is not None:
                        self._drop_conn()
                        continue
                    raise

    def _send_some(self, fd: int) -> None:
        """Write what the line takes now of the pending output (OSError: the line is gone)."""
        try:
            n = os.write(fd, bytes(self._out[:65536]))
        except (BlockingIOError, InterruptedError):
            return
        del self._out[:n]

    def _drain(self, deadline: float) -> None:
        """Let the host receive what the device has sent before the line drops (a pty's unread input
        is discarded when its master closes), so "sent" means "on the host's side of the wire"."""
        fd = self._active_fd()
        while fd is not None and time.monotonic() < deadline:
            if self._out:
                _, w, _ = select.select([], [fd], [], 0.01)
                if w:
                    try:
                        self._send_some(fd)
                    except OSError:
                        return
                continue
            if self._slave is None or self._conn is not None:
                return
            unread = struct.unpack("i", fcntl.ioctl(self._slave, termios.FIONREAD, b"\0\0\0\0"))[0]
            if unread == 0:
                return
            time.sleep(0.005)

    def _active_fd(self) -> int | None:
        if self._conn is not None:
            return self._conn.fileno()
        return self._fd

    def _drop_conn(self) -> None:
        with contextlib.suppress(OSError):
            self._conn.close()
        self._conn = None
        self._out.clear()

    def _close_all(self) -> None:
        for fd_attr in ("_fd", "_slave"):
            fd = getattr(self, fd_attr)
            if fd is not None:
                with contextlib.suppress(OSError):
                    os.close(fd)
                setattr(self, fd_attr, None)
        for s_attr in ("_conn", "_server"):
            s = getattr(self, s_attr)
            if s is not None:
                with contextlib.suppress(OSError):
                    s.close()
                setattr(self, s_attr, None)

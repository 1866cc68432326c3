"""Opening ports by URL through pyserial, and a port wrapper that journals every byte.

Any URL pyserial understands works: a device path (/dev/ttyUSB0, a pty slave), socket://host:port,
rfc2217://host:port, loop://. Failures become one-line InputErrors naming the port.
"""

from __future__ import annotations

import time

import serial

from impress.capture.journal import RECEIVED, WRITTEN, Journal
from impress.errors import InputError


class Clock:
    """The take clock: seconds since the take started, shared by every port (one clock for body and
    gloves)."""

    def __init__(self) -> None:
        self.t0 = time.monotonic()
        self.wall_start = time.time()

    def now(self) -> float:
        return time.monotonic() - self.t0


def open_port(url: str, baud: int = 38400, timeout: float = 0.1):
    """A pyserial port for `url` (8N1, no flow control); InputError naming the port if it cannot open."""
    try:
        return serial.serial_for_url(url, baudrate=baud, bytesize=8, parity="N", stopbits=1, timeout=timeout,
                                     xonxoff=False, rtscts=False, dsrdtr=False)
    except (serial.SerialException, ValueError, OSError) as exc:
        raise InputError(f"cannot open port: {exc}", url) from None


class JournaledPort:
    """Duck-types the part of a pyserial port the drivers use; every read and write goes to the
    journal first (with the take clock's time)."""

    def __init__(self, port, journal: Journal, clock: Clock, name: str) -> None:
        self._port = port
        self.journal = journal
        self.clock = clock
        self.name = name

    @property
    def timeout(self):
        return self._port.timeout

    @timeout.setter
    def timeout(self, value) -> None:
        self._port.timeout = value

    @property
    def baudrate(self):
        return self._port.baudrate

    @property
    def in_waiting(self) -> int:
        return self._port.in_waiting

    def read(self, n: int = 1) -> bytes:
        data = self._port.read(n)
        if data:
            self.journal.append(RECEIVED, self.clock.now(), data)
        return data

    def read_available(self, wait: float = 0.02, limit: int = 1 << 16) -> bytes:
        """Block up to `wait` s for the first byte, then take everything already there, as one journal
        block (pyserial's in_waiting is only 0/1 on sockets, so ask non-blocking instead)."""
        self._port.timeout = wait
        data = self._port.read(1)
        if data:
            self._port.timeout = 0
            data += self._port.read(limit)
            self.journal.append(RECEIVED, self.clock.now(), data)
        return data

    def write(self, data: bytes) -> int | None:
        self.journal.append(WRITTEN, self.clock.now(), bytes(data))
        return self._port.write(data)

    def flush(self) -> None:
        self._port.flush()

    def reset_input_buffer(self) -> None:
        # what is discarded is still journaled: read it out instead of dropping it in the driver
        self._port.timeout, old = 0, self._port.timeout
        try:
            while self.read(4096):
                pass
        finally:
            self._port.timeout = old

    def set_rts(self, level: bool) -> None:
        self.journal.marker(self.clock.now(), f"rts {int(level)}")
        try:
            self._port.rts = level
        except Exception as exc:  # pyserial raises OSError/SerialException, a socket URL may do nothing
            raise OSError(str(exc)) from None

    def close(self) -> None:
        self._port.close()

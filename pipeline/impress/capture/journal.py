"""The append-only byte journal of one port: every byte received (and sent) with its receive time.

A journal file is a magic line followed by blocks `kind (1 B) | time (float64 LE, seconds on the take
clock) | length (uint32 LE) | payload`. Kinds: R bytes received, W bytes written to the device, M a
marker (utf-8 text: "stream", "stop", "disconnect: ..."). The file is opened unbuffered, so every block
is one write() into the kernel as soon as its bytes arrived: a recorder killed with SIGKILL loses
nothing it had read. A torn last block (power loss mid-write) is ignored by the reader; a damaged block
in the middle (a flipped length or kind) is skipped, reading resumes at the next intact block, and the
skipped bytes are reported (Stream.damaged).
A sidecar `<name>.json` (written atomically once the device is configured) holds the settings that
decoding needs, so `impress capture --replay` can rebuild the arrays from the journal alone.
"""

from __future__ import annotations

import json
import os
import struct
import threading
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from impress.atomic import create_owned, write_text_atomic
from impress.errors import InputError, read_json

MAGIC = b"impress-journal/1\n"
_HEAD = struct.Struct("<cdI")
RECEIVED, WRITTEN, MARKER = b"R", b"W", b"M"


class Journal:
    """Writer: thread-safe appends, each block a single unbuffered write()."""

    def __init__(self, path: str | os.PathLike, fsync_every_s: float = 1.0) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        # The journal is the take's own file: never opened through a link, created exclusively when new.
        fd = create_owned(self.path, 0o644, flags=os.O_WRONLY | os.O_APPEND)
        self._fh = open(fd, "ab", buffering=0)  # noqa: SIM115 (lives as long as the take)
        if self._fh.tell() == 0:
            self._fh.write(MAGIC)
        self._lock = threading.Lock()
        self._fsync_every = fsync_every_s
        self._last_sync = 0.0
        self.received = 0

    def append(self, kind: bytes, t: float, data: bytes) -> None:
        block = _HEAD.pack(kind, t, len(data)) + data
        with self._lock:
            self._fh.write(block)
            if kind == RECEIVED:
                self.received += len(data)
            if self._fsync_every and t - self._last_sync >= self._fsync_every:
                os.fsync(self._fh.fileno())
                self._last_sync = t

    def marker(self, t: float, text: str) -> None:
        self.append(MARKER, t, text.encode("utf-8"))

    def write_meta(self, meta: dict) -> None:
        write_text_atomic(self.path.with_suffix(".json"), json.dumps(meta, indent=2) + "\n")

    def close(self) -> None:
        with self._lock:
            if not self._fh.closed:
                os.fsync(self._fh.fileno())
                self._fh.close()


@dataclass
class Stream:
    """The received bytes of a journal after its "stream" marker, with their arrival times."""

    data: bytes
    chunk_end: np.ndarray  # [C] cumulative byte offset one past each received chunk
    chunk_time: np.ndarray  # [C] receive time of each chunk (take clock, s)
    markers: list[tuple[float, str]]
    damaged: list[tuple[int, int]] = field(default_factory=list)  # (journal byte offset, bytes) not readable

    def time_of(self, end_offsets: np.ndarray, spread: bool = False) -> np.ndarray:
        """Receive time of the byte just before each offset (the chunk that completed a record). With
        spread, records that arrived in one chunk get times spread by byte position between the
        previous chunk's time and this one's (the line delivers bytes one after another)."""
        if self.chunk_end.size == 0:
            return np.zeros(len(end_offsets))
        end_offsets = np.asarray(end_offsets)
        idx = np.minimum(np.searchsorted(self.chunk_end, end_offsets, side="left"), self.chunk_end.size - 1)
        t = self.chunk_time[idx]
        if not spread:
            return t
        start = np.where(idx > 0, self.chunk_end[np.maximum(idx - 1, 0)], 0)
        t_prev = np.where(idx > 0, self.chunk_time[np.maximum(idx - 1, 0)], t)
        frac = (end_offsets - start) / np.maximum(self.chunk_end[idx] - start, 1)
        return t_prev + np.clip(frac, 0.0, 1.0) * (t - t_prev)

    @property
    def damaged_bytes(self) -> int:
        return sum(n for _, n in self.damaged)


_KINDS = (RECEIVED, WRITTEN, MARKER)
MAX_BLOCK = 1 << 24  # no read or write of a port is anywhere near 16 MiB
_BACKWARD_S = 1.0  # blocks of two threads may be appended a little out of time order


def _plausible(raw: bytes, pos: int, t_last: float) -> int | None:
    """The end of the block whose header is at `pos` when it is one a recorder could have written
    (a known kind, a finite time not before the last good block's, a length that fits), else None."""
    if pos + _HEAD.size > len(raw):
        return None
    kind, t, length = _HEAD.unpack_from(raw, pos)
    end = pos + _HEAD.size + length
    if kind not in _KINDS or not np.isfinite(t) or t < t_last - _BACKWARD_S or length > MAX_BLOCK or end > len(raw):
        return None
    return end


def _resync(raw: bytes, pos: int, t_last: float) -> int | None:
    """The first offset after `pos` where two plausible blocks follow each other (or one ends the
    file): where reading resumes after damage. None when there is none (a torn tail)."""
    n = len(raw)
    for start in range(pos + 1, n - _HEAD.size + 1):
        if raw[start:start + 1] not in _KINDS:
            continue
        end = _plausible(raw, start, t_last)
        if end is None:
            continue
        if end == n or _plausible(raw, end, _HEAD.unpack_from(raw, start)[1]) is not None:
            return start
    return None


def read_blocks(path: str | os.PathLike, damaged: list[tuple[int, int]] | None = None
                ) -> list[tuple[bytes, float, bytes]]:
    """All readable blocks of a journal; InputError if the file is not a journal at all.

    A block whose header cannot be right (an unknown kind, a time that is not finite or goes back, a
    length past the end while whole blocks follow) is damage: reading resumes at the next offset
    where two plausible blocks follow each other, and the skipped byte range is appended to `damaged`
    as (offset, bytes). A torn last block (power loss mid-write) ends the journal and is not damage."""
    path = Path(path)
    raw = path.read_bytes()
    if not raw.startswith(MAGIC):
        raise InputError("not an impress journal (bad magic)", path, "byte 0")
    out = []
    pos, n, t_last = len(MAGIC), len(raw), -np.inf
    while pos + _HEAD.size <= n:
        end = _plausible(raw, pos, t_last)
        if end is None:
            kind, _, length = _HEAD.unpack_from(raw, pos)
            if kind in _KINDS and pos + _HEAD.size + length > n and length <= MAX_BLOCK \
                    and _resync(raw, pos, t_last) is None:
                break  # torn last block
            nxt = _resync(raw, pos, t_last)
            if damaged is not None:
                damaged.append((pos, (nxt if nxt is not None else n) - pos))
            if nxt is None:
                break
            pos = nxt
            continue
        kind, t, _ = _HEAD.unpack_from(raw, pos)
        out.append((kind, t, raw[pos + _HEAD.size : end]))
        t_last = max(t_last, t)
        pos = end
    return out


def read_stream(path: str | os.PathLike, after: str = "stream") -> Stream:
    """The received bytes after the first `after` marker (all received bytes if after is None); the
    journal's damaged byte ranges in `damaged` (see read_blocks)."""
    started = after is None
    chunks, times, markers = [], [], []
    damaged: list[tuple[int, int]] = []
    for kind, t, data in read_blocks(path, damaged):
        if kind == MARKER:
            text = data.decode("utf-8", "replace")
            markers.append((t, text))
            if text == after:
                started = True
        elif kind == RECEIVED and started and data:
            chunks.append(data)
            times.append(t)
    ends = np.cumsum([len(c) for c in chunks], dtype=np.int64) if chunks else np.zeros(0, np.int64)
    return Stream(b"".join(chunks), ends, np.asarray(times, dtype=np.float64), markers, damaged)


def read_meta(path: str | os.PathLike) -> dict:
    meta = Path(path).with_suffix(".json")
    if not meta.is_file():
        raise InputError("journal has no settings sidecar (the take ended before the device was configured)",
                         meta)
    return read_json(meta)

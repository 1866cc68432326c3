"""Read and write Biovision Hierarchy (BVH) files.

Real files are messy, and the reader accepts what real tools write: any rotation order per joint (CMU
files mix them), position channels on any joint (every Bandai joint has six), End Sites, CRLF line
ends, tabs, several roots, and joint names with ':' (Mixamo rigs) or spaces. Conventions:

* Lengths are scaled to metres by `units` (BVH itself has none).
* A joint's rotation is the intrinsic product of its rotation channels in file order
  (`Zrotation Xrotation Yrotation` -> Rz @ Rx @ Ry), in degrees.
* Position channels *replace* the joint's OFFSET on the axes they name (Bandai's joints carry their
  offset in their position channels; CMU's root has a zero offset), as most DCC importers do.

The MOTION block is parsed a block of a few MB at a time by numpy's C text reader, each block converted
to translations and quaternions at once (vectorised), so a long take never holds its text, its table
and its arrays all at once (`iter_bvh` hands the blocks on without a whole Motion); anything malformed
or out of range raises BVHError naming the line.
"""

from __future__ import annotations

import io
import os
import re
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

import numpy as np

from impress.atomic import atomic_path
from impress.errors import InputError
from impress.motion import (
    MAX_FRAMES,
    MAX_TRANSLATION_M,
    POSITION_CHANNELS,
    ROTATION_CHANNELS,
    Motion,
    Skeleton,
    fps_problem,
)
from impress.rotations import euler_from_quat, quat_from_euler
from impress.units import metres_per_unit

_VALID_CHANNELS = set(POSITION_CHANNELS) | set(ROTATION_CHANNELS)
_FRAMES_RE = re.compile(rb"^\s*Frames\s*:\s*(\S+)\s*$")
_FRAME_TIME_RE = re.compile(rb"^\s*Frame\s+Time\s*:\s*(\S+)\s*$")


class BVHError(InputError):
    """A malformed BVH file; the message names the file and line."""


# ---- reading --------------------------------------------------------------------------------------
# What a frame may hold: positions within MAX_TRANSLATION_M (impress.motion) once in metres, angles within
# MAX_ANGLE_DEG. Beyond them a file is damaged (a float32 USD layer would hold infinities), not a take.
MAX_ANGLE_DEG = 1e6
BLOCK_BYTES = 1 << 22  # the MOTION block is read and converted this many bytes of frames at a time


@dataclass(frozen=True)
class BVHHeader:
    """What the HIERARCHY block and the MOTION header say: the skeleton (metres), the frame count and
    rate, and the facts a Motion's metadata carries."""

    skeleton: Skeleton
    num_frames: int
    frame_time: float
    source: str
    units: str

    @property
    def fps(self) -> float:
        return nominal_fps(self.frame_time)

    @property
    def metadata(self) -> dict:
        return {"source": self.source, "units": self.units, "format": "bvh", "frame_time": self.frame_time}


def read_bvh(path: str | os.PathLike, units: str = "cm") -> Motion:
    """Read a BVH file into a Motion in metres; BVHError (an InputError) names the line of any fault."""
    path = Path(path)
    with open(path, "rb") as fh:
        return _read_motion(fh, units, str(path))


def parse_bvh(data: bytes, units: str = "cm", source: str = "<bvh>") -> Motion:
    """Parse the bytes of a BVH file (see read_bvh)."""
    return _read_motion(io.BytesIO(data), units, source)


def _read_motion(fh: BinaryIO, units: str, source: str) -> Motion:
    header, frames = stream_bvh(fh, units, source)
    f, j = header.num_frames, header.skeleton.num_joints
    translations, rotations = np.empty((f, j, 3)), np.empty((f, j, 4))
    for start, tr, rot in frames:  # converted a block at a time into the Motion's own arrays
        translations[start:start + len(tr)] = tr
        rotations[start:start + len(rot)] = rot
    return Motion(header.skeleton, header.fps, translations, rotations, metadata=header.metadata)


Blocks = Iterator[tuple[int, np.ndarray, np.ndarray]]  # (first frame, translations [k,J,3], rotations [k,J,4])


def iter_bvh(path: str | os.PathLike, units: str = "cm") -> tuple[BVHHeader, Blocks]:
    """A BVH file's header, and its frames as (first frame, translations [k,J,3] m, rotations [k,J,4])
    blocks in order, read and converted a block at a time: a long take goes to a layer without its
    whole Motion in memory (impress.ingest). The file stays open until the blocks are consumed; a fault
    anywhere raises BVHError naming the line, from the header or from the block that meets it."""
    path = Path(path)
    fh = open(path, "rb")  # noqa: SIM115 (closed by the generator)
    try:
        header, frames = stream_bvh(fh, units, str(path))
    except BaseException:
        fh.close()
        raise

    def blocks() -> Blocks:
        with fh:
            yield from frames

    return header, blocks()


def stream_bvh(fh: BinaryIO, units: str, source: str) -> tuple[BVHHeader, Blocks]:
    """The header of the BVH file open in `fh` (read up to the first frame), and a generator of its
    converted frame blocks (see iter_bvh)."""
    scale = metres_per_unit(units)
    header_lines: list[bytes] = []
    while True:
        line = fh.readline()
        if not line:
            last = sum(ln.count(b"\n") for ln in header_lines) + 1
            raise BVHError("no MOTION section (truncated or not a BVH file)", source, f"line {last}")
        if line.strip(b" \t\r\n") == b"MOTION":
            break
        header_lines.append(line)
    header = b"".join(header_lines).decode("utf-8", errors="replace")
    motion_line = len(header_lines) + 1  # 1-based line number of "MOTION"
    names, parents, offsets, channels, end_sites = _parse_hierarchy(header, source, scale)
    num_frames = _header_value(fh.readline(), _FRAMES_RE, int, "Frames: N", source, motion_line + 1)
    frame_time = _header_value(fh.readline(), _FRAME_TIME_RE, float, "Frame Time: T", source, motion_line + 2)
    if num_frames <= 0:
        raise BVHError(f"frame count is {num_frames}; a motion needs at least one frame", source,
                       f"line {motion_line + 1}")
    if num_frames > MAX_FRAMES:
        raise BVHError(f"frame count {num_frames} is more than the {MAX_FRAMES} frames a motion may have", source,
                       f"line {motion_line + 1}")
    if not np.isfinite(frame_time) or frame_time <= 0:
        raise BVHError(f"frame time {frame_time!r} is not a positive number", source, f"line {motion_line + 2}")
    why = fps_problem(1.0 / frame_time)
    if why:
        raise BVHError(f"frame time {frame_time!r} s: {why}", source, f"line {motion_line + 2}")
    skeleton = Skeleton(
        names=names,
        parents=np.array(parents),
        offsets=np.array(offsets).reshape(-1, 3) * scale,
        channels=channels,
        end_sites={j: np.asarray(o) * scale for j, o in end_sites.items()},
    )
    limits = np.array([MAX_TRANSLATION_M / scale if c in POSITION_CHANNELS else MAX_ANGLE_DEG
                       for chans in channels for c in chans])
    body = _MotionBody(fh, fh.tell(), num_frames, limits, source, motion_line + 3)

    def frames() -> Blocks:
        for start, values in body.blocks():
            translations, rotations = _channels_to_arrays(skeleton, values, scale)
            yield start, translations, rotations

    return BVHHeader(skeleton, num_frames, frame_time, source, units), frames()


class _MotionBody:
    """The MOTION block's frames, parsed a block of bytes at a time by numpy's C text reader; anything it
    refuses, a table of the wrong shape, or a value out of range sends the whole block to _diagnose,
    which names the line."""

    def __init__(self, fh: BinaryIO, offset: int, num_frames: int, limits: np.ndarray, source: str,
                 first_line: int) -> None:
        self.fh, self.offset, self.num_frames, self.limits = fh, offset, num_frames, limits
        self.source, self.first_line = source, first_line

    def blocks(self) -> Iterator[tuple[int, np.ndarray]]:
        seen, carry, c = 0, b"", len(self.limits)
        while True:
            data = self.fh.read(BLOCK_BYTES)
            block = carry + data
            cut = len(block) if not data else block.rfind(b"\n") + 1
            piece, carry = block[:cut], block[cut:]
            if _HAS_DATA.search(piece):
                try:
                    values = np.loadtxt(io.BytesIO(piece), dtype=np.float64, ndmin=2, comments=None)
                except ValueError:
                    values = None
                if (values is None or values.shape[1] != c or seen + len(values) > self.num_frames
                        or not (np.abs(values) <= self.limits).all()):
                    self.fail()
                yield seen, values
                seen += len(values)
            if not data:
                break
        if seen != self.num_frames:
            self.fail()

    def fail(self) -> None:
        """Raise the BVHError naming the line where the block goes wrong (the whole block read again)."""
        self.fh.seek(self.offset)
        _diagnose(self.fh.read(), self.num_frames, self.limits, self.source, self.first_line)
        raise BVHError("MOTION data could not be read as numbers", self.source, f"line {self.first_line}")


_HAS_DATA = re.compile(rb"\S")


def _header_value(line: bytes, pattern: re.Pattern, kind: type, expected: str, source: str, lineno: int):
    """The value of a 'Frames:' or 'Frame Time:' line, as `kind`; BVHError naming the line otherwise."""
    match = pattern.match(line.rstrip(b"\r"))
    if match is None:
        raise BVHError(f"expected '{expected}', found {line[:40].decode(errors='replace')!r}", source,
                       f"line {lineno}")
    text = match.group(1).decode(errors="replace")
    try:
        return kind(text)
    except ValueError:
        what = "an integer" if kind is int else "a number"
        raise BVHError(f"{expected.split(':')[0].lower()} {text!r} is not {what}", source, f"line {lineno}") from None


def _parse_hierarchy(header: str, source: str, scale: float | None = None):
    """Joints of the HIERARCHY block: names, parents, offsets (file units), channels, end sites; with
    `scale` (metres per unit), an OFFSET farther than MAX_TRANSLATION_M is refused."""
    names: list[str] = []
    parents: list[int] = []
    offsets: list[list[float]] = []
    channels: list[tuple[str, ...]] = []
    end_sites: dict[int, list[float]] = {}
    # stack entries: joint index, or -2 for an End Site block
    stack: list[int] = []
    pending: tuple[str, int] | None = None  # a ROOT/JOINT/End Site seen, waiting for its '{'
    seen_hierarchy = False
    closed_roots = 0
    last_line = 0

    def err(msg: str, line: int) -> BVHError:
        return BVHError(msg, source, f"line {line}")

    for lineno, raw in enumerate(header.split("\n"), start=1):
        last_line = lineno
        line = raw.strip()
        if not line:
            continue
        # Braces may share a line with other words ("JOINT Hips {", "}}").
        words = line.replace("{", " { ").replace("}", " } ").split()
        i = 0
        while i < len(words):
            w = words[i]
            if not seen_hierarchy:
                if w != "HIERARCHY":
                    raise err(f"expected HIERARCHY, found {w!r}", lineno)
                seen_hierarchy = True
                i += 1
                continue
            if w in ("ROOT", "JOINT"):
                rest = [x for x in words[i + 1:] if x != "{"]
                name = " ".join(rest).strip()
                if not name:
                    raise err(f"{w} without a name", lineno)
                if w == "JOINT" and not stack:
                    raise err("JOINT outside any ROOT", lineno)
                if w == "ROOT" and stack:
                    raise err("ROOT inside another joint (missing '}')", lineno)
                if name in names:
                    raise err(f"joint name {name!r} used twice", lineno)
                pending = (name, lineno)
                names.append(name)
                parents.append(stack[-1] if stack else -1)
                offsets.append([])
                channels.append(())
                i = len(words) - (1 if words[-1] == "{" else 0)
                continue
            if w == "End":
                if i + 1 >= len(words) or words[i + 1] != "Site":
                    raise err("expected 'End Site'", lineno)
                if not stack or stack[-1] < 0:
                    raise err("End Site outside a joint", lineno)
                pending = ("<end>", lineno)
                i += 2
                continue
            if w == "{":
                if pending is None:
                    raise err("unexpected '{'", lineno)
                stack.append(-2 if pending[0] == "<end>" else len(names) - 1)
                if pending[0] == "<end>":
                    end_sites[stack[-2]] = []
                pending = None
                i += 1
                continue
            if w == "}":
                if not stack:
                    raise err("unexpected '}'", lineno)
                top = stack.pop()
                if top >= 0 and len(offsets[top]) != 3:
                    raise err(f"joint {names[top]!r} has no OFFSET", lineno)
                if top == -2 and len(end_sites[stack[-1]]) != 3:
                    raise err("End Site has no OFFSET", lineno)
                if not stack:
                    closed_roots += 1
                i += 1
                continue
            if w == "OFFSET":
                vals = words[i + 1: i + 4]
                if not stack or pending is not None:
                    raise err("OFFSET outside a joint block", lineno)
                try:
                    off = [float(v) for v in vals]
                except ValueError:
                    off = []
                if len(off) != 3 or not np.all(np.isfinite(off)):
                    raise err(f"OFFSET needs three numbers, found {' '.join(vals)!r}", lineno)
                if scale is not None and max(abs(v) for v in off) * scale > MAX_TRANSLATION_M:
                    raise err(f"OFFSET {' '.join(vals)!r} is out of range (at most {MAX_TRANSLATION_M:g} m)", lineno)
                if stack[-1] == -2:
                    end_sites[stack[-2]] = off
                else:
                    offsets[stack[-1]] = off
                i += 4
                continue
            if w == "CHANNELS":
                if not stack or stack[-1] < 0 or pending is not None:
                    raise err("CHANNELS outside a joint block", lineno)
                try:
                    n = int(words[i + 1])
                except (IndexError, ValueError):
                    raise err("CHANNELS needs a count", lineno) from None
                chans = words[i + 2: i + 2 + n]
                if len(chans) != n:
                    raise err(f"CHANNELS {n} lists {len(chans)} channels", lineno)
                bad = [c for c in chans if c not in _VALID_CHANNELS]
                if bad:
                    raise err(f"unknown channel {bad[0]!r}", lineno)
                if len(set(chans)) != len(chans):
                    raise err("a channel is listed twice", lineno)
                channels[stack[-1]] = tuple(chans)
                i += 2 + n
                continue
            raise err(f"unexpected {w!r} in HIERARCHY", lineno)
    if not seen_hierarchy:
        raise BVHError("no HIERARCHY section", source, "line 1")
    if stack or pending is not None:
        open_name = names[stack[-1]] if stack and stack[-1] >= 0 else "End Site"
        raise BVHError(f"hierarchy does not close: block of {open_name!r} still open before MOTION", source,
                       f"line {last_line}")
    if not names:
        raise BVHError("hierarchy has no joints", source, f"line {last_line}")
    return names, parents, offsets, channels, end_sites


def _parse_frames(body: bytes, num_frames: int, num_channels: int, source: str, first_line: int) -> np.ndarray:
    """[F, C] floats of a whole MOTION block at once (what _MotionBody does a block at a time)."""
    try:
        values = np.loadtxt(io.BytesIO(body), dtype=np.float64, ndmin=2, comments=None)
    except ValueError:
        values = None
    if values is None or values.shape != (num_frames, num_channels) or not np.isfinite(values).all():
        _diagnose(body, num_frames, np.full(num_channels, np.inf), source, first_line)
        raise BVHError("MOTION data could not be read as numbers", source, f"line {first_line}")
    return values


def _diagnose(body: bytes, num_frames: int, limits: np.ndarray, source: str, first_line: int) -> None:
    """Raise the BVHError that says where the MOTION block goes wrong (vectorised, error path only);
    `limits`: the largest magnitude each channel may hold, in the file's units."""
    num_channels = len(limits)
    buf = np.frombuffer(body, dtype=np.uint8)
    # A token starts where a non-space follows a space (or the start); its line is the number of
    # newlines before it.
    space = buf <= 32  # space, tab, CR, LF, VT, FF (and other control bytes, which no number holds)
    starts = np.flatnonzero(~space & np.concatenate(([True], space[:-1]))) if buf.size else np.zeros(0, np.int64)
    newlines = np.flatnonzero(buf == 10)
    token_lines = np.searchsorted(newlines, starts)  # 0-based line index within body
    counts = np.bincount(token_lines, minlength=newlines.size + 1)
    data_lines = np.flatnonzero(counts)  # lines that hold any token (blank lines are tolerated)
    if data_lines.size < num_frames:
        where = first_line + (int(data_lines[-1]) + 1 if data_lines.size else 0)
        raise BVHError(f"truncated: 'Frames: {num_frames}' but only {data_lines.size} frames of data", source,
                       f"line {where}")
    if data_lines.size > num_frames:
        raise BVHError(f"'Frames: {num_frames}' but more data follows", source,
                       f"line {first_line + int(data_lines[num_frames])}")
    wrong = np.flatnonzero(counts[data_lines] != num_channels)
    if wrong.size:
        line = int(data_lines[wrong[0]])
        raise BVHError(f"frame {wrong[0]} has {counts[line]} values, the hierarchy declares {num_channels} channels",
                       source, f"line {first_line + line}")
    tokens = body.split()
    try:
        values = np.array(tokens, dtype=np.float64)
    except ValueError:
        values = None
    if values is None or not np.isfinite(values).all():
        for k, tok in enumerate(tokens):
            try:
                ok = np.isfinite(float(tok))
            except ValueError:
                ok = False
            if not ok:
                raise BVHError(f"value {tok[:24].decode(errors='replace')!r} is not a finite number", source,
                               f"line {first_line + int(token_lines[k])}")
    if values is not None and num_channels:
        over = np.flatnonzero(~(np.abs(values) <= np.tile(limits, len(values) // num_channels)))
        if over.size:
            k = int(over[0])
            angle = limits[k % num_channels] == MAX_ANGLE_DEG
            what = f"an angle (at most {MAX_ANGLE_DEG:g} degrees)" if angle else \
                f"a position (at most {MAX_TRANSLATION_M:g} m from the origin)"
            raise BVHError(f"value {tokens[k][:24].decode(errors='replace')!r} is out of range for {what}", source,
                           f"line {first_line + int(token_lines[k])}")


def _channels_to_arrays(skeleton: Skeleton, values: np.ndarray, scale: float) -> tuple[np.ndarray, np.ndarray]:
    """Per-joint local translations [F,J,3] (metres) and quaternions [F,J,4] from the channel table."""
    f, j = values.shape[0], skeleton.num_joints
    translations = np.broadcast_to(skeleton.offsets, (f, j, 3)).copy()
    rotations = np.empty((f, j, 4))
    by_order: dict[str, tuple[list[int], list[list[int]]]] = {}
    col = 0
    for k, chans in enumerate(skeleton.channels):
        rot_cols = []
        for c in chans:
            if c in POSITION_CHANNELS:
                translations[:, k, POSITION_CHANNELS.index(c)] = values[:, col] * scale
            else:
                rot_cols.append(col)
            col += 1
        order = skeleton.rotation_order(k)
        joints, cols = by_order.setdefault(order, ([], []))
        joints.append(k)
        cols.append(rot_cols)
    # One conversion per distinct rotation order, over all frames and joints that share it.
    for order, (joints, cols) in by_order.items():
        if not order:
            rotations[:, joints] = (0.0, 0.0, 0.0, 1.0)
            continue
        ang = values[:, np.array(cols)]  # [F, Jg, k]
        rotations[:, joints] = quat_from_euler(ang, order)
    return translations, rotations


def nominal_fps(frame_time: float) -> float:
    """The frame rate a BVH frame time stands for: files round 1/30 s to 0.0333333, so a rate within
    one part in 10^4 of a whole number (or of an NTSC n*1000/1001 rate) is snapped to it."""
    raw = 1.0 / frame_time
    for cand in (round(raw), round(raw * 1.001) / 1.001):
        if cand > 0 and abs(raw - cand) <= 1e-4 * cand:
            return float(cand)
    return raw


# ---- writing --------------------------------------------------------------------------------------
def format_bvh(motion: Motion, units: str = "cm", precision: int = 12) -> str:
    """The BVH text of a Motion in `units`, with the skeleton's own channels and rotation orders."""
    scale = metres_per_unit(units)
    sk = motion.skeleton
    out = io.StringIO()
    out.write("HIERARCHY\n")
    children: dict[int, list[int]] = {}
    for k, p in enumerate(sk.parents):
        children.setdefault(int(p), []).append(k)

    def num(v: float) -> str:
        return f"{v / scale:.{precision}g}"

    written: list[int] = []  # the file's joint order (depth first), which the MOTION columns must follow

    def write_joint(k: int, depth: int) -> None:
        written.append(k)
        pad = "\t" * depth
        out.write(f"{pad}{'ROOT' if sk.parents[k] < 0 else 'JOINT'} {sk.names[k]}\n{pad}{{\n")
        out.write(f"{pad}\tOFFSET {' '.join(num(v) for v in sk.offsets[k])}\n")
        out.write(f"{pad}\tCHANNELS {len(sk.channels[k])}{''.join(' ' + c for c in sk.channels[k])}\n")
        for c in children.get(k, []):
            write_joint(c, depth + 1)
        if k in sk.end_sites:
            out.write(f"{pad}\tEnd Site\n{pad}\t{{\n")
            out.write(f"{pad}\t\tOFFSET {' '.join(num(v) for v in sk.end_sites[k])}\n{pad}\t}}\n")
        out.write(f"{pad}}}\n")

    for root in children.get(-1, []):
        write_joint(root, 0)
    out.write(f"MOTION\nFrames: {motion.num_frames}\nFrame Time: {1.0 / motion.fps:.{precision}g}\n")
    table = channel_table(motion, units, joint_order=written)
    np.savetxt(out, table, fmt=f"%.{precision}g", delimiter=" ")
    return out.getvalue()


def channel_table(motion: Motion, units: str = "cm", joint_order: list[int] | None = None) -> np.ndarray:
    """[F, C] channel values (BVH units, degrees), joint by joint in `joint_order` (default: the
    skeleton's order), each joint's channels in its own order."""
    scale = metres_per_unit(units)
    sk = motion.skeleton
    cols = []
    for k in range(sk.num_joints) if joint_order is None else joint_order:
        chans = sk.channels[k]
        order = sk.rotation_order(k)
        euler = euler_from_quat(motion.rotations[:, k], order, unwrap=True) if order else None
        r = 0
        for c in chans:
            if c in POSITION_CHANNELS:
                cols.append(motion.translations[:, k, POSITION_CHANNELS.index(c)] / scale)
            else:
                cols.append(euler[:, r])
                r += 1
    return np.stack(cols, axis=1) if cols else np.zeros((motion.num_frames, 0))


def write_bvh(motion: Motion, path: str | os.PathLike, units: str = "cm") -> Path:
    """Write a Motion as BVH (atomically) in `units`; returns the path."""
    text = format_bvh(motion, units)
    path = Path(path)
    with atomic_path(path) as tmp:
        tmp.write_text(text)
    return path

"""Images through OpenImageIO: PNG frames (8-bit sRGB), EXR frames (linear, half, with alpha and depth),
animated GIFs, all carrying the render's facts (source, variant, weight, frame...) in their metadata.

Metadata: every key of `meta` is written as an `impress:<key>` attribute (typed in EXR, text in PNG,
which can only hold text), and the whole dict once more as JSON in `impress:meta`, which `read_meta`
reads back exactly. Every file is written beside its destination and renamed into place.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from impress.atomic import atomic_path
from impress.errors import InputError

PREFIX = "impress:"
GAMMA = 2.2  # pyrender's fragment shader writes pow(linear, 1/2.2); EXR frames undo exactly that


def to_linear(rgb8: np.ndarray) -> np.ndarray:
    """8-bit display colours from pyrender -> linear float32 (inverse of its 1/2.2 gamma)."""
    return np.power(np.asarray(rgb8, dtype=np.float32) / 255.0, GAMMA, dtype=np.float32)


def _oiio():
    import OpenImageIO as oiio

    return oiio


def _set_meta(spec, meta: Mapping[str, Any] | None, typed: bool) -> None:
    if not meta:
        return
    clean = {str(k): _jsonable(v) for k, v in meta.items()}
    for key, value in clean.items():
        if typed and isinstance(value, bool):
            spec.attribute(PREFIX + key, int(value))
        elif typed and isinstance(value, (int, float, str)):
            spec.attribute(PREFIX + key, value)
        else:
            spec.attribute(PREFIX + key, value if isinstance(value, str) else json.dumps(value))
    spec.attribute(PREFIX + "meta", json.dumps(clean, sort_keys=True))


def _jsonable(v: Any) -> Any:
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, os.PathLike):
        return os.fspath(v)
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    return v


def _write(path: Path, spec, pixels: np.ndarray) -> Path:
    oiio = _oiio()
    with atomic_path(path) as tmp:
        out = oiio.ImageOutput.create(str(tmp))
        if out is None:
            raise OSError(f"{path}: OpenImageIO cannot write this format: {oiio.geterror()}")
        if not out.open(str(tmp), spec) or not out.write_image(pixels):
            err = out.geterror()
            out.close()
            raise OSError(f"{path}: {err}")
        out.close()
    return path


def write_png(path: str | os.PathLike, pixels: np.ndarray, meta: Mapping[str, Any] | None = None,
              *, compression: int = 3) -> Path:
    """Write [H,W,C] uint8 (C = 1, 3 or 4) as PNG with `meta`; zlib level `compression` (1 fast, 9 small)."""
    oiio = _oiio()
    px = np.ascontiguousarray(pixels, dtype=np.uint8)
    if px.ndim == 2:
        px = px[..., None]
    spec = oiio.ImageSpec(px.shape[1], px.shape[0], px.shape[2], oiio.UINT8)
    spec.attribute("png:compressionLevel", int(compression))
    spec.attribute("oiio:ColorSpace", "sRGB")
    _set_meta(spec, meta, typed=False)
    return _write(Path(path), spec, px)


def write_exr(path: str | os.PathLike, rgba: np.ndarray, depth: np.ndarray | None = None,
              meta: Mapping[str, Any] | None = None, *, world_to_camera: np.ndarray | None = None) -> Path:
    """Write linear [H,W,3|4] float colour as half-float EXR (zip), with an optional float Z channel
    (camera depth, metres; 0 where nothing was hit), `meta`, and the standard worldToCamera matrix."""
    oiio = _oiio()
    px = np.asarray(rgba, dtype=np.float32)
    names = ["R", "G", "B", "A"][: px.shape[2]]
    formats = [oiio.HALF] * len(names)
    if depth is not None:
        px = np.concatenate([px, np.asarray(depth, dtype=np.float32)[..., None]], axis=-1)
        names.append("Z")
        formats.append(oiio.FLOAT)
    spec = oiio.ImageSpec(px.shape[1], px.shape[0], px.shape[2], oiio.HALF)
    spec.channelnames = tuple(names)
    spec.channelformats = tuple(formats)
    if "A" in names:
        spec.alpha_channel = names.index("A")
    if depth is not None:
        spec.z_channel = names.index("Z")
    spec.attribute("compression", "zip")
    spec.attribute("oiio:ColorSpace", "lin_rec709")
    if world_to_camera is not None:
        # OpenEXR stores row vectors: the transpose of our column-vector matrix.
        spec.attribute("worldToCamera", oiio.TypeMatrix, tuple(np.asarray(world_to_camera, float).T.ravel()))
    _set_meta(spec, meta, typed=True)
    return _write(Path(path), spec, np.ascontiguousarray(px))


def read_image(path: str | os.PathLike) -> tuple[np.ndarray, dict[str, Any]]:
    """Pixels as float32 [H,W,C] (0..1 for 8-bit files) and the file's `impress` metadata."""
    oiio = _oiio()
    inp = oiio.ImageInput.open(str(path))
    if inp is None:
        raise InputError(f"cannot read image: {oiio.geterror().strip() or 'unknown format'}", path)
    try:
        px = inp.read_image(oiio.FLOAT)
        meta = _meta_of(inp.spec())
    finally:
        inp.close()
    if px is None:
        raise InputError("cannot decode image", path)
    return np.asarray(px).reshape(inp.spec().height, inp.spec().width, -1), meta


def read_meta(path: str | os.PathLike) -> dict[str, Any]:
    """The `impress` metadata dict of an image written by this module (without reading its pixels)."""
    oiio = _oiio()
    inp = oiio.ImageInput.open(str(path))
    if inp is None:
        raise InputError(f"cannot read image: {oiio.geterror().strip() or 'unknown format'}", path)
    try:
        return _meta_of(inp.spec())
    finally:
        inp.close()


def _meta_of(spec) -> dict[str, Any]:
    blob = spec.getattribute(PREFIX + "meta")
    if blob:
        return json.loads(blob)
    return {a.name[len(PREFIX):]: a.value for a in spec.extra_attribs if a.name.startswith(PREFIX)}


def write_gif(path: str | os.PathLike, frames: Sequence[np.ndarray], fps: float = 12.0,
              meta: Mapping[str, Any] | None = None, *, delays_cs: Sequence[int] | None = None) -> Path:
    """An animated, looping GIF of [H,W,3] uint8 frames at `fps` (OpenImageIO's GIF writer), or with
    each frame's own delay in hundredths of a second (`delays_cs`, e.g. impress.render.tempo's: OIIO
    writes one delay for all frames, so they are set in the file's graphic control blocks after)."""
    oiio = _oiio()
    if not len(frames):
        raise ValueError("an animation needs at least one frame")
    if delays_cs is not None and (len(delays_cs) != len(frames) or min(delays_cs) < 1 or max(delays_cs) > 65535):
        raise ValueError("delays_cs needs one delay of 1..65535 hundredths per frame")
    h, w = frames[0].shape[:2]
    spec = oiio.ImageSpec(w, h, 3, oiio.UINT8)
    spec.attribute("oiio:Movie", 1)
    spec.attribute("FramesPerSecond", oiio.TypeRational, (max(1, int(round(fps * 100))), 100))
    spec.attribute("gif:LoopCount", 0)
    _set_meta(spec, meta, typed=False)
    path = Path(path)
    with atomic_path(path) as tmp:
        out = oiio.ImageOutput.create(str(tmp))
        for k, f in enumerate(frames):
            mode = "create" if k == 0 else "appendsubimage"
            if not out.open(str(tmp), spec, mode) or not out.write_image(np.ascontiguousarray(f[..., :3])):
                err = out.geterror()
                out.close()
                raise OSError(f"{path}: {err}")
        out.close()
        if delays_cs is not None:
            data = bytearray(tmp.read_bytes())
            blocks = _gif_delay_offsets(data, path)
            if len(blocks) != len(frames):
                raise OSError(f"{path}: {len(blocks)} frame delays written for {len(frames)} frames")
            for at, d in zip(blocks, delays_cs, strict=True):
                data[at:at + 2] = int(d).to_bytes(2, "little")
            tmp.write_bytes(bytes(data))
    return path


def gif_delays(path: str | os.PathLike) -> list[int]:
    """Each frame's delay of an animated GIF, hundredths of a second (0 for a frame without one)."""
    data = Path(path).read_bytes()
    return [int.from_bytes(data[at:at + 2], "little") if at >= 0 else 0 for at in _gif_delay_offsets(data, path)]


def _gif_delay_offsets(data: bytes | bytearray, path: str | os.PathLike) -> list[int]:
    """Byte offset of each image's delay in a GIF (its graphic control extension's), -1 where an image
    has none: the file's blocks walked as GIF89a lays them out (header, screen descriptor and colour
    table; extensions and images, each of sub-blocks; the trailer)."""

    def bad(what: str) -> InputError:
        return InputError(f"not a GIF this can read ({what})", path)

    if data[:6] not in (b"GIF87a", b"GIF89a") or len(data) < 13:
        raise bad("no GIF header")
    pos = 13 + (3 * (2 << (data[10] & 7)) if data[10] & 0x80 else 0)
    out: list[int] = []
    pending = -1

    def skip_sub_blocks(pos: int) -> int:
        while True:
            if pos >= len(data):
                raise bad("truncated")
            size = data[pos]
            pos += 1
            if size == 0:
                return pos
            pos += size

    while pos < len(data):
        kind = data[pos]
        if kind == 0x21:  # extension: label, sub-blocks
            if pos + 1 >= len(data):
                raise bad("truncated")
            if data[pos + 1] == 0xF9:  # graphic control: size 4, packed, delay (2 bytes), transparent index
                pending = pos + 4
            pos = skip_sub_blocks(pos + 2)
        elif kind == 0x2C:  # image: descriptor, local colour table, LZW code size, sub-blocks
            if pos + 10 > len(data):
                raise bad("truncated")
            flags = data[pos + 9]
            pos += 10 + (3 * (2 << (flags & 7)) if flags & 0x80 else 0) + 1
            pos = skip_sub_blocks(pos)
            out.append(pending)
            pending = -1
        elif kind == 0x3B:  # trailer
            break
        else:
            raise bad(f"unknown block 0x{kind:02x} at byte {pos}")
    return out


def gif_frame_count(path: str | os.PathLike) -> int:
    """Number of frames (subimages) in an animated image."""
    oiio = _oiio()
    inp = oiio.ImageInput.open(str(path))
    if inp is None:
        raise InputError(f"cannot read image: {oiio.geterror().strip()}", path)
    n = 0
    while inp.seek_subimage(n, 0):
        n += 1
    inp.close()
    return n

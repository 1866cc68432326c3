"""Every variant's review sequence (frames at the motion's own time, impress.render.tempo): the library's
own renders when it made them, else rendered once into the review folder and reused.

    media = review_sequences(read_library("walker/"), "walker/review")
    media["sad_p100"].frame_path(42), media["sad_p100"].fps, media["sad_p100"].frames   # ..., 30.0, 150

A library built with [render] (tempo, the default) has them under LIBRARY_DIR/renders/<variant>/ with
their timing in library.json. For the others (a library built without renders, or with N-step
turntables, or when another frame rate or camera is asked for), they are rendered into
REVIEW_DIR/sequences/<variant>/ (frame_NNNN.png, sequence.json: the timing and what they were made
from) with the preview REVIEW_DIR/sequences/<variant>.gif, in a temporary folder renamed into place;
a later call reuses them while the layer, the size, the frame rate and the camera are the same.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from impress.atomic import write_text_atomic
from impress.batch.manifest import Library, Variant
from impress.errors import InputError

SEQUENCE_FILE = "sequence.json"
FORMAT = "impress-sequence/1"


@dataclass(frozen=True)
class VariantSequence:
    """A variant's review frames: dir/frame_0000.png .. frame_{frames-1}.png at fps, and its preview."""

    variant: str
    dir: Path
    frames: int
    fps: float
    cycles: int | None
    loop: bool
    camera: str
    follow: bool
    preview: Path | None
    source: str  # "library" (LIBRARY_DIR/renders) or "review" (rendered into the review folder)

    @property
    def duration_s(self) -> float:
        return self.frames / self.fps

    def frame_path(self, k: int) -> Path:
        return self.dir / f"frame_{k:04d}.png"

    def facts(self) -> dict[str, Any]:
        return {"frames": self.frames, "fps": self.fps, "duration_s": round(self.duration_s, 6),
                "cycles": self.cycles, "loop": self.loop, "camera": self.camera, "follow": self.follow}


def review_sequences(lib: Library, review_dir: str | os.PathLike, *, size: tuple[int, int] = (256, 256),
                     fps: float | None = None, camera: str | None = None, follow: bool | None = None,
                     variants: Iterable[str] | None = None, render: bool = True) -> dict[str, VariantSequence]:
    """{variant: its sequence} for `variants` (default all). fps, camera, follow: what to ask for (None:
    whatever the library rendered; where it rendered none: the motion's own rate, an orbit, following,
    at `size`). render=False: only those already on disk (the others are left out)."""
    from impress.render.tempo import check_camera

    want_camera = check_camera(camera) if camera is not None else None
    review_dir = Path(review_dir)
    names = list(variants) if variants is not None else [v.name for v in lib.variants]
    out: dict[str, VariantSequence] = {}
    todo: list[Variant] = []
    for name in names:
        v = lib.variant(name)
        if v is None:
            raise InputError(f"no variant {name!r} in the library", lib.path)
        seq = _from_library(lib, v, fps, want_camera, follow)
        if seq is None:
            seq = _from_review(lib, v, review_dir, size, fps, want_camera, follow)
        if seq is not None:
            out[name] = seq
        else:
            todo.append(v)
    if todo and render:
        from impress.render import gl

        gl.shared_renderer(*size)  # a GL context first: without one, fail before writing anything
        for v in todo:
            out[v.name] = _render(lib, v, review_dir, size, fps, want_camera or "orbit",
                                  True if follow is None else follow)
    return {n: out[n] for n in names if n in out}


def _from_library(lib: Library, v: Variant, fps, camera, follow) -> VariantSequence | None:
    r = v.info.get("renders")
    if not isinstance(r, dict) or r.get("fps") is None or not r.get("frames"):
        return None  # not rendered, or an N-step turntable
    if (fps is not None and float(r["fps"]) != float(fps)) or (camera is not None and r.get("camera") != camera) \
            or (follow is not None and bool(r.get("follow", True)) != follow):
        return None
    frames = [lib.dir / f for f in r["frames"]]
    if not (frames[0].is_file() and frames[-1].is_file()):
        return None
    gif = lib.dir / r["gif"] if r.get("gif") else None
    return VariantSequence(v.name, frames[0].parent, len(frames), float(r["fps"]), r.get("cycles"),
                           bool(r.get("loop", False)), str(r.get("camera", "orbit")), bool(r.get("follow", True)),
                           gif if gif is not None and gif.is_file() else None, "library")


def figure_of(lib: Library, v: Variant, motion: Any = None) -> tuple[Any, list]:
    """What a variant's pictures show: on a library with a character, the variant retargeted onto it and
    the character's skinned meshes; else the variant's own motion (`motion`, when already read) as
    capsules."""
    layer = v.info.get("character_layer")
    if layer:
        from impress.render.source import load_render_scene

        shown, _, skins = load_render_scene(lib.dir / layer)
        return shown, skins
    if motion is None:
        from impress.usd.skel import read_capture_layer

        motion = read_capture_layer(lib.layer_path(v))
    return motion, []


def _shown_layer(lib: Library, v: Variant) -> str:
    return str(v.info.get("character_layer") or v.layer)


def _made_from(lib: Library, v: Variant, size, fps, camera, follow) -> dict[str, Any]:
    layer = _shown_layer(lib, v)
    st = (lib.dir / layer).stat()
    return {"layer": layer, "sha256": v.info.get("sha256"), "bytes": st.st_size, "mtime_ns": st.st_mtime_ns,
            "size": list(size), "fps": fps, "camera": camera, "follow": follow}


def _from_review(lib: Library, v: Variant, review_dir: Path, size, fps, camera, follow) -> VariantSequence | None:
    folder = review_dir / "sequences" / v.name
    try:
        doc = json.loads((folder / SEQUENCE_FILE).read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        return None
    made = doc.get("made_from", {})
    asked = _made_from(lib, v, size, fps, camera or "orbit", True if follow is None else follow)
    if any(made.get(k) != x for k, x in asked.items()):
        return None
    return _sequence(v.name, folder, doc, "review")


def _sequence(name: str, folder: Path, doc: dict, source: str) -> VariantSequence | None:
    n = int(doc.get("frames", 0))
    if n < 1 or not (folder / f"frame_{n - 1:04d}.png").is_file():
        return None
    gif = folder.parent / f"{name}.gif"
    return VariantSequence(name, folder, n, float(doc["fps"]), doc.get("cycles"), bool(doc.get("loop")),
                           str(doc.get("camera", "orbit")), bool(doc.get("follow", True)),
                           gif if gif.is_file() else None, source)


def _render(lib: Library, v: Variant, review_dir: Path, size, fps, camera: str, follow: bool) -> VariantSequence:
    from impress.render.turntable import render_sequence

    if not (lib.dir / _shown_layer(lib, v)).is_file():
        raise InputError(f"variant {v.name!r}: no layer {_shown_layer(lib, v)}", lib.path, "variants")
    motion, skins = figure_of(lib, v)
    parent = review_dir / "sequences"
    parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{v.name}.", dir=parent))
    meta = {"library": lib.name, "variant": v.name, "impressions": v.impressions, "weights": v.weights,
            "source": _shown_layer(lib, v)}
    try:
        seq = render_sequence(motion, tmp / "frames", fps=fps, fundamental_hz=v.info.get("fundamental_hz"),
                              camera=camera, follow=follow, size=size, meta=meta, preview=tmp / "preview.gif",
                              skins=skins)
        doc = {"format": FORMAT, "variant": v.name, **seq.facts(),
               "made_from": _made_from(lib, v, size, fps, camera, follow)}
        write_text_atomic(tmp / "frames" / SEQUENCE_FILE, json.dumps(doc, indent=1) + "\n")
        final = parent / v.name
        if final.exists():
            shutil.rmtree(final)
        os.replace(tmp / "frames", final)
        os.replace(tmp / "preview.gif", parent / f"{v.name}.gif")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    out = _sequence(v.name, final, doc, "review")
    assert out is not None
    return out

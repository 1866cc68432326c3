"""batch: impression-variant libraries, built as a task graph on Dask.

    from impress.batch import build_library
    build_library("walker.toml", "lib/")        # -> lib/walker.usda (+ variants/, renders/, review/, library.json)

Modules: spec (the TOML library spec, checked before any work), inputs (the spec's inputs loaded,
analysed and checked for blending, before any work), manifest (library.json: written and read there
only), graph (the tasks and how they run on Dask or serially), store (content-addressed records of
finished work, the folder lock), progress (the progress line), library (build_library: plan, run,
asset root, library.json, the failure report).
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

DEMO_SPEC = Path(__file__).resolve().parents[1] / "data" / "library" / "walker.toml"  # package data


def demo_spec(out_dir: str | Path | None = None, *, fps: int | None = None, size: int | None = None) -> Path:
    """The demo library's spec: the bundled Bandai walks (impress/data/bvh/bandai), normal as the standard,
    sad / happy / angry / tired as impressions at -0.5, 0.5, 1.0, 1.5, two mixes, renders for review,
    and the data's license copied into the library. With out_dir, a copy is written there as
    walker.toml (its paths made absolute, so it works from anywhere) and that copy is returned; fps and
    size (pixels, square) then replace the review renders' rate and size in the copy (a quicker demo)."""
    if out_dir is None:
        return DEMO_SPEC
    from impress.atomic import write_text_atomic

    base = DEMO_SPEC.parent
    text = DEMO_SPEC.read_text().replace('"../', f'"{base.parent.as_posix()}/')
    if fps is not None:  # the bundled spec's only `fps` and `size` keys are its [render] table's
        text = re.sub(r"(?m)^fps = .*$", f"fps = {int(fps)}", text)
    if size is not None:
        text = re.sub(r"(?m)^size = .*$", f"size = [{int(size)}, {int(size)}]", text)
    dest = Path(out_dir) / DEMO_SPEC.name
    write_text_atomic(dest, text)
    return dest


def build_demo_library(out_dir: str | Path, *, fps: int | None = None, size: int | None = None, **kw: Any) -> Path:
    """Build the demo library into out_dir (keywords as build_library: workers, render, ...); returns the
    asset root's path. fps, size: the review renders' rate and square size instead of the spec's (15, 256);
    the spec used is then written into out_dir as walker.toml."""
    from impress.batch.library import build_library

    spec = demo_spec() if fps is None and size is None else demo_spec(out_dir, fps=fps, size=size)
    return build_library(spec, out_dir, **kw)


def build_library(*args: Any, **kw: Any) -> Path:
    """impress.batch.library.build_library (imported lazily: `import impress.batch` stays light)."""
    from impress.batch.library import build_library as build

    return build(*args, **kw)


__all__ = ["build_demo_library", "build_library", "demo_spec"]

"""Any motion file to a Motion: a BVH file (lengths in the given units) or a USD capture layer. USD is a
first-class input: every stage that takes a motion takes either, through this one function."""

from __future__ import annotations

import os
from pathlib import Path

from impress.errors import InputError
from impress.formats.bvh import read_bvh
from impress.motion import Motion
from impress.units import metres_per_unit

USD_SUFFIXES = (".usd", ".usda", ".usdc", ".usdz")


def load_motion(path: str | os.PathLike, units: str = "cm", root_path: str | None = None) -> Motion:
    """A BVH file (lengths in `units`) or a USD capture layer, as a Motion in metres."""
    path = Path(path)
    metres_per_unit(units)  # reject an unknown unit before touching the file
    if path.is_dir():
        raise InputError("is a folder; a take folder needs --calibration (impress ingest TAKE --calibration CAL)",
                         path)
    if not path.exists():
        raise InputError("no such file", path)
    suffix = path.suffix.lower()
    if suffix == ".bvh":
        return read_bvh(path, units=units)
    if suffix in USD_SUFFIXES:
        from impress.usd.skel import read_capture_layer  # USD loads only for a USD input

        return read_capture_layer(path, root_path=root_path)
    raise InputError(f"unknown motion format {suffix or '(no extension)'!r}; expected .bvh or .usd/.usda/.usdc", path)

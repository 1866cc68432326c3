"""Where the real motion capture lives: the package's own bundled copies (`impress/data`, shipped in
the wheel, with their licenses), and, in a checkout that has it beside it, the larger ../shared/data
(same sub-paths, more files), which the tests prefer."""

from __future__ import annotations

from pathlib import Path

PACKAGE_DATA = Path(__file__).resolve().parent / "data"
_CHECKOUT = Path(__file__).resolve().parents[2]  # pipeline/impress/ -> the checkout, in a source tree


def shared_data() -> Path | None:
    """../shared/data beside a source checkout, or None (an installed wheel, a checkout without it)."""
    shared = _CHECKOUT.parent / "shared" / "data"
    return shared if (_CHECKOUT / "pyproject.toml").is_file() and shared.is_dir() else None


def data_dirs() -> list[Path]:
    """Candidate data folders, best first (each may hold bvh/bandai, bvh/cmu, characters/...)."""
    return [p for p in (shared_data(), PACKAGE_DATA) if p is not None and p.is_dir()]


def bvh_dirs() -> list[Path]:
    """Candidate BVH folders, best first (each holds bandai/ and cmu/)."""
    return [d / "bvh" for d in data_dirs() if (d / "bvh").is_dir()]


def data_file(relpath: str) -> Path:
    """A real data file by its path under data/ (e.g. 'bvh/cmu/131_01.bvh'), from the best folder
    that has it."""
    for base in data_dirs():
        if (base / relpath).is_file():
            return base / relpath
    raise FileNotFoundError(f"no copy of {relpath} under {', '.join(map(str, data_dirs())) or 'any data folder'}")


def bvh_file(relpath: str) -> Path:
    """A real BVH file by its path under data/bvh (e.g. 'bandai/dataset-1_walk_normal_001.bvh')."""
    return data_file(f"bvh/{relpath}")


def character_file(relpath: str = "CesiumMan/CesiumMan.gltf") -> Path:
    """A real character by its path under data/characters (default Khronos' CesiumMan, CC BY 4.0)."""
    return data_file(f"characters/{relpath}")


def all_bvh_files() -> list[Path]:
    """Every real BVH available (the shared set when present, else the bundled one)."""
    dirs = bvh_dirs()
    return sorted(dirs[0].glob("*/*.bvh")) if dirs else []


def bundled_licenses() -> list[Path]:
    """The license files of the package's bundled data (what `impress demo` prints)."""
    return sorted(p for p in PACKAGE_DATA.rglob("LICENSE*") if p.is_file())

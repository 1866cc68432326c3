"""Where the real motion capture lives: ../shared/data when the checkout has it, else the bundled
copies in tests/data (same sub-paths, fewer files)."""

from __future__ import annotations

from pathlib import Path

_ROOT = Path(__file__).resolve().parent.parent


def bvh_dirs() -> list[Path]:
    """Candidate BVH folders, best first (each holds bandai/ and cmu/)."""
    return [p for p in (_ROOT.parent / "shared" / "data" / "bvh", _ROOT / "tests" / "data" / "bvh") if p.is_dir()]


def bvh_file(relpath: str) -> Path:
    """A real BVH file by its path under data/bvh (e.g. 'bandai/dataset-1_walk_normal_001.bvh')."""
    for base in bvh_dirs():
        if (base / relpath).is_file():
            return base / relpath
    raise FileNotFoundError(f"no copy of {relpath} under {', '.join(map(str, bvh_dirs())) or 'any data folder'}")


def all_bvh_files() -> list[Path]:
    """Every real BVH available (the shared set when present, else the bundled one)."""
    dirs = bvh_dirs()
    return sorted(dirs[0].glob("*/*.bvh")) if dirs else []

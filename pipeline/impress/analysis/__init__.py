"""Impression analysis: the kinematic features of every motion and variant, and how they move with the
weight (the paper's question: which kinematic features carry an impression), with observers' ratings
joined in (impress.analysis.ratings, from the review database impress.analysis.reviewdb).

    features_of(motion) -> {column: value}            one Motion (impress.analysis.features)
    analyze_paths(paths) -> rows                      BVH, capture/impression layers, asset roots, libraries
    write_table(rows, "features.csv")                 CSV + JSON beside it, atomic (impress.analysis.table)
    plot_features_vs_weight(rows, features, "f.png")  one line per impression (impress.analysis.plots)
    write_library_features(library_dir)              LIBRARY_DIR/features.csv + features.json

The names are imported on first use (`import impress.analysis.reviewdb`, which the review server needs,
loads no feature code and no scipy).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

_EXPORTS = {
    "features_of": "impress.analysis.features",
    "DEFAULT_FEATURES": "impress.analysis.plots",
    "FEET_FEATURES": "impress.analysis.plots",
    "plot_features_vs_weight": "impress.analysis.plots",
    "analyze_asset_root": "impress.analysis.sources",
    "analyze_library": "impress.analysis.sources",
    "analyze_path": "impress.analysis.sources",
    "analyze_paths": "impress.analysis.sources",
    "make_row": "impress.analysis.sources",
    "read_table": "impress.analysis.table",
    "write_table": "impress.analysis.table",
}


def write_library_features(
    library_dir: str | os.PathLike, originals: bool = True, plot: str | os.PathLike | None = None
) -> tuple[Path, Path]:
    """Analyse a library folder (every variant of its asset root, plus its original captures) and write
    LIBRARY_DIR/features.csv and features.json; with `plot`, also the features-against-weight PNG there
    (relative paths are inside the library folder). Returns (csv path, json path)."""
    from impress.analysis.plots import plot_features_vs_weight
    from impress.analysis.sources import analyze_library
    from impress.analysis.table import write_table

    library_dir = Path(library_dir)
    rows = analyze_library(library_dir, originals=originals)
    csv_path, json_path = write_table(rows, library_dir / "features.csv")
    if plot is not None:
        plot_features_vs_weight(rows, None, library_dir / plot, title=library_dir.name)
    assert json_path is not None
    return csv_path, json_path


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        import importlib

        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'impress.analysis' has no attribute {name!r}")


__all__ = sorted([*_EXPORTS, "write_library_features"])

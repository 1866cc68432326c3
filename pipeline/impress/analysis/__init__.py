"""Impression analysis: the kinematic features of every motion and variant, and how they move with the
weight (the paper's question: which kinematic features carry an impression).

    features_of(motion) -> {column: value}            one Motion (impress.analysis.features)
    analyze_paths(paths) -> rows                      BVH, capture/impression layers, asset roots, libraries
    write_table(rows, "features.csv")                 CSV + JSON beside it, atomic (impress.analysis.table)
    plot_features_vs_weight(rows, features, "f.png")  one line per impression (impress.analysis.plots)
    write_library_features(library_dir)              LIBRARY_DIR/features.csv + features.json
"""

from __future__ import annotations

import os
from pathlib import Path

from impress.analysis.features import features_of
from impress.analysis.plots import DEFAULT_FEATURES, FEET_FEATURES, plot_features_vs_weight
from impress.analysis.sources import analyze_asset_root, analyze_library, analyze_path, analyze_paths, make_row
from impress.analysis.table import read_table, write_table


def write_library_features(
    library_dir: str | os.PathLike, originals: bool = True, plot: str | os.PathLike | None = None
) -> tuple[Path, Path]:
    """Analyse a library folder (every variant of its asset root, plus its original captures) and write
    LIBRARY_DIR/features.csv and features.json; with `plot`, also the features-against-weight PNG there
    (relative paths are inside the library folder). Returns (csv path, json path)."""
    library_dir = Path(library_dir)
    rows = analyze_library(library_dir, originals=originals)
    csv_path, json_path = write_table(rows, library_dir / "features.csv")
    if plot is not None:
        plot_features_vs_weight(rows, None, library_dir / plot, title=library_dir.name)
    assert json_path is not None
    return csv_path, json_path


__all__ = [
    "DEFAULT_FEATURES",
    "FEET_FEATURES",
    "analyze_asset_root",
    "analyze_library",
    "analyze_path",
    "analyze_paths",
    "features_of",
    "make_row",
    "plot_features_vs_weight",
    "read_table",
    "write_library_features",
    "write_table",
]

"""`impress analyze`: the one function the CLI calls."""

from __future__ import annotations

import os
from collections.abc import Sequence

from impress.analysis.plots import plot_features_vs_weight
from impress.analysis.sources import analyze_paths
from impress.analysis.table import format_csv, format_json, table_columns, write_table
from impress.analysis.trends import TREND_DOCS, TRENDS_FORMAT, feature_trends, summary_lines


def run_analyze(
    inputs: Sequence[str | os.PathLike],
    output: str | os.PathLike | None = None,
    *,
    as_json: bool = False,
    plot: str | os.PathLike | None = None,
    features: Sequence[str] | None = None,
    units: str = "cm",
    trends: str | os.PathLike | None = None,
) -> str:
    """Analyse every input; write FEATURES.csv + FEATURES.json when `output` is given and the plot when
    `plot` is, and the per-impression feature trends (TRENDS.csv + .json) when `trends` is. Returns what to
    print: the JSON table with `as_json`, else a summary when files were written, else the CSV table."""
    rows = analyze_paths(inputs, units=units)
    if features:
        known = set(table_columns(rows))
        missing = [f for f in features if f not in known]
        if missing:
            from impress.errors import InputError

            raise InputError(f"no feature named {', '.join(missing)} (see the CSV header for the names)", "--feature")
    written = []
    if output is not None:
        written.extend(str(p) for p in write_table(rows, output) if p is not None)
    if plot is not None:
        written.append(str(plot_features_vs_weight(rows, features, plot)))
    lines: list[str] = []
    if trends is not None:
        tr = feature_trends(rows)
        written.extend(str(p) for p in write_table(tr, trends, docs=TREND_DOCS, fmt=TRENDS_FORMAT) if p is not None)
        lines = summary_lines(tr)
    if as_json:
        return format_json(rows).rstrip("\n")
    if written:
        ncol = len(table_columns(rows))
        return "\n".join([f"{len(rows)} rows x {ncol} columns: " + ", ".join(written), *lines])
    return format_csv(rows).rstrip("\n")

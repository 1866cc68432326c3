"""`impress analyze`: the one function the CLI calls."""

from __future__ import annotations

import os
from collections.abc import Sequence

from pipeline.analysis.plots import plot_features_vs_weight
from pipeline.analysis.sources import analyze_paths
from pipeline.analysis.table import format_csv, format_json, table_columns, write_table


def run_analyze(
    inputs: Sequence[str | os.PathLike],
    output: str | os.PathLike | None = None,
    *,
    as_json: bool = False,
    plot: str | os.PathLike | None = None,
    features: Sequence[str] | None = None,
    units: str = "cm",
) -> str:
    """Analyse every input; write FEATURES.csv + FEATURES.json when `output` is given and the plot when
    `plot` is. Returns what to print: the JSON table with `as_json`, else a summary line when files were
    written, else the CSV table."""
    rows = analyze_paths(inputs, units=units)
    if features:
        known = set(table_columns(rows))
        missing = [f for f in features if f not in known]
        if missing:
            from pipeline.errors import InputError

            raise InputError(f"no feature named {', '.join(missing)} (see the CSV header for the names)", "--feature")
    written = []
    if output is not None:
        written.extend(str(p) for p in write_table(rows, output) if p is not None)
    if plot is not None:
        written.append(str(plot_features_vs_weight(rows, features, plot)))
    if as_json:
        return format_json(rows).rstrip("\n")
    if written:
        ncol = len(table_columns(rows))
        return f"{len(rows)} rows x {ncol} columns: " + ", ".join(written)
    return format_csv(rows).rstrip("\n")

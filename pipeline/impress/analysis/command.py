"""`impress analyze`: the one function the CLI calls."""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

from impress.analysis.plots import plot_features_vs_weight
from impress.analysis.ratings import (
    RATING_TREND_DOCS,
    RATING_TRENDS_FORMAT,
    RECORD_DOCS,
    RECORDS_FORMAT,
    is_rating_column,
    join_library_ratings,
    rating_docs,
    rating_records,
    rating_summary_lines,
    rating_trends,
)
from impress.analysis.sources import analyze_path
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
    db: str | os.PathLike | None = None,
    ratings: str | os.PathLike | None = None,
) -> str:
    """Analyse every input; write FEATURES.csv + FEATURES.json when `output` is given and the plot when
    `plot` is, and the per-impression feature trends (TRENDS.csv + .json) when `trends` is. A library
    folder's rows get its observers' ratings (rating:<scale> mean, rating_sd:, rating_n:) from its review
    database (`db`, default LIBRARY_DIR/review.sqlite, when there is one); with ratings, `trends` also
    writes how they go with the features (TRENDS.ratings.csv + .json). `ratings`: write every rating
    itself there (RATINGS.csv + .json: one row per rater, variant and scale, of the library inputs).
    Returns what to print: the JSON
    table with `as_json`, else a summary when files were written, else the CSV table."""
    import impress.batch.manifest as manifest
    from impress.errors import InputError

    rows = []
    records: list[dict] = []
    libraries = 0
    for p in inputs:
        got = analyze_path(p, units=units)
        if Path(p).is_dir() and manifest.is_library(p):
            libraries += 1
            got = join_library_ratings(got, p, db)
            if ratings is not None:
                records.extend(rating_records(p, db) or [])
        rows.extend(got)
    for option, given in (("--db", db), ("--ratings", ratings)):
        if given is not None and not libraries:
            raise InputError(f"{option} is about the review database of a library: give a LIBRARY_DIR input",
                             option)
    if features:
        known = set(table_columns(rows))
        missing = [f for f in features if f not in known]
        if missing:
            raise InputError(f"no feature named {', '.join(missing)} (see the CSV header for the names)", "--feature")
    docs = rating_docs()
    written = []
    if output is not None:
        written.extend(str(p) for p in write_table(rows, output, docs=docs) if p is not None)
    if plot is not None:
        written.append(str(plot_features_vs_weight(rows, features, plot)))
    if ratings is not None:
        written.extend(str(p) for p in write_table(records, ratings, docs=RECORD_DOCS, fmt=RECORDS_FORMAT,
                                                   empty_columns=list(RECORD_DOCS)) if p is not None)
    lines: list[str] = []
    if trends is not None:
        tr = feature_trends(rows)
        written.extend(str(p) for p in write_table(tr, trends, docs=TREND_DOCS, fmt=TRENDS_FORMAT) if p is not None)
        lines = summary_lines(tr)
        if any(is_rating_column(c) for c in table_columns(rows)):
            rt = rating_trends(rows)
            if rt:
                path = Path(trends)
                written.extend(str(p) for p in write_table(rt, path.with_name(path.stem + ".ratings.csv"),
                                                           docs=RATING_TREND_DOCS, fmt=RATING_TRENDS_FORMAT)
                               if p is not None)
                lines += rating_summary_lines(rt)
    if as_json:
        return format_json(rows, docs=docs).rstrip("\n")
    if written:
        ncol = len(table_columns(rows))
        return "\n".join([f"{len(rows)} rows x {ncol} columns: " + ", ".join(written), *lines])
    return format_csv(rows).rstrip("\n")

"""Observers' ratings back in the analysis: per variant, the mean, spread and count of its ratings on each
of the nine impression scales (impress.analysis.reviewdb), joined to its features row; and how the
ratings move with the features (the paper's question: which kinematic features produce which
impressions).

    rows = join_library_ratings(analyze_library("walker/"), "walker/")   # + rating:<scale> columns
    feature_trends(rows)      # rating:<scale> against weight, per impression, like any feature
    rating_trends(rows)       # per scale and feature: Pearson r, Spearman rho, slope over the rated variants
    rating_records("walker/") # every rating itself: one row per rater, variant and scale (a study's data)

Columns: `rating:<scale>` the mean rating (1..7, 4 = neither word), `rating_sd:<scale>` the sample
standard deviation over raters (empty for one rating), `rating_n:<scale>` how many raters. Only ratings
of a variant as it is now count (a rating made before the variant's layer changed is left out).
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from impress.analysis.reviewdb import SCALES, open_existing

MEAN, SD, COUNT = "rating:", "rating_sd:", "rating_n:"
RATING_PREFIXES = (MEAN, SD, COUNT)


def rating_docs() -> dict[str, str]:
    """The features table's descriptions of the rating columns (for its JSON)."""
    out: dict[str, str] = {}
    for s in SCALES:
        scale = f"{s.key} (1 {s.low} .. 7 {s.high}, 4 neither)"
        out[MEAN + s.key] = f"mean rating on the {scale} scale, over raters"
        out[SD + s.key] = f"sample standard deviation of the {s.key} ratings over raters"
        out[COUNT + s.key] = f"number of raters who rated {s.key}"
    return out


def join_ratings(rows: Sequence[Mapping[str, Any]], summary: Mapping[str, Mapping[str, Mapping[str, float]]]
                 ) -> list[dict[str, Any]]:
    """Rows with the rating columns of every scale added to each variant's row (an original capture's
    row, or a variant nobody rated, gets empty means and a count of 0)."""
    out = []
    for row in rows:
        r = dict(row)
        rated = summary.get(str(r.get("variant", ""))) if r.get("kind") != "original" else None
        for s in SCALES:
            cell = (rated or {}).get(s.key)
            r[MEAN + s.key] = float(cell["mean"]) if cell else math.nan
            r[SD + s.key] = float(cell["sd"]) if cell else math.nan
            r[COUNT + s.key] = int(cell["n"]) if cell else 0
        out.append(r)
    return out


def library_summary(library_dir: str | os.PathLike, db: str | os.PathLike | None = None
                    ) -> dict[str, dict[str, dict[str, float]]] | None:
    """The rating summary of the library's variants from its review database (`db`, default
    LIBRARY_DIR/review.sqlite); None when the library has no review database."""
    from impress.batch.manifest import read_library

    lib = read_library(library_dir)
    store = open_existing(db, lib.dir)
    if store is None:
        return None
    try:
        shas = {v.name: str(v.info.get("sha256") or "") for v in lib.variants}
        return store.rating_summary(lib.name, shas)
    finally:
        store.close()


RECORD_DOCS = {
    "input": "the library (its folder as given to impress analyze; its name from the review server)",
    "variant": "the variant rated",
    "kind": "standard | impression | mix ('' for a variant the library no longer has)",
    "impressions": "impression names the variant carries (';'-separated in CSV)",
    "weights": "weight of each impression, parallel to impressions",
    "rater": "who rated (the name the reviewer gave)",
    "scale": "the impression scale (the paper's dimension)",
    "low": "the scale's word at 1",
    "high": "the scale's word at 7",
    "value": "the rating, 1..7 (4 neither word)",
    "current": "1 when the rating was made of the variant as it is now (its layer's sha256), 0 of an earlier build",
    "layer_sha256": "sha256 of the variant's layer the rater saw",
    "updated_at": "when the rater last set it (UTC, ISO 8601)",
}
RECORDS_FORMAT = "impress-ratings/1"


def rating_records(library_dir: str | os.PathLike, db: str | os.PathLike | None = None
                   ) -> list[dict[str, Any]] | None:
    """Every rating of the library's variants in its review database, one row per rater, variant and
    scale (RECORD_DOCS), in the order variant, scale, rater: what a rating study analyses beyond the
    means (agreement between raters, a rater's own scale use). None when it has no review database."""
    from impress.batch.manifest import read_library

    lib = read_library(library_dir)
    store = open_existing(db, lib.dir)
    if store is None:
        return None
    try:
        return records_of(lib, store.ratings(lib.name), str(library_dir))
    finally:
        store.close()


def records_of(lib: Any, stored: Sequence[Mapping[str, Any]], where: str) -> list[dict[str, Any]]:
    """The rows of rating_records from a library (impress.batch.manifest.Library) and its stored ratings
    (ReviewDB.ratings); `where`: the input column (the library folder as given)."""
    scales = {s.key: s for s in SCALES}
    out = []
    for r in stored:
        v = lib.variant(r["variant"])
        sha = str(v.info.get("sha256") or "") if v is not None else None
        s = scales[r["scale"]]
        row: dict[str, Any] = {"input": where, "variant": r["variant"], "kind": v.kind if v else "",
                               "impressions": list(v.impressions) if v else [],
                               "weights": list(v.weights) if v else []}
        for imp, w in zip(row["impressions"], row["weights"], strict=True):
            row[f"weight:{imp}"] = float(w)
        row.update({"rater": r["rater"], "scale": s.key, "low": s.low, "high": s.high, "value": int(r["value"]),
                    "current": sha == r["layer_sha256"],  # as the analysis's means count them
                    "layer_sha256": r["layer_sha256"], "updated_at": r["updated_at"]})
        out.append(row)
    return out


def join_library_ratings(rows: Sequence[Mapping[str, Any]], library_dir: str | os.PathLike,
                         db: str | os.PathLike | None = None) -> list[dict[str, Any]]:
    """The library's rows with its ratings joined (the rows unchanged when it has no review database)."""
    summary = library_summary(library_dir, db)
    return list(rows) if summary is None else join_ratings(rows, summary)


def is_rating_column(name: str) -> bool:
    return name.startswith(RATING_PREFIXES)


RATING_TREND_DOCS = {
    "scale": "the impression scale (the paper's dimension)",
    "words": "its words: at 1 .. at 7",
    "feature": "the feature column (its unit is in its name)",
    "variants": "rated variants that have a value of the feature",
    "ratings": "ratings behind the means (raters x variants)",
    "pearson_r": "Pearson correlation of the variants' mean rating with the feature",
    "spearman_rho": "Spearman rank correlation of the same",
    "slope_per_unit": "least-squares slope of the mean rating against the feature, rating points per feature unit",
    "rating_range": "lowest and highest mean rating over those variants",
}
RATING_TRENDS_FORMAT = "impress-rating-trends/1"


def rating_trends(rows: Sequence[Mapping[str, Any]], features: Sequence[str] | None = None,
                  min_variants: int = 3) -> list[dict[str, Any]]:
    """Per scale with at least `min_variants` rated variants, and per feature: how the variants' mean
    ratings go with the feature (RATING_TREND_DOCS). Ranked within each scale by |Pearson r|."""
    from impress.analysis.trends import feature_columns

    feats = [f for f in (features or feature_columns(rows)) if not is_rating_column(f)]
    out: list[dict[str, Any]] = []
    for s in SCALES:
        rated = [r for r in rows if math.isfinite(_num(r.get(MEAN + s.key)))]
        if len(rated) < min_variants:
            continue
        y_all = np.array([_num(r[MEAN + s.key]) for r in rated])
        n_all = np.array([int(r.get(COUNT + s.key) or 0) for r in rated])
        ranked = []
        for feat in feats:
            x = np.array([_num(r.get(feat)) for r in rated])
            ok = np.isfinite(x)
            if ok.sum() < min_variants or np.ptp(x[ok]) == 0 or np.ptp(y_all[ok]) == 0:
                continue
            xs, ys = x[ok], y_all[ok]
            r = float(np.corrcoef(xs, ys)[0, 1])
            rho = float(np.corrcoef(_ranks(xs), _ranks(ys))[0, 1])
            slope = float(np.polyfit(xs, ys, 1)[0])
            ranked.append((abs(r), {"scale": s.key, "words": f"{s.low} .. {s.high}", "feature": feat,
                                    "variants": int(ok.sum()), "ratings": int(n_all[ok].sum()), "pearson_r": r,
                                    "spearman_rho": rho, "slope_per_unit": slope,
                                    "rating_range": [float(ys.min()), float(ys.max())]}))
        ranked.sort(key=lambda t: -t[0])
        out.extend(row for _, row in ranked)
    return out


def rating_summary_lines(trends: Sequence[Mapping[str, Any]], top: int = 3) -> list[str]:
    """'ratings: brightness (gloomy .. cheerful): cadence_steps_per_min r=+0.97, ... (5 variants)'."""
    by: dict[str, list[Mapping[str, Any]]] = {}
    for t in trends:
        by.setdefault(f"{t['scale']} ({t['words']})", []).append(t)
    return [f"ratings: {scale}: " + ", ".join(f"{t['feature']} r={t['pearson_r']:+.2f}" for t in ts[:top])
            + f" ({ts[0]['variants']} variants)" for scale, ts in by.items()]


def _ranks(x: np.ndarray) -> np.ndarray:
    """Ranks 1..n, ties given their average rank."""
    order = np.argsort(x, kind="stable")
    ranks = np.empty(len(x))
    ranks[order] = np.arange(1, len(x) + 1)
    for v in np.unique(x):
        tie = x == v
        if tie.sum() > 1:
            ranks[tie] = ranks[tie].mean()
    return ranks


def _num(v: Any) -> float:
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan

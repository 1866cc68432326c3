"""Which features move with an impression, and how far extrapolation takes them beyond the original.

For each impression and feature, over that impression's single-impression variants (the standard at
weight 0 included): the least-squares slope of the feature against the weight, the slope as a share
of the standard's value, how well a line explains it (R^2), the standard's and the original capture's
values, and for the farthest extrapolated variant (weight > 1) how far beyond the original it lies,
in units of the original's own difference from the standard (0.5 = half as far again).
Rows are ranked within each impression by |relative slope| x R^2: the features an impression moves
most, and most steadily, come first.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from impress.analysis.sources import ROW_META

TREND_DOCS = {
    "impression": "the impression whose variants the line runs through",
    "feature": "the feature column (its unit is in its name)",
    "points": "variants with a value (the standard at weight 0 included)",
    "slope_per_weight": "least-squares slope of the feature against the weight, feature units per unit weight",
    "slope_pct_of_standard": "the slope as a percentage of the standard's value, % per unit weight",
    "r2": "share of the feature's variance over the variants that the line explains",
    "standard": "the standard variant's value",
    "original": "the original impression capture's value (library folders only)",
    "farthest_weight": "the largest weight above 1 among the variants",
    "farthest": "that variant's value",
    "beyond_original": "(farthest - original) / (original - standard): how far extrapolation goes beyond the original",
}
TREND_COLUMNS = tuple(TREND_DOCS)
TRENDS_FORMAT = "impress-feature-trends/1"
_NOT_FEATURES = ("weight:", "rating_sd:", "rating_n:")


def _num(v: Any) -> float:
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


def feature_columns(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    """The numeric feature columns of the rows (not identity or weight columns, nor the spread and count
    of ratings: a mean rating, rating:<scale>, is one), in first-seen order."""
    seen: dict[str, None] = {}
    for r in rows:
        for k, v in r.items():
            if k not in ROW_META and not k.startswith(_NOT_FEATURES) and isinstance(v, int | float):
                seen.setdefault(k, None)
    return list(seen)


def feature_trends(rows: Sequence[Mapping[str, Any]], features: Sequence[str] | None = None) -> list[dict[str, Any]]:
    """One dict per (impression, feature) with TREND_COLUMNS (see the module docstring)."""
    feats = list(features) if features else feature_columns(rows)
    standard = next((r for r in rows if r.get("kind") == "standard"), None)
    by_imp: dict[str, list[tuple[float, Mapping[str, Any]]]] = {}
    originals: dict[str, Mapping[str, Any]] = {}
    for r in rows:
        names, ws = list(r.get("impressions") or []), list(r.get("weights") or [])
        if len(names) != 1 or len(ws) != 1:
            continue
        if r.get("kind") == "original":
            originals[str(names[0])] = r
        elif r.get("kind") not in ("standard", "mix"):
            by_imp.setdefault(str(names[0]), []).append((float(ws[0]), r))
    out: list[dict[str, Any]] = []
    for imp, pts in by_imp.items():
        w = np.array([p[0] for p in pts] + ([0.0] if standard is not None else []))
        vals = np.array([[_num(r.get(f)) for f in feats] for _, r in pts]
                        + ([[_num(standard.get(f)) for f in feats]] if standard is not None else []))
        orig = originals.get(imp)
        far = int(np.argmax(w))
        ranked = []
        for k, feat in enumerate(feats):
            y = vals[:, k]
            ok = np.isfinite(y)
            row: dict[str, Any] = dict.fromkeys(TREND_COLUMNS, math.nan)
            row.update(impression=imp, feature=feat, points=int(ok.sum()))
            std_v = _num(standard.get(feat)) if standard is not None else math.nan
            row["standard"] = std_v
            row["original"] = _num(orig.get(feat)) if orig is not None else math.nan
            if ok.sum() >= 2 and np.ptp(w[ok]) > 0:
                slope, icpt = np.polyfit(w[ok], y[ok], 1)
                resid = y[ok] - (slope * w[ok] + icpt)
                var = float(((y[ok] - y[ok].mean()) ** 2).sum())
                row["slope_per_weight"] = float(slope)
                row["r2"] = 1.0 - float((resid**2).sum()) / var if var > 0 else math.nan
                if math.isfinite(std_v) and std_v != 0:
                    row["slope_pct_of_standard"] = 100.0 * float(slope) / abs(std_v)
            if w[far] > 1 and math.isfinite(y[far]):
                row["farthest_weight"] = float(w[far])
                row["farthest"] = float(y[far])
                span = row["original"] - std_v
                if math.isfinite(span) and span != 0:
                    row["beyond_original"] = (float(y[far]) - row["original"]) / span
            score = abs(_num(row["slope_pct_of_standard"])) * max(_num(row["r2"]), 0.0)
            ranked.append((score if math.isfinite(score) else -1.0, row))
        ranked.sort(key=lambda sr: -sr[0])
        out.extend(r for _, r in ranked)
    return out


def summary_lines(trends: Sequence[Mapping[str, Any]], top: int = 5) -> list[str]:
    """'sad: cadence_steps_per_min -35.1%/w (R2 1.00), ...' for the top features of each impression."""
    lines: list[str] = []
    by: dict[str, list[Mapping[str, Any]]] = {}
    for t in trends:
        by.setdefault(str(t["impression"]), []).append(t)
    for imp, ts in by.items():
        best = [t for t in ts if math.isfinite(_num(t["slope_pct_of_standard"]))][:top]
        parts = [f"{t['feature']} {t['slope_pct_of_standard']:+.1f}%/w (R2 {t['r2']:.2f})" for t in best]
        lines.append(f"{imp}: " + ", ".join(parts))
    return lines

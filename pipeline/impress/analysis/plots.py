"""Features against weight: the researcher's question "which features move with 'sad', and how far
beyond the originals does extrapolation take them?" as one PNG.

One panel per feature; in each, one line per impression through its single-impression variants sorted by
weight (the standard at weight 0 on every line), the standard marked by a black square, the original
captures by stars (the standard's at 0, each impression's at 1), and the extrapolated ranges (w < 0,
w > 1) shaded. Mixes (several impressions at once) have no single weight and are left out; inputs
with no weight at all (plain captures) are drawn side by side under their names instead.
Matplotlib's Agg canvas is used directly, so no GUI backend or global pyplot state is involved.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from impress.atomic import atomic_path

DEFAULT_FEATURES = (
    "fundamental_hz",
    "cadence_steps_per_min",
    "stride_length_m",
    "travel_speed_mps",
    "speed_mps:Hand_R",
    "hand_spread_m",
    "bbox_height_m",
    "root_bob_m",
    "jerk_rms_mps3:Hand_R",
)
# Feet on the ground (impress.analysis.footskate): what footskate cleanup changes, against weight.
FEET_FEATURES = (
    "skate_gmd",
    "skate_humos",
    "plant_slide_cm",
    "floor_penetration_cm",
    "duty_factor:Foot_L",
    "plants_per_cycle:Foot_L",
)


def _value(row: Mapping[str, Any], feature: str) -> float:
    v = row.get(feature)
    try:
        v = float(v)
    except (TypeError, ValueError):
        return math.nan
    return v


def _single(row: Mapping[str, Any]) -> tuple[str, float] | None:
    names, ws = list(row.get("impressions") or []), list(row.get("weights") or [])
    if len(names) == 1 and len(ws) == 1:
        return str(names[0]), float(ws[0])
    return None


def _label(row: Mapping[str, Any]) -> str:
    return str(row.get("variant") or Path(str(row.get("input", ""))).stem)


def available_features(rows: Sequence[Mapping[str, Any]], wanted: Sequence[str] = DEFAULT_FEATURES) -> list[str]:
    """The features of `wanted` that at least one row has a value for."""
    return [f for f in wanted if any(math.isfinite(_value(r, f)) for r in rows)]


def plot_features_vs_weight(
    rows: Sequence[Mapping[str, Any]],
    features: Sequence[str] | None,
    out_png: str | os.PathLike,
    title: str | None = None,
) -> Path:
    """Draw `features` (None: the DEFAULT_FEATURES the rows have) against weight, one line per impression,
    standard and originals marked; write out_png atomically and return its path."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    feats = list(features) if features else available_features(rows)
    if not feats:
        feats = ["fundamental_hz"]
    standard = [r for r in rows if r.get("kind") == "standard"]
    originals = [r for r in rows if r.get("kind") == "original"]
    lines: dict[str, list[tuple[float, Mapping[str, Any]]]] = {}
    for r in rows:
        s = _single(r)
        if s is not None and r.get("kind") not in ("standard", "original", "mix"):
            lines.setdefault(s[0], []).append((s[1], r))
    ncol = min(3, len(feats))
    nrow = math.ceil(len(feats) / ncol)
    width, height = 4.2 * ncol, 3.2 * nrow
    fig = Figure(figsize=(width, height), dpi=100)
    FigureCanvasAgg(fig)
    colours = ["tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown", "tab:pink",
               "tab:olive", "tab:cyan", "tab:gray"]
    all_w = [w for pts in lines.values() for w, _ in pts] + [0.0, 1.0]
    lo, hi = min(all_w), max(all_w)
    unweighted = [r for r in rows if r.get("kind") == "motion"]  # plain captures: drawn side by side, named
    named = bool(unweighted) and not lines
    for i, feat in enumerate(feats):
        ax = fig.add_subplot(nrow, ncol, i + 1)
        if lo < 0:
            ax.axvspan(lo - 0.05, 0, color="0.92", zorder=0)
        if hi > 1:
            ax.axvspan(1, hi + 0.05, color="0.92", zorder=0)
        std_vals = [_value(r, feat) for r in standard]
        std_v = next((v for v in std_vals if math.isfinite(v)), math.nan)
        for k, (imp, pts) in enumerate(sorted(lines.items())):
            pts = sorted(pts, key=lambda p: p[0])
            xs = [w for w, _ in pts]
            ys = [_value(r, feat) for _, r in pts]
            if math.isfinite(std_v) and 0.0 not in xs:
                xs, ys = zip(*sorted([*zip(xs, ys, strict=True), (0.0, std_v)]), strict=True)
            ax.plot(xs, ys, "-o", color=colours[k % len(colours)], ms=3.5, lw=1.4, label=imp)
            for o in originals:
                s = _single(o)
                if s is not None and s[0] == imp:
                    ax.plot([s[1]], [_value(o, feat)], "*", color=colours[k % len(colours)], ms=12,
                            mec="k", mew=0.6, label=f"{imp} original", zorder=5)
        if math.isfinite(std_v):
            ax.plot([0.0], [std_v], "s", color="k", ms=5, label="standard", zorder=7)
        for o in originals:
            if not o.get("impressions"):
                ax.plot([0.0], [_value(o, feat)], "*", color="k", mfc="w", ms=12, mew=1.0,
                        label="standard original", zorder=6)
        if named:
            # plain captures have no weight: show them side by side, named
            ax.plot(range(len(unweighted)), [_value(r, feat) for r in unweighted], "o", color="tab:gray",
                    label="motion")
            ax.set_xticks(range(len(unweighted)), [_label(r) for r in unweighted], rotation=30, ha="right",
                          fontsize=7)
        else:
            ax.set_xlabel("weight")
        ax.set_title(feat, fontsize=10)
        ax.grid(True, lw=0.3)
        if not any(math.isfinite(_value(r, feat)) for r in rows):
            ax.text(0.5, 0.5, "no values", transform=ax.transAxes, ha="center", va="center", color="0.5")
    handles, labels = fig.axes[0].get_legend_handles_labels()
    uniq = dict(zip(labels, handles, strict=True))
    if uniq:
        fig.legend(uniq.values(), uniq.keys(), loc="lower center", bbox_to_anchor=(0.5, 0.0),
                   ncol=min(6, len(uniq)), fontsize=8, frameon=False)
    if title:
        fig.suptitle(title)
    # margins in inches, set once (matplotlib's constrained layout took half of each plot's time): the
    # legend's rows at the bottom, a title on top, named x ticks for plain captures
    legend_rows = math.ceil(len(uniq) / 6) if uniq else 0
    bottom = 0.6 + 0.22 * legend_rows + (0.6 if named else 0.0)
    fig.subplots_adjust(left=0.75 / width, right=1 - 0.2 / width, bottom=bottom / height,
                        top=1 - (0.75 if title else 0.35) / height, hspace=0.6 if named else 0.45, wspace=0.3)
    out_png = Path(out_png)
    with atomic_path(out_png) as tmp:
        fig.savefig(tmp, format="png")
    return out_png

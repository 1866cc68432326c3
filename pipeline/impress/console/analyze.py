"""`impress analyze`: kinematic features of motions and variants: CSV + JSON, plots and trends vs weight."""

from __future__ import annotations

import argparse

from impress.console.options import add_units

HELP = "kinematic features of motions and variants: CSV + JSON, plots vs weight"


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("inputs", nargs="+", metavar="INPUT",
                   help="BVH files, USD capture/impression layers, asset roots (one row per variant) or "
                   "library folders (variants and their original captures)")
    p.add_argument("-o", "--output", metavar="FEATURES.csv", help="write the table here and FEATURES.json beside it")
    p.add_argument("--json", action="store_true", help="print the table as JSON on stdout")
    p.add_argument("--plot", metavar="PLOT.png", help="also plot features against weight, one line per impression")
    p.add_argument("--feature", action="append", metavar="NAME",
                   help="feature to plot (repeatable; default: gait, speed and extent features present)")
    p.add_argument("--trends", metavar="TRENDS.csv", help="also write, per impression, each feature's slope "
                   "against weight, R2 and reach beyond the original (ranked; + TRENDS.json)")
    p.add_argument("--db", metavar="PATH|URL", help="the review database whose ratings join a LIBRARY_DIR's rows "
                   "(default LIBRARY_DIR/review.sqlite when it exists; postgresql://... for a studio's)")
    p.add_argument("--ratings", metavar="RATINGS.csv", help="also write every rating of the LIBRARY_DIR inputs: one "
                   "row per rater, variant and scale, with the variant's weights (+ RATINGS.json)")
    add_units(p)


def main(a: argparse.Namespace) -> int:
    from impress.analysis.command import run_analyze

    print(run_analyze(a.inputs, a.output, as_json=a.json, plot=a.plot, features=a.feature, units=a.units,
                      trends=a.trends, db=a.db, ratings=a.ratings))
    return 0

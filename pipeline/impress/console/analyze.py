"""`impress analyze`: kinematic features of motions and variants: CSV + JSON, plots and trends vs weight."""

from __future__ import annotations

import argparse

from impress.console.options import add_units
from impress.outputs import Beside, beside_help, json_format_is

# The JSON tables written beside the CSVs (their formats: impress.analysis.table / trends)
FEATURES_JSON = Beside(".json", "the table as JSON with its columns described", json_format_is("impress-features/1"))
TRENDS_JSON = Beside(".json", "the trends as JSON", json_format_is("impress-feature-trends/1"))
RATINGS_JSON = Beside(".json", "the ratings as JSON", json_format_is("impress-ratings/1"))

HELP = "kinematic features of motions and variants: CSV + JSON, plots vs weight"


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("inputs", nargs="+", metavar="INPUT",
                   help="BVH files, USD capture/impression layers, asset roots (one row per variant) or "
                   "library folders (variants and their original captures)")
    p.add_argument("-o", "--output", metavar="FEATURES.csv", help=beside_help("write the table here", [FEATURES_JSON],
                                                                             "FEATURES.csv"))
    p.add_argument("--json", action="store_true", help="print the table as JSON on stdout")
    p.add_argument("--plot", metavar="PLOT.png", help="also plot features against weight, one line per impression")
    p.add_argument("--feature", action="append", metavar="NAME",
                   help="feature to plot (repeatable; default: gait, speed and extent features present)")
    p.add_argument("--trends", metavar="TRENDS.csv", help=beside_help(
        "also write, per impression, each feature's slope against weight, R2 and reach beyond the original "
        "(ranked)", [TRENDS_JSON], "TRENDS.csv"))
    p.add_argument("--db", metavar="PATH|URL", help="the review database whose ratings join a LIBRARY_DIR's rows "
                   "(default LIBRARY_DIR/review.sqlite when it exists; postgresql://... for a studio's)")
    p.add_argument("--ratings", metavar="RATINGS.csv", help=beside_help(
        "also write every rating of the LIBRARY_DIR inputs: one row per rater, variant and scale, with the "
        "variant's weights", [RATINGS_JSON], "RATINGS.csv"))
    add_units(p)


def main(a: argparse.Namespace) -> int:
    from impress.analysis.command import run_analyze
    from impress.console.options import library_files
    from impress.outputs import OutputPlan

    plan = OutputPlan(inputs=[*a.inputs, *([a.db] if a.db and "://" not in a.db else [])],
                      files=library_files(a.inputs))
    if a.output:
        plan.file(a.output, "-o", (".csv",), beside=[FEATURES_JSON])
    if a.plot:
        plan.file(a.plot, "--plot", (".png",))
    if a.trends:
        plan.file(a.trends, "--trends", (".csv",), beside=[TRENDS_JSON])
    if a.ratings:
        plan.file(a.ratings, "--ratings", (".csv",), beside=[RATINGS_JSON])
    with plan.protected():
        text = run_analyze(a.inputs, a.output, as_json=a.json, plot=a.plot, features=a.feature, units=a.units,
                           trends=a.trends, db=a.db, ratings=a.ratings)
    print(text)
    return 0

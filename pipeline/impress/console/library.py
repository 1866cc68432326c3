"""`impress library`: a USD library of impression variants (asset root, variant layers, renders, review
page, features) built from a TOML spec on Dask."""

from __future__ import annotations

import argparse

from impress.console.options import positive_int

HELP = "build an impression-variant library (USD asset + layers) on Dask"


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("spec", metavar="SPEC.toml",
                   help="library spec (TOML): standard, impressions, weights, mixes, [render]")
    p.add_argument("-o", "--output", required=True, metavar="LIBRARY_DIR",
                   help="output folder (created; a rerun reuses finished work)")
    p.add_argument("--scheduler", metavar="ADDRESS", help="a running Dask scheduler (tcp://host:8786); "
                   "default: a LocalCluster on this machine ('serial': no Dask, in this process)")
    p.add_argument("--workers", type=positive_int, metavar="N", help="LocalCluster worker processes (default: "
                   "Dask's, one per CPU); with --scheduler, wait for N workers")
    p.add_argument("--no-render", action="store_true", help="skip turntables, contact sheet and review page")
    p.add_argument("--no-features", action="store_true", help="skip the kinematic features table (features.csv)")
    p.add_argument("--clip-frames", type=positive_int, metavar="N",
                   help="author variants longer than N frames as value clips of N frames")
    p.add_argument("--lean-cluster", action="store_true", help="LocalCluster only: Dask's worker profiler off and "
                   "its housekeeping calmer (measured: about 12%% less CPU for a library of quick blends on 2 "
                   "cores; tools/bench/library.py --dask-config); off by default")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def main(a: argparse.Namespace) -> int:
    import sys

    from impress.batch.library import LibraryIncomplete, build_library, report_failures

    try:
        root = build_library(a.spec, a.output, scheduler=a.scheduler, workers=a.workers,
                             render=not a.no_render, features=not a.no_features, clip_frames=a.clip_frames,
                             progress=not a.quiet, lean_cluster=a.lean_cluster)
    except LibraryIncomplete as exc:
        report_failures(exc, sys.stderr)
        return 1
    print(root)
    review = root.parent / "review" / "index.html"
    if review.is_file() and not a.quiet:
        print(f"impress library: review page {review}", file=sys.stderr)
    return 0

"""`impress demo`: the whole pipeline on the bundled real data, from any folder."""

from __future__ import annotations

import argparse

from impress.console.options import positive_int

HELP = "run the pipeline on the bundled real data"


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("-o", "--output", default="build/demo", help="output folder (default build/demo)")
    p.add_argument("--workers", type=positive_int, metavar="N", help="LocalCluster workers for the library "
                   "(default: Dask's choice for this machine)")
    p.add_argument("--fps", type=positive_int, metavar="N", help="review renders at N frames per second "
                   "(default 15): fewer frames for a quicker demo on a slow machine; playback keeps the motion's time")
    p.add_argument("--size", type=positive_int, metavar="PX", help="review renders PX pixels square (default 256)")


def main(a: argparse.Namespace) -> int:
    from impress.demo import run_demo
    from impress.outputs import OutputPlan

    plan = OutputPlan()
    plan.folder(a.output, "-o")
    with plan.protected():
        run_demo(a.output, workers=a.workers, fps=a.fps, size=a.size)
    return 0

"""`impress review`: the static HTML review page of a library (contact sheet, turntables, plots, table)."""

from __future__ import annotations

import argparse

from impress.console.options import positive_int

HELP = "static HTML review page of a library: sheet, turntables, plots, table"


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("library", help="LIBRARY_DIR (holds library.json)")
    p.add_argument("-o", "--output", help="REVIEW_DIR (default LIBRARY_DIR/review)")
    p.add_argument("--size", default="256x256", metavar="WxH", help="size of turntables rendered here (256x256)")
    p.add_argument("--steps", type=positive_int, default=24, help="camera steps of turntables rendered here (24)")
    p.add_argument("--joints", help="comma-separated joints to plot (default: the four that move most)")
    p.add_argument("--strips", action="store_true", help="contact sheet cells of four key poses, not one still")


def main(a: argparse.Namespace) -> int:
    from impress.render.review import write_review

    joints = [j.strip() for j in a.joints.split(",") if j.strip()] if a.joints else None
    print(write_review(a.library, a.output, size=a.size, steps=a.steps, joints=joints, strips=a.strips))
    return 0

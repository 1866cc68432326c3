"""The `impress` command line: argument parsing only. Each subcommand calls one function of a stage.

Every subcommand is declared by one `_add_<name>(sub)` function below, which registers its options
and sets `func` to a small handler that imports its stage lazily (so `impress inspect` does not pay
for Dask or pyrender). A user's mistake (InputError, or OSError on a named file) is one line on
stderr and exit status 2, never a traceback.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from impress.errors import InputError

UNITS = ("cm", "m", "in", "mm")


# ---- foundation: ingest, inspect, demo ------------------------------------------------------------
def _add_ingest(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("ingest", help="BVH file or take folder -> USD capture layer")
    p.add_argument("input", help="a .bvh file, a USD capture layer, or a take folder")
    p.add_argument("-o", "--output", required=True, help="OUT.usdc or OUT.usda")
    p.add_argument("--units", choices=UNITS, default="cm", help="length unit of a BVH file (default cm)")
    p.add_argument("--name", help="asset name: the SkelRoot prim's name (default: the input's stem)")
    p.add_argument("--calibration", help="CAL.json from `impress calibrate` (for a take folder)")

    def run(a: argparse.Namespace) -> int:
        from impress.ingest import ingest

        print(ingest(a.input, a.output, units=a.units, name=a.name, calibration=a.calibration))
        return 0

    p.set_defaults(func=run)


def _add_inspect(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("inspect", help="joints, frames, fps, duration and units of a BVH or USD file")
    p.add_argument("file")
    p.add_argument("--units", choices=UNITS, default="cm", help="length unit of a BVH file (default cm)")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")

    def run(a: argparse.Namespace) -> int:
        from impress.ingest import inspect_file

        print(inspect_file(a.file, units=a.units, as_json=a.json))
        return 0

    p.set_defaults(func=run)


def _add_demo(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="run the pipeline on the bundled real data")
    p.add_argument("-o", "--output", default="build/demo", help="output folder (default build/demo)")

    def run(a: argparse.Namespace) -> int:
        from impress.demo import run_demo

        run_demo(a.output)
        return 0

    p.set_defaults(func=run)


# ---- later stages add their `_add_<name>` functions here, and to COMMANDS ---------------------------
def _add_capture(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("capture", help="record a take from a magnetic tracker (and CyberGloves) over serial/TCP")
    p.add_argument("--body", metavar="PORT", help="body tracker port URL (/dev/ttyUSB0, socket://host:port, ...)")
    p.add_argument("--protocol", choices=("flock", "birdnet"), default="flock", help="body protocol (default flock)")
    p.add_argument("--sensors", type=int, default=16, help="body sensors (default 16)")
    p.add_argument("--baud", type=int, default=115200, help="serial baud rate (default 115200)")
    p.add_argument("--format", default="POSITION/MATRIX",
                   help="record format: POSITION/MATRIX (default), POSITION/ANGLES or POSITION/QUATERNION")
    p.add_argument("--hemisphere", default="forward", help="Flock hemisphere (forward, aft, upper, lower, left, right)")
    p.add_argument("--report-every", type=int, default=1, choices=(1, 2, 8, 32), help="Flock report rate divisor")
    p.add_argument("--scale-in", type=float, help="position full scale in inches (144 for an extended range "
                   "transmitter; default: ask the unit)")
    p.add_argument("--rate", type=float, help="BIRDNET measurement rate to set, Hz (20..144)")
    p.add_argument("--poll", type=float, metavar="HZ", help="poll the body tracker at HZ (Flock POINT / BIRDNET "
                   "single shot) instead of streaming")
    p.add_argument("--names", help="comma-separated sensor names in address order, or default-rig (pelvis, torso, "
                   "... as the default rig and the emulators name them; default sensor01, ...)")
    p.add_argument("--glove-left", metavar="PORT", help="left CyberGlove port URL")
    p.add_argument("--glove-right", metavar="PORT", help="right CyberGlove port URL")
    p.add_argument("--glove-baud", type=int, default=115200, help="CyberGlove baud rate (default 115200)")
    p.add_argument("--glove-calibration", action="append", default=[], metavar="SIDE=FILE",
                   help="per-sensor offset/gain JSON for a glove, e.g. left=cal_left.json")
    p.add_argument("--duration", type=float, help="seconds to record (default: until Ctrl-C)")
    p.add_argument("--settle", type=float, default=0.6, help="seconds to wait after Flock auto-configure")
    p.add_argument("--rts-reset", action="store_true", help="reset the Flock over its RTS line first (if wired)")
    p.add_argument("--timeout", type=float, default=1.0, help="seconds to wait for a device reply")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    p.add_argument("-o", "--output", metavar="TAKE_DIR", help="the new take folder")
    p.add_argument("--replay", metavar="TAKE_DIR", help="rebuild a take's arrays from its journal")

    def run(a: argparse.Namespace) -> int:
        from impress.capture.session import capture_from_args

        print(capture_from_args(a))
        return 0

    p.set_defaults(func=run)


def _add_calibrate(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("calibrate", help="calibration take -> CAL.json (joint centres, bone lengths, skeleton)")
    p.add_argument("take", help="the calibration take folder (every joint moved through its range)")
    p.add_argument("--rig", help="rig TOML: sensors on segments, joints, DOF (default: the bundled body16)")
    p.add_argument("-o", "--output", required=True, help="CAL.json")
    p.add_argument("--reference-frames", type=int, default=50,
                   help="frames at the start of the take (the still reference pose) that define the segment "
                        "frames (default 50)")

    def run(a: argparse.Namespace) -> int:
        from impress.solve.calibration import calibrate, summary, write_calibration

        cal = calibrate(a.take, a.rig, reference_frames=a.reference_frames)
        write_calibration(cal, a.output)
        print(summary(cal, a.output))
        return 0

    p.set_defaults(func=run)


def _add_library(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("library", help="build an impression-variant library (USD asset + layers) on Dask")
    p.add_argument("spec", metavar="SPEC.toml",
                   help="library spec (TOML): standard, impressions, weights, mixes, [render]")
    p.add_argument("-o", "--output", required=True, metavar="LIBRARY_DIR",
                   help="output folder (created; a rerun reuses finished work)")
    p.add_argument("--scheduler", metavar="ADDRESS", help="a running Dask scheduler (tcp://host:8786); "
                   "default: a LocalCluster on this machine ('serial': no Dask, in this process)")
    p.add_argument("--workers", type=int, metavar="N", help="LocalCluster worker processes (default: Dask's, "
                   "one per CPU); with --scheduler, wait for N workers")
    p.add_argument("--no-render", action="store_true", help="skip turntables, contact sheet and review page")
    p.add_argument("--no-features", action="store_true", help="skip the kinematic features table (features.csv)")
    p.add_argument("--clip-frames", type=int, metavar="N",
                   help="author variants longer than N frames as value clips of N frames")
    p.add_argument("--quiet", action="store_true", help="no progress bar")

    def run(a: argparse.Namespace) -> int:
        from impress.batch.library import LibraryIncomplete, build_library, report_failures

        try:
            root = build_library(a.spec, a.output, scheduler=a.scheduler, workers=a.workers,
                                 render=not a.no_render, features=not a.no_features, clip_frames=a.clip_frames,
                                 progress=not a.quiet)
        except LibraryIncomplete as exc:
            report_failures(exc, sys.stderr)
            return 1
        print(root)
        review = root.parent / "review" / "index.html"
        if review.is_file() and not a.quiet:
            print(f"impress library: review page {review}", file=sys.stderr)
        return 0

    p.set_defaults(func=run)


def _add_render(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("render", help="offscreen turntable of a motion: PNG (and EXR) frames and a GIF")
    p.add_argument("input", help="a capture or impression layer, a BVH file, or an asset root (with --variant)")
    p.add_argument("-o", "--output", required=True, help="output folder for frame_NNNN.png/.exr and turntable.gif")
    p.add_argument("--variant", metavar="SET=NAME", help="select variant NAME of variant set SET on the asset root")
    p.add_argument("--turntable", type=int, default=24, metavar="N", help="camera steps around the figure (24)")
    p.add_argument("--size", default="512x512", metavar="WxH", help="image size in pixels (512x512)")
    when = p.add_mutually_exclusive_group()
    when.add_argument("--frame", type=int, metavar="F", help="hold motion frame F while the camera circles")
    when.add_argument("--play", action="store_true", help="play the motion along the orbit (the default)")
    p.add_argument("--exr", action="store_true", help="also write linear half-float EXR frames with metadata")
    p.add_argument("--no-gif", action="store_true", help="do not write turntable.gif")
    p.add_argument("--units", choices=UNITS, default="cm", help="length unit of a BVH input (default cm)")

    def run(a: argparse.Namespace) -> int:
        from impress.render.source import render_input

        frames = render_input(a.input, a.output, variant=a.variant, steps=a.turntable, size=a.size,
                              frame=a.frame, exr=a.exr, gif=not a.no_gif, units=a.units)
        print(f"{len(frames)} frames in {a.output}")
        return 0

    p.set_defaults(func=run)


def _add_review(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("review", help="static HTML review page of a library: sheet, turntables, plots, table")
    p.add_argument("library", help="LIBRARY_DIR (holds library.json)")
    p.add_argument("-o", "--output", help="REVIEW_DIR (default LIBRARY_DIR/review)")
    p.add_argument("--size", default="256x256", metavar="WxH", help="size of turntables rendered here (256x256)")
    p.add_argument("--steps", type=int, default=24, help="camera steps of turntables rendered here (24)")
    p.add_argument("--joints", help="comma-separated joints to plot (default: the four that move most)")
    p.add_argument("--strips", action="store_true", help="contact sheet cells of four key poses, not one still")

    def run(a: argparse.Namespace) -> int:
        from impress.render.review import write_review

        joints = [j.strip() for j in a.joints.split(",") if j.strip()] if a.joints else None
        print(write_review(a.library, a.output, size=a.size, steps=a.steps, joints=joints, strips=a.strips))
        return 0

    p.set_defaults(func=run)


def _add_analyze(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("analyze", help="kinematic features of motions and variants: CSV + JSON, plots vs weight")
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
    p.add_argument("--units", choices=UNITS, default="cm", help="length unit of BVH inputs (default cm)")

    def run(a: argparse.Namespace) -> int:
        from impress.analysis.command import run_analyze

        print(run_analyze(a.inputs, a.output, as_json=a.json, plot=a.plot, features=a.feature, units=a.units,
                          trends=a.trends))
        return 0

    p.set_defaults(func=run)


def _add_blend(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("blend", help="interpolate/extrapolate motions in the frequency domain -> capture layer",
                       description="Blend a standard motion with comparison motions: F = F_std + sum w_i (F_i - "
                       "F_std) per harmonic (amplitudes and wrapped phases apart), fundamental frequency too. "
                       "Inputs are BVH files or USD capture layers of the same skeleton.")
    p.add_argument("standard", metavar="STANDARD", help="the standard motion (BVH or USD capture layer)")
    p.add_argument("comparison", metavar="COMPARISON", nargs="?", help="one comparison motion (with -w)")
    p.add_argument("-w", "--weight", type=float, help="weight of COMPARISON (0 = standard, 1 = comparison, "
                   "<0 or >1 extrapolate)")
    p.add_argument("--mix", action="append", default=[], metavar="PATH=W[@START:END]",
                   help="a comparison and its weight (repeatable), optionally with its own frame range")
    p.add_argument("-o", "--output", required=True, help="OUT.usdc or OUT.usda")
    p.add_argument("--cycles", type=int, default=3, help="cycles to select in every input (default 3); the "
                   "output loops as many unless --out-cycles or --frames")
    p.add_argument("--range", dest="frame_range", metavar="START:END",
                   help="frames of the standard to select the cycles from (END exclusive)")
    p.add_argument("--out-cycles", type=int, help="cycles in the output loop")
    p.add_argument("--frames", type=int, help="frames in the output, at the exact blended tempo (a seamless "
                   "loop only when they hold whole windows; --out-cycles makes one)")
    p.add_argument("--clip", action="store_true", help="no loop: the exact blended tempo and each window's own "
                   "drift (reproduces the inputs' frames at weight 0 or 1)")
    p.add_argument("--harmonics", type=int, help="keep harmonics 1..H of the fundamental (default all)")
    p.add_argument("--fps", type=float, help="output frame rate (default the standard's)")
    p.add_argument("--names", nargs="+", metavar="NAME", help="impression name of each comparison (default: stems)")
    p.add_argument("--name", help="asset name: the SkelRoot prim's name (default: the output's stem)")
    p.add_argument("--units", choices=UNITS, default="cm", help="length unit of BVH inputs (default cm)")
    p.add_argument("--json", action="store_true", help="print the blend's facts as JSON")

    def run(a: argparse.Namespace) -> int:
        import json

        from impress.spectral.run import blend_files, parse_mix, parse_range, summary

        comps = [parse_mix(m) for m in a.mix]
        if a.comparison is not None:
            if a.weight is None:
                raise InputError("COMPARISON needs its weight: -w W")
            comps.insert(0, (a.comparison, a.weight, None))
        elif a.weight is not None:
            raise InputError("-w W needs a COMPARISON (or use --mix PATH=W)")
        rng = parse_range(a.frame_range) if a.frame_range else None
        result = blend_files(a.standard, comps, a.output, units=a.units, cycles=a.cycles, frame_range=rng,
                             out_cycles=a.out_cycles, frames=a.frames, harmonics=a.harmonics, fps=a.fps,
                             loop=not a.clip, names=a.names, name=a.name)
        print(json.dumps(result.info, indent=1) if a.json else summary(result, a.output))
        return 0

    p.set_defaults(func=run)


# In the order of the data flow, as `impress --help` lists them.
COMMANDS = [_add_capture, _add_calibrate, _add_ingest, _add_inspect, _add_blend, _add_library, _add_render,
            _add_review, _add_analyze, _add_demo]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="impress",
        description="USD production pipeline for motion capture: capture magnetic trackers and gloves, solve "
                    "skeletons, synthesise impression variants in the frequency domain, review them.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for add in COMMANDS:
        add(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except InputError as exc:
        print(f"impress {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except (FileNotFoundError, IsADirectoryError, NotADirectoryError, PermissionError) as exc:
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"impress {args.command}: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"impress {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())

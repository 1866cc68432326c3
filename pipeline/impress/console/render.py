"""`impress render`: offscreen renders of a motion, a layer or a variant: PNG (and EXR) frames, a GIF."""

from __future__ import annotations

import argparse

from impress.console.options import add_camera, add_units, positive_float, positive_int

HELP = "offscreen renders of a motion at its own time, or turntables: PNG (and EXR) frames and a GIF"


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("input", help="a capture or impression layer, a BVH file, an asset root (with --variant), or "
                   "a shot (every agent, every frame at the shot's rate, or --frame F)")
    p.add_argument("-o", "--output", required=True, metavar="DIR",
                   help="output folder (created): frame_NNNN.png (and .exr) and turntable.gif; nothing else "
                   "in it is touched")
    p.add_argument("--variant", metavar="SET=NAME", help="select variant NAME of variant set SET on the asset root")
    p.add_argument("--turntable", type=positive_int, metavar="N",
                   help="a turntable of N camera steps spread over the whole motion, whatever its tempo, "
                   "instead of frames at the motion's own time (the default)")
    p.add_argument("--fps", type=positive_float, metavar="FPS",
                   help="review frame rate of frames at the motion's time (default: the motion's own)")
    add_camera(p)
    p.add_argument("--size", default="512x512", metavar="WxH", help="image size in pixels (512x512)")
    when = p.add_mutually_exclusive_group()
    when.add_argument("--frame", type=int, metavar="F",
                      help="hold motion frame F while the camera circles (--turntable steps, default 24)")
    when.add_argument("--play", action="store_true", help="play the motion (the default)")
    p.add_argument("--exr", action="store_true", help="also write linear half-float EXR frames with metadata")
    p.add_argument("--no-gif", action="store_true", help="do not write turntable.gif (the preview)")
    add_units(p, "a BVH input")


def main(a: argparse.Namespace) -> int:
    from pathlib import Path

    from impress.outputs import OutputPlan
    from impress.render.source import render_input
    from impress.render.turntable import check_steps

    if a.turntable:
        check_steps(a.turntable, a.size, not a.no_gif)
    plan = OutputPlan(inputs=[a.input])
    out = plan.folder(a.output, "-o")
    for k in range(a.turntable or 0):  # the files a turntable writes there: none may be a link or a folder
        for ext in (".png", ".exr") if a.exr else (".png",):  # (frames at the motion's time: checked as written)
            plan.file(Path(out) / f"frame_{k:04d}{ext}", "-o")
    if not a.no_gif:
        plan.file(Path(out) / "turntable.gif", "-o")
    with plan.protected():
        frames = render_input(a.input, a.output, variant=a.variant, steps=a.turntable, size=a.size,
                              frame=a.frame, exr=a.exr, gif=not a.no_gif, units=a.units, fps=a.fps,
                              camera=a.camera, follow=a.follow)
    print(f"{len(frames)} frames in {a.output}")
    return 0

"""`impress calibrate`: a calibration take -> CAL.json (joint centres, bone lengths, skeleton)."""

from __future__ import annotations

import argparse

from impress.console.options import positive_int

HELP = "calibration take -> CAL.json (joint centres, bone lengths, skeleton)"


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("take", help="the calibration take folder (every joint moved through its range)")
    p.add_argument("--rig", help="rig TOML: sensors on segments, joints, DOF (default: the bundled body16)")
    p.add_argument("-o", "--output", required=True, metavar="CAL.json", help="the calibration (JSON), outside the take")
    p.add_argument("--reference-frames", type=positive_int, default=50,
                   help="frames at the start of the take (the still reference pose) that define the segment "
                        "frames (default 50)")


def main(a: argparse.Namespace) -> int:
    from impress.outputs import OutputPlan
    from impress.solve.calibration import calibrate, summary, write_calibration

    plan = OutputPlan(inputs=[a.take, *([a.rig] if a.rig else [])])
    plan.file(a.output, "-o", (".json",))
    with plan.protected():
        cal = calibrate(a.take, a.rig, reference_frames=a.reference_frames)
        write_calibration(cal, a.output)
    print(summary(cal, a.output))
    return 0

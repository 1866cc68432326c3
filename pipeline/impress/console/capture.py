"""`impress capture`: record a take from a magnetic tracker (and CyberGloves) over serial or TCP, or
rebuild a take's arrays from its journal."""

from __future__ import annotations

import argparse

from impress.console.options import positive_float, positive_int

HELP = "record a take from a magnetic tracker (and CyberGloves) over serial/TCP"


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("--body", metavar="PORT", help="body tracker port URL (/dev/ttyUSB0, socket://host:port, ...)")
    p.add_argument("--protocol", choices=("flock", "birdnet"), default="flock", help="body protocol (default flock)")
    p.add_argument("--sensors", type=positive_int, default=16, help="body sensors (default 16)")
    p.add_argument("--baud", type=positive_int, default=115200, help="serial baud rate (default 115200)")
    p.add_argument("--format", default="POSITION/MATRIX",
                   help="record format: POSITION/MATRIX (default), POSITION/ANGLES or POSITION/QUATERNION")
    p.add_argument("--hemisphere", default="forward", help="Flock hemisphere (forward, aft, upper, lower, left, right)")
    p.add_argument("--report-every", type=int, default=1, choices=(1, 2, 8, 32), help="Flock report rate divisor")
    p.add_argument("--scale-in", type=positive_float, help="position full scale in inches (144 for an extended "
                   "range transmitter; default: ask the unit)")
    p.add_argument("--rate", type=positive_float, help="BIRDNET measurement rate to set, Hz (20..144)")
    p.add_argument("--poll", type=positive_float, metavar="HZ", help="poll the body tracker at HZ (Flock POINT / "
                   "BIRDNET single shot) instead of streaming")
    p.add_argument("--names", help="comma-separated sensor names in address order, or default-rig (pelvis, torso, "
                   "... as the default rig and the emulators name them; default sensor01, ...)")
    p.add_argument("--glove-left", metavar="PORT", help="left CyberGlove port URL")
    p.add_argument("--glove-right", metavar="PORT", help="right CyberGlove port URL")
    p.add_argument("--glove-baud", type=positive_int, default=115200, help="CyberGlove baud rate (default 115200)")
    p.add_argument("--glove-calibration", action="append", default=[], metavar="SIDE=FILE",
                   help="per-sensor offset/gain JSON for a glove, e.g. left=cal_left.json")
    p.add_argument("--duration", type=positive_float, help="seconds to record (default: until Ctrl-C)")
    p.add_argument("--settle", type=float, default=0.6, help="seconds to wait after Flock auto-configure")
    p.add_argument("--rts-reset", action="store_true", help="reset the Flock over its RTS line first (if wired)")
    p.add_argument("--timeout", type=positive_float, default=1.0, help="seconds to wait for a device reply")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    p.add_argument("-o", "--output", metavar="TAKE_DIR", help="the new take folder")
    p.add_argument("--replay", metavar="TAKE_DIR", help="rebuild a take's arrays from its journal")


def glove_calibrations(items: list[str]) -> dict[str, str]:
    """['left=FILE', ...] -> {'left': 'FILE'}; InputError on anything else."""
    from impress.errors import InputError

    cal = {}
    for item in items:
        side, _, path = item.partition("=")
        if side not in ("left", "right") or not path:
            raise InputError(f"--glove-calibration {item!r}: expected left=FILE or right=FILE")
        cal[side] = path
    return cal


def main(a: argparse.Namespace) -> int:
    from impress.capture.recorder import BodyOptions, GloveOptions, record_take, replay_take
    from impress.capture.session import summary
    from impress.errors import InputError

    if a.replay:
        if a.body or a.output:
            raise InputError("--replay TAKE_DIR takes no --body or -o")
        print(summary(replay_take(a.replay), a.replay))
        return 0
    if not a.body or not a.output:
        raise InputError("needs --body PORT and -o TAKE_DIR (or --replay TAKE_DIR)")
    from impress.outputs import OutputPlan, is_take_folder

    if is_take_folder(a.output):  # (said so, rather than as "inside a take": it is a take)
        raise InputError("already holds a take; record into a new folder", a.output)
    cal = glove_calibrations(a.glove_calibration)
    plan = OutputPlan(inputs=list(cal.values()))
    plan.folder(a.output, "-o")
    names = [n.strip() for n in a.names.split(",")] if a.names else None
    body = BodyOptions(a.body, a.protocol, a.sensors, a.baud, a.format, a.hemisphere, a.report_every,
                       pos_scale_in=a.scale_in, rate=a.rate, poll_hz=a.poll, names=names, settle_s=a.settle,
                       rts_reset=a.rts_reset, timeout=a.timeout)
    gloves = [GloveOptions(side, port, a.glove_baud, cal.get(side))
              for side, port in (("left", a.glove_left), ("right", a.glove_right)) if port]
    with plan.protected():
        take = record_take(a.output, body, gloves, a.duration, progress=not a.quiet)
    print(summary(take, a.output))
    return 0

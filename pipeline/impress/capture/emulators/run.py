"""Command lines of the device emulators (tools/emulate_flock.py, emulate_birdnet.py, emulate_glove.py):
serve a device driven by a BVH or USD motion until Ctrl-C, printing the address to give `impress capture`.

The capture stage reads BVH itself (impress.formats); a USD motion needs the usd stage, which comes
after capture on the data flow, so the tools hand `main` their motion reader (impress.usd.load.load_motion).
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from collections.abc import Callable, Sequence
from pathlib import Path

from impress.capture.emulators.base import Faults
from impress.errors import InputError

DEFAULT_MOTION = "bandai/dataset-1_walk_normal_001.bvh"
MotionReader = Callable[..., object]  # (path, units=...) -> Motion


def _parser(kind: str) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=f"emulate_{kind}", description=f"Serve an emulated {kind} driven by a motion.")
    p.add_argument("--motion", help=f"BVH or USD capture layer (default: bundled {DEFAULT_MOTION})")
    p.add_argument("--units", default="cm", help="BVH length unit (default cm)")
    p.add_argument("--rate", type=float, default=100.0, help="measurement / stream rate, Hz (default 100)")
    p.add_argument("--seed", type=int, default=0, help="noise and fault seed")
    p.add_argument("--clock-scale", type=float, default=1.0, help="device seconds per wall second (default 1)")
    p.add_argument("--damage", type=float, default=0.0, help="probability a record is damaged on the line")
    p.add_argument("--disconnect-after", type=float, help="drop the line after this many device seconds")
    if kind != "glove":
        p.add_argument("--sensors", type=int, default=16, help="sensors of the default rig to serve (default 16)")
        p.add_argument("--transmitter", choices=("origin", "centre"), default="centre",
                       help="transmitter at the world origin or on the floor under the path's centre (default)")
        p.add_argument("--no-noise", action="store_true", help="exact poses (no tracker noise)")
    else:
        p.add_argument("--side", choices=("left", "right"), default="right")
        p.add_argument("--unplug-after", type=float,
                       help="the glove comes unplugged this many device seconds into the stream")
    if kind == "birdnet":
        p.add_argument("--port", type=int, default=0,
                       help="TCP port on 127.0.0.1 (default: any free; MotionStar uses 6000)")
        p.add_argument("--full-scale", type=int, help="position full scale in inches (default: covers the motion)")
    return p


def read_bvh_motion(path: str | Path, units: str = "cm"):
    """The motion reader `main` uses when given none: BVH files only."""
    from impress.formats.bvh import read_bvh

    if Path(path).suffix.lower() != ".bvh":
        raise InputError("this reader takes BVH only; tools/emulate_*.py also read USD capture layers", path)
    return read_bvh(path, units=units)


def build(kind: str, a: argparse.Namespace, load_motion: MotionReader = read_bvh_motion):
    """The emulator for parsed arguments (not started)."""
    import numpy as np

    from impress.capture.records import INCH
    from impress.capture.session import stage_poses
    from impress.sample_data import bvh_file

    motion = load_motion(a.motion or bvh_file(DEFAULT_MOTION), units=a.units)
    faults = Faults(damage=a.damage, seed=a.seed, disconnect_after=a.disconnect_after)
    if kind == "glove":
        from impress.capture.emulators.glove import GloveEmulator

        _, _, _, angles = stage_poses(motion, a.rate, 1, a.seed, False, (a.side,))
        return GloveEmulator(angles[a.side], rate=a.rate, unplug_after=a.unplug_after, clock_scale=a.clock_scale,
                             faults=faults)
    transmitter = "centre" if a.transmitter == "centre" else None
    _, pos, rot, _ = stage_poses(motion, a.rate, a.sensors, a.seed, not a.no_noise, (), transmitter=transmitter)
    if kind == "flock":
        from impress.capture.emulators.flock import FlockEmulator

        if np.nanmax(np.abs(pos)) >= 144 * INCH:
            raise InputError("the motion leaves the Flock's 144-inch range (try --transmitter centre, or BIRDNET)")
        return FlockEmulator(pos, rot, rate=a.rate, ert=True, clock_scale=a.clock_scale, faults=faults)
    from impress.capture.emulators.birdnet import BirdnetEmulator

    full = a.full_scale or max(144, int(np.ceil(np.nanmax(np.abs(pos)) / INCH * 1.05)))
    em = BirdnetEmulator(pos, rot, rate=a.rate, full_scale_in=full, clock_scale=a.clock_scale, faults=faults)
    em.listen(port=a.port)
    return em


def main(kind: str, argv: Sequence[str] | None = None, load_motion: MotionReader = read_bvh_motion) -> int:
    """Serve the emulator until Ctrl-C; load_motion(path, units=) reads --motion (default: BVH only)."""
    a = _parser(kind).parse_args(argv)
    try:
        em = build(kind, a, load_motion)
    except (InputError, OSError, ValueError) as exc:
        print(f"emulate_{kind}: error: {exc}", file=sys.stderr)
        return 2
    done = threading.Event()
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, lambda *_: done.set())
    em.start()
    hint = {"flock": "--scale-in 144 --names default-rig", "birdnet": "--protocol birdnet --names default-rig",
            "glove": ""}[kind]
    print(em.address, flush=True)
    print(f"emulate_{kind}: serving on {em.address} (e.g. impress capture --body {em.address} {hint} ...); "
          "Ctrl-C stops", file=sys.stderr, flush=True)
    while not done.wait(0.2):
        if em.error is not None or em.disconnected:
            break
    em.stop()
    if em.error is not None:
        print(f"emulate_{kind}: error: {em.error}", file=sys.stderr)
        return 1
    return 0

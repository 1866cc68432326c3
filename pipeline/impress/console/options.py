"""Options several subcommands share, declared once."""

from __future__ import annotations

import argparse

from impress import units

USD_OUTPUTS = (".usdc", ".usda")  # what a command that writes a layer writes


def _units(value: str) -> str:
    """argparse type for --units: a unit name or a plain factor, checked now (one-line error)."""
    from impress.errors import InputError

    try:
        return units.check_units(value)
    except InputError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def add_units(p: argparse.ArgumentParser, what: str = "BVH inputs") -> None:
    p.add_argument("--units", type=_units, default=units.DEFAULT, metavar="UNIT|FACTOR",
                   help=units.HELP.replace("BVH files", what))


def positive_int(value: str) -> int:
    try:
        n = int(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{value!r} is not a whole number") from None
    if n <= 0:
        raise argparse.ArgumentTypeError(f"{value!r}: must be a positive whole number")
    return n


def _float(value: str, positive: bool) -> float:
    import math

    try:
        x = float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{value!r} is not a number") from None
    if not math.isfinite(x) or (positive and x <= 0):
        raise argparse.ArgumentTypeError(f"{value!r}: must be a {'positive ' if positive else ''}finite number")
    return x


def positive_float(value: str) -> float:
    return _float(value, positive=True)


def finite_float(value: str) -> float:
    return _float(value, positive=False)


def add_camera(p: argparse.ArgumentParser, default: str | None = "orbit") -> None:
    """--camera and --no-follow: where the camera of frames at the motion's time is (impress.render.tempo).
    default=None: neither is chosen unless given (a.camera and a.follow are None)."""
    what = "orbit (the default)" if default else "orbit (the default where the library rendered none)"
    p.add_argument("--camera", default=default, choices=("orbit", "front", "side", "three-quarter"),
                   help=f"{what} once around the figure over the frames, or stay in front of it, beside it or "
                   "at three-quarters (sides from the way it travels)")
    p.add_argument("--no-follow", dest="follow", action="store_const", const=False,
                   default=True if default else None,
                   help="the camera stays put instead of following the figure's root")
def frame_rate(value: str) -> float:
    """argparse type for a frame rate: a number within impress.motion.FPS_RANGE."""
    from impress.motion import fps_problem

    x = positive_float(value)
    if fps_problem(x):
        raise argparse.ArgumentTypeError(f"{value!r}: {fps_problem(x)}")
    return x


def library_files(paths: list[str]) -> list:
    """The files that the library folders among `paths` name in their library.json (what a command
    reading them must not write over: impress.outputs.OutputPlan's `files`); none for a folder whose
    library.json does not read (the stage then says what is wrong with it)."""
    from impress.batch import manifest
    from impress.errors import InputError

    out = []
    for p in paths:
        if manifest.is_library(p):
            try:
                out += manifest.read_library(p).files()
            except InputError:
                pass
    return out

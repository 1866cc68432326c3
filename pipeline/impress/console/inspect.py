"""`impress inspect`: joints, frames, fps, duration, units (and figure height) of a BVH or USD motion."""

from __future__ import annotations

import argparse

from impress.console.options import add_units

HELP = "joints, frames, fps, duration and units of a BVH or USD file"


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("file")
    add_units(p, "a BVH file")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")


def main(a: argparse.Namespace) -> int:
    from impress.console.notices import printed_warnings
    from impress.ingest import inspect_file

    with printed_warnings("inspect"):
        text = inspect_file(a.file, units=a.units, as_json=a.json)
    print(text)
    return 0

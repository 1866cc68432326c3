"""`impress ingest`: a BVH file, USD capture layer or solved take folder -> a UsdSkel capture layer."""

from __future__ import annotations

import argparse

from impress.console.options import USD_OUTPUTS, add_units

HELP = "BVH file or take folder -> USD capture layer"


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("input", help="a .bvh file, a USD capture layer, or a take folder")
    p.add_argument("-o", "--output", required=True, help="OUT.usdc or OUT.usda")
    add_units(p, "a BVH file")
    p.add_argument("--name", help="asset name: the SkelRoot prim's name (default: the input's stem)")
    p.add_argument("--calibration", help="CAL.json from `impress calibrate` (for a take folder)")


def main(a: argparse.Namespace) -> int:
    from impress.console.notices import printed_warnings
    from impress.ingest import ingest
    from impress.outputs import OutputPlan

    plan = OutputPlan(inputs=[a.input, *([a.calibration] if a.calibration else [])])
    plan.file(a.output, "-o", USD_OUTPUTS)
    with printed_warnings("ingest"), plan.protected():
        line = ingest(a.input, a.output, units=a.units, name=a.name, calibration=a.calibration)
    print(line)
    return 0

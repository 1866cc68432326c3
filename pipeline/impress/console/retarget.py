"""`impress retarget`: any motion onto any character or skeleton -> a layer that plays it, and its joint map."""

from __future__ import annotations

import argparse

from impress.console.options import USD_OUTPUTS, add_units
from impress.outputs import Beside, beside_help


def _written_map(path) -> bool:
    from impress.characters.maps import is_written_map

    return is_written_map(path)


MAP_TOML = Beside(".map.toml", "the joint map used", _written_map)

HELP = "retarget a motion onto a character or another skeleton"
DESCRIPTION = ("Retarget MOTION (BVH, capture or variant layer) onto CHARACTER (a character asset from `impress "
               "character`, or any BVH/USD skeleton): each mapped bone's world direction follows the source's, "
               "twist from the source, root travel and height scaled by the legs. Joints are matched automatically "
               "for common naming schemes unless --map gives MAP.toml ([joints] table of \"TARGET JOINT\" = "
               "\"SOURCE JOINT\" lines); the map used is printed and written beside OUT as OUT.map.toml.")


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("motion", metavar="MOTION", help="BVH file, capture layer or variant layer")
    p.add_argument("--to", required=True, metavar="CHARACTER", help="character asset (.usda/.usdc), or a BVH / USD "
                   "motion file whose skeleton to retarget onto")
    p.add_argument("--map", metavar="MAP.toml", help="joint map (default: matched automatically)")
    p.add_argument("-o", "--output", required=True, metavar="OUT.usdc", help=beside_help(
        "OUT.usdc or OUT.usda", [MAP_TOML], "OUT.usdc") + " (unless --map names that file: it is left as it is)")
    p.add_argument("--name", help="asset name: the SkelRoot prim's name (default: the output's stem)")
    add_units(p, "a BVH motion")
    p.add_argument("--to-units", metavar="UNIT|FACTOR", help="length unit of a BVH target (default: --units)")


def main(a: argparse.Namespace) -> int:
    import os

    from impress import units
    from impress.outputs import OutputPlan
    from impress.usd.retargets import retarget_files

    to_units = units.check_units(a.to_units) if a.to_units else None
    plan = OutputPlan(inputs=[a.motion, a.to, *([a.map] if a.map else [])])
    given_map = a.map is not None and os.path.exists(a.map) and os.path.exists(MAP_TOML.path(a.output)) and \
        os.path.samefile(a.map, MAP_TOML.path(a.output))
    plan.file(a.output, "-o", USD_OUTPUTS, beside=[] if given_map else [MAP_TOML])
    with plan.protected():
        info = retarget_files(a.motion, a.to, a.output, map_path=a.map, units=a.units, target_units=to_units,
                              name=a.name)
    what = "plays the character" if info["character"] else "a capture layer of the target's skeleton"
    print(f"{info['output']}: {info['frames']} frames at {info['fps']:g} fps ({what}); {info['mapped']} of "
          f"{info['target_joints']} joints mapped, leg ratio {info['leg_ratio']:.3f}; reference poses: source "
          f"{info['reference_poses']['source']}, target {info['reference_poses']['target']}")
    print(f"joint map (edit and pass back with --map): {info['map_path']}")
    print(info["map"], end="")
    return 0

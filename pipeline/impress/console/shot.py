"""`impress shot`: a shot layer of agents looping a library's variants (value clips, root motion)."""

from __future__ import annotations

import argparse

from impress.console.options import positive_int
from impress.outputs import Beside, beside_help


def _own_manifest(path):
    from impress.usd.shots import is_shot_manifest

    return is_shot_manifest(path)


MANIFEST = Beside(".manifest.usda", "the shot's clip manifest", _own_manifest)

HELP = "a shot of agents looping a library's variants in place, travelling on their transforms"


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("library", metavar="LIBRARY_DIR", help="a library folder (library.json and its asset root)")
    p.add_argument("-o", "--output", required=True, metavar="SHOT.usda",
                   help=beside_help("the shot layer to write", [MANIFEST], "SHOT.usda"))
    p.add_argument("--agents", type=positive_int, metavar="N",
                   help="how many agents (needed without a layout; with one, it must fit its counts)")
    p.add_argument("--frames", required=True, metavar="START:END", help="the shot's frames, both played (1001:1240)")
    p.add_argument("--seed", type=int, default=0, metavar="S",
                   help="seed of the random variants, offsets (0); the same seed writes the same bytes")
    p.add_argument("--layout", metavar="LAYOUT.toml", help="groups and agents: variants, counts, starts, "
                   "headings, paths, offsets (see README); default a grid of random variants")


def main(a: argparse.Namespace) -> int:
    from impress.batch.manifest import read_library
    from impress.outputs import OutputPlan
    from impress.usd.shots import SHOT_SUFFIXES, make_shot

    lib = read_library(a.library)
    plan = OutputPlan(inputs=[a.library, *([a.layout] if a.layout else [])], files=lib.files())
    plan.file(a.output, "-o", SHOT_SUFFIXES, beside=[MANIFEST])
    with plan.protected():
        out, agents = make_shot(a.library, a.output, agents=a.agents, frames=a.frames, seed=a.seed,
                                layout=a.layout)
    print(f"{out}: {len(agents)} agents, frames {a.frames}")
    return 0

"""`impress shot`: a shot layer of agents looping a library's variants (value clips, root motion)."""

from __future__ import annotations

import argparse

from impress.console.options import positive_int

HELP = "a shot of agents looping a library's variants in place, travelling on their transforms"


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("library", metavar="LIBRARY_DIR", help="a library folder (library.json and its asset root)")
    p.add_argument("-o", "--output", required=True, metavar="SHOT.usda", help="the shot layer to write")
    p.add_argument("--agents", type=positive_int, metavar="N",
                   help="how many agents (needed without a layout; with one, it must fit its counts)")
    p.add_argument("--frames", required=True, metavar="START:END", help="the shot's frames, both played (1001:1240)")
    p.add_argument("--seed", type=int, default=0, metavar="S",
                   help="seed of the random variants, offsets (0); the same seed writes the same bytes")
    p.add_argument("--layout", metavar="LAYOUT.toml", help="groups and agents: variants, counts, starts, "
                   "headings, paths, offsets (see README); default a grid of random variants")


def main(a: argparse.Namespace) -> int:
    from impress.usd.shots import make_shot

    out, agents = make_shot(a.library, a.output, agents=a.agents, frames=a.frames, seed=a.seed, layout=a.layout)
    print(f"{out}: {len(agents)} agents, frames {a.frames}")
    return 0

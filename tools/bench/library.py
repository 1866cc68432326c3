"""Benchmark: a 100-variant library of real walks (Bandai normal as the standard; sad, happy, angry,
tired at 25 weights each, and the standard), without renders or features, built serially (the same
task functions in one process, no Dask) and on Dask LocalClusters of 1 and 2 worker processes started
by the library's own dask_client; with --baseline, the same against an older checkout, side by side.

Each round runs each side in a fresh process of its own (alternating which goes first): it sets itself
up as that version's `impress` command does (session5-base tuned the allocator; today nothing), builds
`--builds` times serially, then for each cluster size starts the cluster, builds once to warm the
workers up and `--builds` times timed, and closes it before the next (so no idle cluster shares the
cores with the one measured). Reports medians of wall and CPU time (this process and the workers),
the new/old ratio of each, round by round for the 2-worker cluster, and cluster start-up times.

    .venv/bin/python tools/bench/library.py [--baseline ../base-old] [--rounds 5] [--builds 3] [--workers 1 2]
        [--dask-config distributed.worker.profile.enabled=False ...]
    (git worktree add ../base-old session5-base  makes the baseline's checkout)

--dask-config adds a side: this checkout again, with those Dask settings in its process (what a user can
set in Dask's own configuration, e.g. DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED=False), to measure
what a Dask default costs here.
"""

from __future__ import annotations

import argparse
import ast
import json
import os
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import CHECKOUT, ONE_THREAD_ENV, as_the_command_ran, git_describe, run_side, sides, use_tree  # noqa: E402

IMPRESSIONS = ("sad", "happy", "angry", "tired")
WEIGHTS = [round(-1.0 + 0.1 * i, 2) for i in range(25)]  # -1.0 .. 1.4
BANDAI = CHECKOUT / "pipeline" / "impress" / "data" / "bvh" / "bandai"


def write_spec(folder: Path) -> Path:
    """The benchmark's spec, the same file for both sides (absolute paths to this checkout's walks)."""
    lines = ['name = "walker"', f'standard = "{BANDAI / "dataset-1_walk_normal_001.bvh"}"',
             f"weights = {WEIGHTS}", "[impressions]"]
    lines += [f'{i} = "{BANDAI / f"dataset-1_walk_{i}_001.bvh"}"' for i in IMPRESSIONS]
    spec = folder / "bench.toml"
    spec.write_text("\n".join(lines) + "\n")
    return spec


# ---- one side, in its own process ----------------------------------------------------------------------
def side(tree: Path, spec: Path, builds: int, workers: list[int], config: dict) -> dict:
    module = use_tree(tree)
    setup = as_the_command_ran(module)
    if config:
        import dask

        dask.config.set(config)
        setup += f"; Dask config {config}"
    graph, library = module("batch.graph"), module("batch.library")
    tmp = Path(tempfile.mkdtemp(prefix="impress-bench-library-"))

    def cpu(client) -> float:
        own = time.process_time()
        return own + (sum(client.run(time.process_time).values()) if client is not None else 0.0)

    def build(out: Path, **kw) -> tuple[float, float]:
        shutil.rmtree(out, ignore_errors=True)
        c, t = cpu(kw.get("client")), time.perf_counter()
        library.build_library(spec, out, render=False, features=False, progress=False, **kw)
        return time.perf_counter() - t, cpu(kw.get("client")) - c

    try:
        runs: dict[str, list[tuple[float, float]]] = {}
        build(tmp / "warm", scheduler="serial")  # imports, caches
        runs["serial"] = [build(tmp / "serial", scheduler="serial") for _ in range(builds)]
        starts = {}
        for n in workers:
            t = time.perf_counter()
            with graph.dask_client(None, n) as client:
                starts[n] = time.perf_counter() - t
                build(tmp / f"warm{n}", client=client)  # workers import the stages once
                runs[f"dask{n}"] = [build(tmp / f"dask{n}", client=client) for _ in range(builds)]
        return {"setup": setup, "runs": runs, "starts": starts}
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


# ---- the comparison ------------------------------------------------------------------------------------
def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", metavar="PATH", help="an older checkout to compare with (e.g. session5-base)")
    ap.add_argument("--rounds", type=int, default=5, help="rounds (a fresh process per side and round)")
    ap.add_argument("--builds", type=int, default=3, help="timed builds of each kind per side and round")
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--dask-config", metavar="KEY=VALUE", action="append", default=[],
                    help="add a side: this checkout with these Dask settings (repeat the option for several)")
    ap.add_argument("--side", metavar="PATH", help=argparse.SUPPRESS)  # internal: run one side
    ap.add_argument("--spec", help=argparse.SUPPRESS)
    a = ap.parse_args()
    config = dict(_setting(kv) for kv in a.dask_config)
    if a.side:
        print(json.dumps(side(Path(a.side), Path(a.spec), a.builds, a.workers, config)))
        return
    tmp = Path(tempfile.mkdtemp(prefix="impress-bench-library-"))
    try:
        spec = write_spec(tmp)
        variants = 1 + len(IMPRESSIONS) * len(WEIGHTS)
        trees = [(label, tree, []) for label, tree in sides(a.baseline)]
        if a.dask_config:
            trees.append(("new+cfg", trees[-1][1], [x for kv in a.dask_config for x in ("--dask-config", kv)]))
        print(f"library: {variants} variants (100 blends + the standard), no renders, no features; "
              f"{os.cpu_count()} CPUs; {a.rounds} rounds of {a.builds} builds per kind, medians")
        for label, tree, _ in trees:
            print(f"  {label}: {tree} ({git_describe(tree)})")
        got: dict[str, list[dict]] = {label: [] for label, _, _ in trees}
        for r in range(a.rounds):
            order = trees if r % 2 == 0 else trees[::-1]
            for label, tree, extra in order:
                got[label].append(run_side(Path(__file__), tree, ["--spec", str(spec), "--builds", str(a.builds),
                                                                  "--workers", *map(str, a.workers), *extra]))
        report(got, variants, a.rounds)
        print(f"load average at the end: {os.getloadavg()[0]:.2f} ({os.cpu_count()} CPUs); one BLAS and one USD "
              f"thread in every process ({', '.join(f'{k}={v}' for k, v in ONE_THREAD_ENV.items())})")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _setting(text: str) -> tuple[str, object]:
    """'key=value' with the value as Python reads it (False, None, 1.5), else as text ('2s')."""
    key, _, value = text.partition("=")
    try:
        return key, ast.literal_eval(value)
    except (ValueError, SyntaxError):
        return key, value


def report(got: dict[str, list[dict]], variants: int, rounds: int) -> None:
    kinds = list(got["new"][0]["runs"])
    wall = {s: {k: statistics.median(w for g in gs for w, _ in g["runs"][k]) for k in kinds} for s, gs in got.items()}
    cpu = {s: {k: statistics.median(c for g in gs for _, c in g["runs"][k]) for k in kinds} for s, gs in got.items()}
    for s, gs in got.items():
        print(f"{s}: {gs[0]['setup']}; LocalCluster start-up " + ", ".join(
            f"{n} worker(s) {statistics.median(g['starts'][n] for g in gs):.2f} s" for n in gs[0]["starts"]))
    others = [s for s in got if s != "old"] if "old" in got else []
    print(f"{'run':<8}" + "".join(f"{s + ' wall s':>15}{s + ' CPU s':>14}" for s in got)
          + "".join(f"{s + '/old wall':>17}{s + '/old CPU':>16}" for s in others))
    for k in kinds:
        print(f"{k:<8}" + "".join(f"{wall[s][k]:15.3f}{cpu[s][k]:14.3f}" for s in got)
              + "".join(f"{wall[s][k] / wall['old'][k]:17.3f}{cpu[s][k] / cpu['old'][k]:16.3f}" for s in others))
    for s in others:
        for k in kinds:
            if k.startswith("dask"):
                per_round = [statistics.median(w for w, _ in got[s][r]["runs"][k])
                             / statistics.median(w for w, _ in got["old"][r]["runs"][k]) for r in range(rounds)]
                print(f"{s}/old wall, {k}, round by round: " + " ".join(f"{x:.3f}" for x in per_round))
    for s in got:
        if "dask1" in wall[s] and "dask2" in wall[s]:
            print(f"{s}: {variants / wall[s]['dask2']:.1f} variants/s on 2 workers; 2 workers / 1 worker speed-up "
                  f"{wall[s]['dask1'] / wall[s]['dask2']:.2f}x")


if __name__ == "__main__":
    main()

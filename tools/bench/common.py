"""Helpers shared by the benchmarks (each script puts this folder on sys.path by being run from it).

A benchmark that compares this checkout with an older one (`--baseline PATH`, e.g. a worktree of the
tag session5-base) runs each side in a fresh subprocess of its own, round after round in alternating
order: both versions register a USD plugin named "impress", and the older one's package is named
`pipeline`, so they cannot share a process (nor should they share an allocator's or a cluster's state).
"""

from __future__ import annotations

import importlib
import json
import os
import statistics
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
CHECKOUT = HERE.parents[1]  # this checkout (the new side)

# One BLAS/OpenMP thread and one USD thread in a benchmark's own process, as every worker has them: a
# serial baseline is then one core, like one single-threaded worker. Set before numpy or pxr loads.
ONE_THREAD_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
                  "PXR_WORK_THREAD_LIMIT": "1", "TF_ENV_SETTING_ALERTS_ENABLED": "0"}


def timed(fn: Callable[[], Any], repeat: int) -> tuple[float, Any]:
    """Median wall time of `repeat` calls of fn, and the last call's result."""
    times, out = [], None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times), out


def tree_package(tree: str | os.PathLike) -> tuple[str, Path]:
    """(package name, its sys.path entry) of a checkout: `impress` under pipeline/ (now), or the package
    `pipeline` itself (session5-base and before)."""
    tree = Path(tree).resolve()
    if (tree / "pipeline" / "impress" / "__init__.py").is_file():
        return "impress", tree / "pipeline"
    if (tree / "pipeline" / "__init__.py").is_file():
        return "pipeline", tree
    raise SystemExit(f"{tree}: not a checkout of impress (no pipeline/impress/ nor pipeline/__init__.py)")


def use_tree(tree: str | os.PathLike) -> Callable[[str], Any]:
    """Import the pipeline of the checkout at `tree` in this process (and in the processes it starts,
    Dask workers included, through PYTHONPATH); returns a function importing one of its modules by its
    name inside the package ('batch.library')."""
    name, entry = tree_package(tree)
    sys.path.insert(0, str(entry))
    os.environ["PYTHONPATH"] = os.pathsep.join([str(entry), *filter(None, [os.environ.get("PYTHONPATH")])])
    return lambda module: importlib.import_module(f"{name}.{module}")


def as_the_command_ran(module: Callable[[str], Any]) -> str:
    """This process set up as that version's `impress` command set up its own: session5-base tuned
    glibc malloc's thresholds (runtime.tune_allocator) in every command; today nothing is changed."""
    tune = getattr(module("runtime"), "tune_allocator", None)
    return "allocator tuned (tune_allocator)" if tune is not None and tune() else "stock process"


def run_side(script: Path, tree: Path, args: Sequence[str]) -> dict:
    """Run `script --side TREE ARGS` in a fresh process (one thread env); its last stdout line, as JSON."""
    env = {**os.environ, **ONE_THREAD_ENV}
    env.pop("PYTHONPATH", None)
    proc = subprocess.run([sys.executable, str(script), "--side", str(tree), *args], capture_output=True,
                          text=True, env=env, cwd=CHECKOUT)
    if proc.returncode != 0:
        raise SystemExit(f"{script.name} --side {tree} failed ({proc.returncode}):\n{proc.stderr[-4000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def sides(baseline: str | None) -> list[tuple[str, Path]]:
    """[("new", this checkout)] and, with a baseline, ("old", that checkout) first."""
    out = [("new", CHECKOUT)]
    if baseline:
        out.insert(0, ("old", Path(baseline).resolve()))
    return out


def git_describe(tree: Path) -> str:
    proc = subprocess.run(["git", "-C", str(tree), "describe", "--always", "--tags", "--dirty"],
                          capture_output=True, text=True)
    return proc.stdout.strip() or "?"

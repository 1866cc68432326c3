"""Benchmark: variants per second for a 100-variant library of real walks (Bandai normal as the
standard; sad, happy, angry, tired at 25 weights each), without renders, built serially in this
process (the baseline: the same task functions, no Dask) and on Dask LocalClusters of 1 and 2 worker
processes, side by side in one run (one BLAS thread everywhere: the baseline is one core, like one
single-threaded worker). Each round builds serially, then starts each LocalCluster, builds on it and
closes it before the next, so that only the cluster measured has processes on the cores. Reports
medians, the 2-worker/1-worker ratio, and the Dask overhead per task ((t_dask1 - t_serial) / tasks).
Cluster start-up is timed separately. dask_client binds each worker to a CPU of its own when the
cluster has one worker per CPU (PinnedWorker: the 2 workers on a 2-CPU machine), not a smaller one;
so the ratio is also given against a 1-worker cluster bound to one CPU ("dask1 bound").

    .venv/bin/python tools/bench/library.py [--repeats 3] [--builds 3] [--workers 1 2] [--no-bound-one]
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

# One BLAS/OpenMP thread in this process too, as Dask gives each worker: the serial baseline is then
# one core, like one single-threaded worker (set before numpy is imported).
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"
# And USD on one thread, as in every worker: impress.runtime.ONE_USD_THREAD_ENV, set before pxr loads.
os.environ.update({"PXR_WORK_THREAD_LIMIT": "1", "TF_ENV_SETTING_ALERTS_ENABLED": "0"})
sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "pipeline"))

from impress.batch.graph import bound_cpus, dask_client  # noqa: E402
from impress.batch.library import _auto_chunk, build_library  # noqa: E402
from impress.batch.worker_setup import PinnedWorker  # noqa: E402
from impress.runtime import ONE_USD_THREAD_ENV, tune_allocator, usable_cpus  # noqa: E402
from impress.sample_data import bvh_file  # noqa: E402

IMPRESSIONS = ("sad", "happy", "angry", "tired")
WEIGHTS = [round(-1.0 + 0.1 * i, 2) for i in range(25)]  # -1.0 .. 1.4


def write_spec(folder: Path) -> Path:
    lines = ['name = "walker"', f'standard = "{bvh_file("bandai/dataset-1_walk_normal_001.bvh")}"',
             f"weights = {WEIGHTS}", "[impressions]"]
    lines += [f'{i} = "{bvh_file(f"bandai/dataset-1_walk_{i}_001.bvh")}"' for i in IMPRESSIONS]
    spec = folder / "bench.toml"
    spec.write_text("\n".join(lines) + "\n")
    return spec


def bound_note() -> str:
    """Whether dask_client binds the 2-worker cluster on this machine (graph.bound_cpus)."""
    return "the 2 workers are bound too, a CPU each" if bound_cpus(2) else \
        f"the 2 workers are not bound: {len(usable_cpus())} CPUs here"


def _cpu(client) -> float:
    """CPU seconds used so far by this process and, with a client, by every worker process."""
    own = time.process_time()
    return own + (sum(client.run(time.process_time).values()) if client is not None else 0.0)


def timed_build(spec: Path, out: Path, **kw) -> tuple[float, float]:
    """(wall seconds, CPU seconds of this process and the workers) of one build from scratch."""
    shutil.rmtree(out, ignore_errors=True)
    client = kw.get("client")
    c = _cpu(client)
    t = time.perf_counter()
    build_library(spec, out, render=False, features=False, progress=False, **kw)  # blends only (issue 7)
    wall = time.perf_counter() - t
    return wall, _cpu(client) - c


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3, help="rounds (a fresh cluster of each size per round)")
    ap.add_argument("--builds", type=int, default=3, help="timed builds of each kind per cluster and round")
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--no-bound-one", dest="bound_one", action="store_false",
                    help="skip the 1-worker cluster bound to one CPU (the baseline dask_client would bind on a "
                    "1-CPU machine; it binds a cluster only when it has a worker per CPU)")
    a = ap.parse_args()
    # This process runs the serial baseline as one worker would: the allocator as the impress command
    # runs it (pipeline/impress/runtime.py).
    print(f"allocator tuned as the impress command runs (pipeline/impress/runtime.py): {tune_allocator()}")
    assert all(os.environ.get(k) == v for k, v in ONE_USD_THREAD_ENV.items()), "USD thread settings drifted"
    tmp = Path(tempfile.mkdtemp(prefix="impress-bench-library-"))
    try:
        spec = write_spec(tmp)
        variants = 1 + len(IMPRESSIONS) * len(WEIGHTS)
        tasks = variants + 2 * (1 + len(IMPRESSIONS))  # + load and analyze per input
        print(f"library: {variants} variants (100 blends + the standard), {tasks} tasks, no renders; "
              f"{os.cpu_count()} CPUs; {a.repeats} rounds of {a.builds} builds, medians")
        timed_build(spec, tmp / "warm", scheduler="serial")  # imports, caches
        runs: dict[str, list[float]] = {}
        starts: dict[int, list[float]] = {}
        rounds: dict[tuple[str, int], list[float]] = {}  # wall times of each kind in each round
        # Interleaved repeats: a change in the machine's load hits every configuration alike. Each
        # round starts each cluster afresh (the LocalCluster build_library itself starts) and closes it
        # before the next, so no other cluster's processes share the cores with the one measured.
        for r in range(a.repeats):
            for _ in range(a.builds):
                runs.setdefault("serial", []).append(timed_build(spec, tmp / f"serial{r}", scheduler="serial"))
            for n, bound in [(n, False) for n in a.workers] + ([(1, True)] if a.bound_one else []):
                t = time.perf_counter()
                with dask_client(None, n) as client:
                    if bound:  # the 1-worker cluster bound to a CPU, as dask_client binds a full machine's
                        client.register_plugin(PinnedWorker(usable_cpus()[:1]))
                    else:
                        starts.setdefault(n, []).append(time.perf_counter() - t)
                    timed_build(spec, tmp / f"warm{n}", client=client)  # workers import the stages once
                    for _ in range(a.builds):
                        for chunk, tag in ((None, " bound"),) if bound else ((None, ""), (1, " chunk=1")):
                            runs.setdefault(f"dask{n}{tag}", []).append(
                                timed_build(spec, tmp / f"dask{n}_{r}", client=client, chunk=chunk))
                            rounds.setdefault((f"dask{n}{tag}", r), []).append(runs[f"dask{n}{tag}"][-1][0])
        for n, v in starts.items():
            print(f"  (LocalCluster of {n} worker(s) starts in {statistics.median(v):.2f} s, median)")
        results = {k: statistics.median(w for w, _ in v) for k, v in runs.items()}
        cpu = {k: statistics.median(c for _, c in v) for k, v in runs.items()}
        print(f"{'run':<18} {'median s':>9} {'variants/s':>11} {'CPU s':>7} {'CPU ms/variant':>15}")
        for k, v in results.items():
            print(f"{k:<18} {v:9.3f} {variants / v:11.1f} {cpu[k]:7.3f} {cpu[k] / variants * 1e3:15.2f}")
        size = _auto_chunk(100)
        blend_tasks = tasks - 100 + len(IMPRESSIONS) * -(-len(WEIGHTS) // size)  # the default chunks
        if "dask1" in results:
            for label, table in (("wall", results), ("CPU", cpu)):
                over1 = (table["dask1 chunk=1"] - table["serial"]) / tasks * 1e3
                over = (table["dask1"] - table["serial"]) / blend_tasks * 1e3
                print(f"Dask overhead per task ({label}, 1 worker vs serial): {over1:.2f} ms with a task per "
                      f"blend ({tasks} tasks); {over:.2f} ms with the default chunks ({blend_tasks} tasks)")
        if "dask1" in results and "dask2" in results:
            print(f"2 workers / 1 worker speed-up: {results['dask1'] / results['dask2']:.2f}x default chunks, "
                  f"{results['dask1 chunk=1'] / results['dask2 chunk=1']:.2f}x a task per blend (target >= 1.7x)")
            per_round = [statistics.median(rounds[("dask1", r)]) / statistics.median(rounds[("dask2", r)])
                         for r in range(a.repeats)]
            print("  the same, round by round (default chunks): " + " ".join(f"{x:.2f}" for x in per_round))
            if "dask1 bound" in results:
                print(f"  the same against a 1-worker cluster bound to one CPU ({bound_note()}): "
                      f"{results['dask1 bound'] / results['dask2']:.2f}x")
        print(f"load average during the run: {os.getloadavg()[0]:.2f} (this machine has {os.cpu_count()} CPUs)")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()

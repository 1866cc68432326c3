"""Shots at crowd scale: authoring, file sizes, and posing every agent at one frame in a fresh process.

    .venv/bin/python tools/bench/shot.py [--library LIB_DIR] [--agents 1000 10000] [--frames 1:240]
                                         [--rounds 5] [--frame 120]

Without --library, the small test library (impress/data/library/small.toml: 8 variants of the Bandai
walk) is built once into a temporary folder. For each agent count:

* author: `make_shot` in a fresh process (random variants and offsets on a grid), its own time apart
  from the process's start and imports, and the whole process's wall time; median of --rounds.
* sizes: the shot layer and its clip manifest, bytes.
* evaluate, in a fresh process that imports only pxr: open the stage (composition: references,
  variants, payloads, clips), then UsdSkel.Cache.Populate and ComputeJointSkelTransforms for every
  agent at --frame, plus the agent's local-to-world transform. Beside it, the baseline: the same
  agents referencing the same asset root and variants, without the clips (each plays its travelling
  variant layer through the payload, as a hand-made reference would): the price of the value clips.
  Sides alternate round by round; medians and the shot / baseline ratios, of wall and of CPU time
  (user + system: steadier than wall on a shared machine; the evaluation is one USD thread's work
  or more, PXR_WORK_THREAD_LIMIT as the environment has it).

Prints one JSON object.
"""

from __future__ import annotations

import argparse
import json
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PY = sys.executable

AUTHOR = r"""
import json, sys, time
t0 = time.perf_counter()
sys.path.insert(0, {pipeline!r})
from impress.usd.shots import make_shot
t1, c1 = time.perf_counter(), time.process_time()
make_shot({lib!r}, {out!r}, agents={n}, frames={frames!r}, seed={seed})
t2, c2 = time.perf_counter(), time.process_time()
print(json.dumps({{"import_s": t1 - t0, "author_s": t2 - t1, "author_cpu_s": c2 - c1}}))
"""

EVALUATE = r"""
import json, sys, time
t0 = time.perf_counter()
from pxr import Usd, UsdGeom, UsdSkel
t1, c1 = time.perf_counter(), time.process_time()
stage = Usd.Stage.Open(sys.argv[1])
t2, c2 = time.perf_counter(), time.process_time()
tc = Usd.TimeCode(float(sys.argv[2]))
cache, xf = UsdSkel.Cache(), UsdGeom.XformCache(tc)
joints = 0
for prim in stage.GetDefaultPrim().GetChildren():
    cache.Populate(UsdSkel.Root(prim), Usd.PrimDefaultPredicate)
    query = cache.GetSkelQuery(UsdSkel.Skeleton(prim.GetChild("Skeleton")))
    joints += len(query.ComputeJointSkelTransforms(tc))
    xf.GetLocalToWorldTransform(prim)
t3, c3 = time.perf_counter(), time.process_time()
print(json.dumps({"import_s": t1 - t0, "open_s": t2 - t1, "pose_s": t3 - t2, "open_cpu_s": c2 - c1,
                  "pose_cpu_s": c3 - c2, "joints": joints}))
"""


def run_json(args: list[str]) -> tuple[dict, float, float]:
    """The process's JSON line, its wall time and its CPU time (user + system)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    out = subprocess.run(args, capture_output=True, text=True, check=True)
    wall = time.perf_counter() - t
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return json.loads(out.stdout.strip().splitlines()[-1]), wall, cpu


def build_library(folder: Path) -> Path:
    sys.path.insert(0, str(ROOT / "pipeline"))
    from impress.batch.graph import dask_client
    from impress.batch.library import build_library as build
    from impress.sample_data import PACKAGE_DATA

    with dask_client(None, 2) as client:
        build(PACKAGE_DATA / "library" / "small.toml", folder / "walker", client=client, render=False, progress=False)
    return folder / "walker"


def without_clips(shot: Path, out: Path) -> Path:
    """The baseline layer: the shot's agents with their references, variants and transforms, no clips."""
    from pxr import Sdf

    layer = Sdf.Layer.FindOrOpen(str(shot))
    copy = Sdf.Layer.CreateAnonymous(".usda")
    copy.TransferContent(layer)
    with Sdf.ChangeBlock():
        for agent in copy.GetPrimAtPath("/shot").nameChildren:
            for skel in agent.nameChildren:
                for anim in skel.nameChildren:
                    anim.ClearInfo("clips")
                    anim.inheritPathList.ClearEdits()
    copy.Export(str(out))
    return out


def median(rows: list[dict], key: str) -> float:
    return statistics.median(r[key] for r in rows)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--library", type=Path)
    ap.add_argument("--agents", type=int, nargs="+", default=[1000, 10000])
    ap.add_argument("--frames", default="1:240")
    ap.add_argument("--frame", type=float, default=120.0)
    ap.add_argument("--rounds", type=int, default=5)
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        lib = a.library or build_library(tmp)
        sys.path.insert(0, str(ROOT / "pipeline"))
        report: dict = {"library": str(lib), "frames": a.frames, "frame": a.frame, "rounds": a.rounds, "counts": {}}
        for n in a.agents:
            out = tmp / f"shot{n}.usda"
            author = []
            for r in range(a.rounds):
                code = AUTHOR.format(pipeline=str(ROOT / "pipeline"), lib=str(lib), out=str(out), n=n,
                                     frames=a.frames, seed=r)
                row, wall, cpu = run_json([PY, "-c", code])
                author.append({**row, "process_s": wall, "process_cpu_s": cpu})
            base = without_clips(out, tmp / f"plain{n}.usda")
            sides: dict[str, list[dict]] = {"shot": [], "baseline": []}
            for r in range(a.rounds):
                order = ("shot", "baseline") if r % 2 == 0 else ("baseline", "shot")
                for side in order:
                    row, wall, cpu = run_json([PY, "-c", EVALUATE, str(out if side == "shot" else base), str(a.frame)])
                    sides[side].append({**row, "process_s": wall, "process_cpu_s": cpu})
            keys = ("import_s", "open_s", "pose_s", "open_cpu_s", "pose_cpu_s", "process_s", "process_cpu_s")
            ev = {side: {k: round(median(rows, k), 4) for k in keys} for side, rows in sides.items()}
            for k in ("open_s", "pose_s", "open_cpu_s", "pose_cpu_s", "process_s", "process_cpu_s"):
                ev[f"ratio_{k}"] = round(ev["shot"][k] / ev["baseline"][k], 3)
            ev["joints"] = sides["shot"][0]["joints"]
            report["counts"][n] = {
                "author": {k: round(median(author, k), 4)
                           for k in ("import_s", "author_s", "author_cpu_s", "process_s", "process_cpu_s")},
                "author_rounds_s": [round(r["author_s"], 3) for r in author],
                "bytes": {"shot": out.stat().st_size,
                          "manifest": out.with_name(f"{out.stem}.manifest.usda").stat().st_size},
                "evaluate": ev,
                "evaluate_rounds_cpu_s": {s: [round(r["open_cpu_s"] + r["pose_cpu_s"], 3) for r in rows]
                                      for s, rows in sides.items()},
            }
            print(json.dumps({n: report["counts"][n]}), file=sys.stderr)
    print(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()

"""Whole-process times of short commands (issue 14): what a user waits for, start-up included.

    .venv/bin/python tools/bench/startup.py [--runs 9] [--baseline OLD_CHECKOUT] [--bpy-python PY]

Each command runs as a fresh subprocess, `--runs` times, the variants interleaved round by round (this
machine is shared and noisy: compare medians within one run). Timed, on 131_02.bvh (CMU, 31 joints,
1247 frames):
  help     impress --help                     goal <= 0.2 s
  inspect  impress inspect 131_02.bvh         goal <= 0.4 s
  ingest   impress ingest 131_02.bvh -o x.usdc  goal <= 0.4 s
and, beside each, the same command from an older checkout (`--baseline`, e.g. a worktree of the tag
session5-base, whose package is `pipeline`), run by this venv's python, and `python -c pass` (the
interpreter's own floor). With `--bpy-python` (a python that can `import bpy`; PyPI `bpy` 4.5 for
Python 3.11, about 370 MB: `python -m venv /tmp/bpy && /tmp/bpy/bin/pip install bpy==4.5.0`), also
Blender's BVH import + USD export of the same file in one process, and the ratio to impress ingest.
Prints a table and a JSON summary.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "pipeline"))

from impress import sample_data  # noqa: E402

BLENDER = """
import sys, bpy
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.import_anim.bvh(filepath=sys.argv[1])
bpy.ops.wm.usd_export(filepath=sys.argv[2])
"""


def commands(bvh: Path, out: Path, baseline: Path | None, bpy_python: str | None) -> dict[str, list[str]]:
    impress = [str(Path(sys.executable).with_name("impress"))]
    cmds = {
        "python": [sys.executable, "-c", "pass"],
        "help": [*impress, "--help"],
        "inspect": [*impress, "inspect", str(bvh)],
        "ingest": [*impress, "ingest", str(bvh), "-o", str(out / "new.usdc")],
    }
    if baseline is not None:
        old = [sys.executable, "-c", f"import sys; sys.path.insert(0, {str(baseline)!r}); sys.argv[0] = 'impress'; "
               "from pipeline.cli import main; sys.exit(main())"]
        cmds.update({"help_old": [*old, "--help"], "inspect_old": [*old, "inspect", str(bvh)],
                     "ingest_old": [*old, "ingest", str(bvh), "-o", str(out / "old.usdc")]})
    if bpy_python:
        cmds["blender"] = [bpy_python, "-c", BLENDER, str(bvh), str(out / "blender.usdc")]
    return cmds


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=9)
    ap.add_argument("--baseline", type=Path, help="an older checkout to run side by side (its package: pipeline)")
    ap.add_argument("--bpy-python", help="a python with the PyPI bpy module, for Blender's import + export")
    args = ap.parse_args()
    bvh = sample_data.bvh_file("cmu/131_02.bvh") if sample_data.shared_data() else sample_data.bvh_file(
        "cmu/131_01.bvh")
    times: dict[str, list[float]] = {}
    # As an installed tool runs: with its bytecode cached (pip compiles a wheel's modules when it
    # installs it; a shell with PYTHONDONTWRITEBYTECODE set would recompile every module every run).
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    with tempfile.TemporaryDirectory() as tmp:
        cmds = commands(bvh, Path(tmp), args.baseline, args.bpy_python)
        for name, cmd in cmds.items():  # one untimed run each: disk caches warm, errors seen once
            proc = subprocess.run(cmd, capture_output=True, text=True, env=env)
            if proc.returncode != 0:
                raise SystemExit(f"{name}: exit {proc.returncode}: {proc.stderr[-500:]}")
        for _ in range(args.runs):
            for name, cmd in cmds.items():
                t = time.perf_counter()
                subprocess.run(cmd, capture_output=True, check=True, env=env)
                times.setdefault(name, []).append(time.perf_counter() - t)
    med = {k: statistics.median(v) for k, v in times.items()}
    goals = {"help": 0.2, "inspect": 0.4, "ingest": 0.4}
    print(f"{bvh.name}, {args.runs} runs each, interleaved; median [min-max] seconds, whole process")
    for name, v in times.items():
        goal = f"  goal <= {goals[name]} s: {'met' if med[name] <= goals[name] else 'MISSED'}" if name in goals else ""
        print(f"  {name:12s} {med[name]:.3f} [{min(v):.3f}-{max(v):.3f}]{goal}")
    ratios = {f"{k}_old/{k}": med[f"{k}_old"] / med[k] for k in goals if f"{k}_old" in med}
    if "blender" in med:
        ratios["blender/ingest"] = med["blender"] / med["ingest"]
    for k, r in ratios.items():
        print(f"  {k:20s} {r:.2f}x")
    print(json.dumps({"file": bvh.name, "runs": args.runs, "median_s": med, "ratios": ratios}))


if __name__ == "__main__":
    main()

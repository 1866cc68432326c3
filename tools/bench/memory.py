"""Peak memory of whole `impress` processes on a long take (issue 19): a 100,000-frame BVH (131_02.bvh's
MOTION block tiled; 31 joints, 62 channels, about 50 MB, generated here and never committed) ingested to
.usdc and analysed, each command in its own process, its peak resident set size read back with
getrusage(RUSAGE_CHILDREN) (the largest of the children waited for: one child at a time, each from a
fresh helper process, so every figure is that one command's), with its wall time. Targets: ingest under
400 MB, analyze under 600 MB.

With --baseline (a checkout of an older version, package `pipeline`, e.g. a worktree of the tag
session5-base) the same commands of that version run beside, interleaved, in the same run.

    .venv/bin/python tools/bench/memory.py [--frames 100000] [--repeat 3] [--baseline /work/wt/base-old]
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "pipeline"))

from impress import sample_data  # noqa: E402

# Run one command in a child and report the child's peak RSS (ru_maxrss of RUSAGE_CHILDREN is the
# largest child this helper waited for: here the only one).
_PEAK = """
import json, resource, subprocess, sys, time
t = time.perf_counter()
rc = subprocess.run(sys.argv[1:], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
wall = time.perf_counter() - t
peak_kb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
print(json.dumps({"rc": rc.returncode, "wall_s": wall, "peak_mb": peak_kb / 1024, "err": rc.stderr.decode()[-300:]}))
"""


def tiled_take(path: Path, frames: int) -> bytes:
    """`path` with its MOTION block tiled to `frames` frames (same hierarchy, same frame time)."""
    text = path.read_bytes()
    head, _, body = text.partition(b"MOTION")
    lines = body.strip().split(b"\n")
    data = [ln.rstrip(b"\r") for ln in lines[2:] if ln.strip()]
    reps = -(-frames // len(data))
    tiled = (data * reps)[:frames]
    frame_time = lines[1].split(b":")[1].strip()
    return head + b"MOTION\nFrames: %d\nFrame Time: %s\n" % (frames, frame_time) + b"\n".join(tiled) + b"\n"


def peak(cmd: list[str]) -> dict:
    out = subprocess.run([sys.executable, "-c", _PEAK, *cmd], capture_output=True, text=True, check=True)
    res = json.loads(out.stdout)
    if res["rc"] != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({res['rc']}): {res['err']}")
    return res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=100_000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--baseline", type=Path, help="an older checkout to run side by side (its package: pipeline)")
    a = ap.parse_args()
    impress = [str(Path(sys.executable).with_name("impress"))]
    versions = {"new": impress}
    if a.baseline is not None:
        versions["old"] = [sys.executable, "-c", f"import sys; sys.path.insert(0, {str(a.baseline)!r}); "
                           "sys.argv[0] = 'impress'; from pipeline.cli import main; sys.exit(main())"]
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        bvh = tmp / "long_131_02.bvh"
        bvh.write_bytes(tiled_take(sample_data.bvh_file("cmu/131_02.bvh"), a.frames))
        results: dict[str, dict[str, list[dict]]] = {v: {"ingest": [], "analyze": []} for v in versions}
        for _ in range(a.repeat):
            for v, cmd in versions.items():  # interleaved: both versions see the same machine load
                results[v]["ingest"].append(peak([*cmd, "ingest", str(bvh), "-o", str(tmp / f"{v}.usdc")]))
                results[v]["analyze"].append(peak([*cmd, "analyze", str(bvh), "-o", str(tmp / f"{v}.csv")]))
        summary = {"frames": a.frames, "bvh_mb": round(bvh.stat().st_size / 2**20, 1), "repeat": a.repeat}
        for v, by_cmd in results.items():
            for c, runs in by_cmd.items():
                summary[f"{c}_{v}"] = {"peak_mb": round(statistics.median(r["peak_mb"] for r in runs), 1),
                                       "wall_s": round(statistics.median(r["wall_s"] for r in runs), 2)}
        if "old" in versions:
            for c in ("ingest", "analyze"):
                summary[f"{c}_peak_old/new"] = round(summary[f"{c}_old"]["peak_mb"] / summary[f"{c}_new"]["peak_mb"], 2)
                summary[f"{c}_wall_old/new"] = round(summary[f"{c}_old"]["wall_s"] / summary[f"{c}_new"]["wall_s"], 2)
        summary["targets_mb"] = {"ingest": 400, "analyze": 600}
    for k, val in summary.items():
        print(f"{k:24s} {val}")
    print(json.dumps(summary))


if __name__ == "__main__":
    main()

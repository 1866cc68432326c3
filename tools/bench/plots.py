"""The review page's plots (features and feet against weight, joint angles over a cycle), timed on the
small bundled library, beside the same plots drawn by another checkout's modules in the same process
(`--baseline PATH`: a tree whose impress/analysis/plots.py and impress/render/plots.py are loaded from
its files; the rest of impress is this checkout's). Medians of interleaved rounds.

    python tools/bench/plots.py [--rounds 5] [--baseline /work/wt/base-old-or-a-commit-worktree]
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

from common import CHECKOUT

sys.path.insert(0, str(CHECKOUT / "pipeline"))


def _module(path: Path, name: str):
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--baseline", type=Path, help="another checkout whose plot modules to time beside these")
    a = ap.parse_args()
    from impress.analysis import plots as aplots
    from impress.batch import build_library
    from impress.formats.bvh import read_bvh
    from impress.render import plots as rplots
    from impress.sample_data import bvh_file

    sides = {"new": (aplots, rplots)}
    if a.baseline:
        base = a.baseline / "pipeline" / "impress"
        sides["old"] = (_module(base / "analysis" / "plots.py", "old_aplots"),
                        _module(base / "render" / "plots.py", "old_rplots"))
    with tempfile.TemporaryDirectory() as tmp:
        lib = Path(tmp) / "lib"
        build_library(CHECKOUT / "pipeline" / "impress" / "data" / "library" / "small.toml", lib, scheduler="serial",
                      render=False, progress=False)
        rows = json.loads((lib / "features.json").read_text())
        rows = rows["rows"] if isinstance(rows, dict) else rows
        normal = read_bvh(bvh_file("bandai/dataset-1_walk_normal_001.bvh"))
        sad = read_bvh(bvh_file("bandai/dataset-1_walk_sad_001.bvh"))
        joints = rplots.busiest_joints(normal, 4)
        times: dict[str, dict[str, list[float]]] = {s: {"features": [], "joint angles": []} for s in sides}
        for _ in range(a.rounds):
            for side, (ap_, rp_) in sides.items():
                t = time.perf_counter()
                ap_.plot_features_vs_weight(rows, None, Path(tmp) / f"{side}_f.png", title="bench")
                times[side]["features"].append(time.perf_counter() - t)
                t = time.perf_counter()
                rp_.plot_joint_angles([("normal", normal), ("sad", sad)], joints, Path(tmp) / f"{side}_j.png",
                                      title="bench")
                times[side]["joint angles"].append(time.perf_counter() - t)
    for plot in ("features", "joint angles"):
        med = {s: statistics.median(times[s][plot]) for s in sides}
        line = "  ".join(f"{s} {v:.3f} s" for s, v in med.items())
        ratio = f"  old/new {med['old'] / med['new']:.2f}" if "old" in med else ""
        print(f"{plot:13s} median of {a.rounds}: {line}{ratio}")


if __name__ == "__main__":
    main()

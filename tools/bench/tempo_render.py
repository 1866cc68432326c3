"""The render cost of review frames at the motion's own time against today's N-step turntables, for the
demo library, in one process.

    .venv/bin/python tools/bench/tempo_render.py [--size 256] [--steps 12] [--fps F] [--rounds 2] [--variants N]

The demo library (impress.batch.demo_spec: the Bandai walks, 19 variants) is built once without renders.
Then, per round, every variant is rendered both ways, interleaved variant by variant (so the machine's
load hits both alike), as the library's render task does it: its layer read, then

* turntable:  render_turntable(steps=N) with its GIF (what the library rendered before: N frames
              spread over the whole variant, whatever its tempo)
* tempo:      render_sequence(fundamental_hz=...) with its preview GIF: every frame at the review
              frame rate (default the motion's own) over the variant's whole cycles

Prints one JSON object: frames made, wall and process CPU seconds per round (medians), ms per frame,
and the ratio tempo / turntable of the whole library's render time, wall and CPU.
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "pipeline"))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=256, help="square image side, as the demo spec's (256)")
    ap.add_argument("--steps", type=int, default=12, help="turntable steps, as the demo spec's (12)")
    ap.add_argument("--fps", type=float, help="review frame rate (default: the motion's own, 30 here)")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--variants", type=int, help="only the first N variants")
    a = ap.parse_args(argv)

    from impress.batch import build_demo_library
    from impress.batch.manifest import read_library
    from impress.render import gl
    from impress.render.source import load_render_input
    from impress.render.turntable import render_sequence, render_turntable

    work = Path(tempfile.mkdtemp(prefix="impress-bench-tempo-"))
    try:
        build_demo_library(work / "lib", render=False, features=False, progress=False, scheduler="serial")
        lib = read_library(work / "lib")
        variants = lib.variants[: a.variants] if a.variants else lib.variants
        motions = {v.name: load_render_input(lib.layer_path(v))[0] for v in variants}
        renderer = gl.shared_renderer(a.size, a.size)
        info = gl.renderer_info(renderer)
        render_turntable(motions[variants[0].name], work / "warm", steps=2, size=a.size)  # shaders compiled
        totals: dict[str, list[tuple[float, float, int]]] = {"turntable": [], "tempo": []}
        for r in range(a.rounds):
            acc = {"turntable": [0.0, 0.0, 0], "tempo": [0.0, 0.0, 0]}
            for i, v in enumerate(variants):
                m = motions[v.name]
                order = ("turntable", "tempo") if (r + i) % 2 == 0 else ("tempo", "turntable")
                for how in order:
                    out = work / f"{how}-{v.name}"
                    t0, c0 = time.perf_counter(), time.process_time()
                    if how == "turntable":
                        n = len(render_turntable(m, out / "frames", steps=a.steps, size=a.size, gif=out / "t.gif"))
                    else:
                        n = len(render_sequence(m, out / "frames", fps=a.fps, size=a.size, preview=out / "t.gif",
                                                fundamental_hz=v.info.get("fundamental_hz")).frames)
                    acc[how][0] += time.perf_counter() - t0
                    acc[how][1] += time.process_time() - c0
                    acc[how][2] += n
                    shutil.rmtree(out)
            for how, (w, c, n) in acc.items():
                totals[how].append((w, c, n))
        result = {"renderer": info, "size": a.size, "steps": a.steps, "fps": a.fps or "the motion's own",
                  "variants": len(variants), "rounds": a.rounds}
        for how, runs in totals.items():
            wall = statistics.median(w for w, _, _ in runs)
            cpu = statistics.median(c for _, c, _ in runs)
            n = runs[0][2]
            result[how] = {"frames": n, "wall_s": round(wall, 2), "cpu_s": round(cpu, 2),
                           "ms_per_frame_wall": round(1000 * wall / n, 1), "ms_per_frame_cpu": round(1000 * cpu / n, 1)}
        ratios_w = [t[0] / s[0] for t, s in zip(totals["tempo"], totals["turntable"], strict=True)]
        ratios_c = [t[1] / s[1] for t, s in zip(totals["tempo"], totals["turntable"], strict=True)]
        result["tempo_over_turntable"] = {"frames": round(result["tempo"]["frames"] / result["turntable"]["frames"], 2),
                                          "wall": round(statistics.median(ratios_w), 2),
                                          "cpu": round(statistics.median(ratios_c), 2)}
        print(json.dumps(result, indent=1))
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""The process settings of impress's own processes (pipeline/impress/runtime.py): with the allocator tuned, a
loop of blends from scratch page-faults nothing back in (glibc's defaults re-fault ~1.7 MB per blend in
some processes), and USD limited by the environment runs on the caller's thread alone."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from impress.runtime import ONE_USD_THREAD_ENV, tune_allocator

ROOT = Path(__file__).resolve().parents[1]

def blend_figures(layer_dir: str, warm: int = 20, timed: int = 40) -> dict:
    """In this process: minor faults and CPU per wall second over `timed` blends from scratch of the
    real normal and sad walks, each written as a layer (after `warm` untimed ones)."""
    import resource
    import time

    from impress.formats.bvh import read_bvh
    from impress.sample_data import bvh_file
    from impress.spectral import analyze, synthesize
    from impress.usd.skel import write_capture_layer

    normal = read_bvh(bvh_file("bandai/dataset-1_walk_normal_001.bvh"))
    sad = read_bvh(bvh_file("bandai/dataset-1_walk_sad_001.bvh"))

    def blend(i: int) -> None:
        r = synthesize(analyze(normal), [(analyze(sad), 0.5)])
        write_capture_layer(r.motion, os.path.join(layer_dir, f"v{i % 4}.usdc"))

    for i in range(warm):
        blend(i)
    faults = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    wall, cpu = time.perf_counter(), time.process_time()
    for i in range(timed):
        blend(i)
    return {"faults": (resource.getrusage(resource.RUSAGE_SELF).ru_minflt - faults) / timed,
            "cpu_per_wall": (time.process_time() - cpu) / (time.perf_counter() - wall)}


# A fresh process: the allocator tuned first, then the same blends.
BLENDS = textwrap.dedent(
    """
    import json, sys
    sys.path[:0] = [{root!r}, {tests!r}]
    from impress.runtime import tune_allocator
    tuned = tune_allocator()
    from test_runtime import blend_figures
    print(json.dumps({{"tuned": tuned, **blend_figures({out!r})}}))
    """
)


def _run_blends(tmp_path: Path, env: dict[str, str]) -> dict:
    code = BLENDS.format(root=str(ROOT), tests=str(ROOT / "tests"), out=str(tmp_path))
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300,
                         env={**os.environ, **env}, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc mallopt")
def test_tuned_allocator_faults_nothing_back_in_between_blends(tmp_path):
    assert tune_allocator() is True
    got = _run_blends(tmp_path, dict(ONE_USD_THREAD_ENV))
    assert got["tuned"] is True
    # Per blend from scratch (analyses, synthesis, a layer written): ~4 with the settings (the layer's
    # file), ~430 in a process whose default heap falls into returning and re-faulting its top.
    assert got["faults"] < 50
    # One USD thread, limited before USD started: nothing runs beside the blends (limited later by
    # Work.SetConcurrencyLimit, a dispatcher thread spins: 1.93 here).
    assert got["cpu_per_wall"] < 1.2

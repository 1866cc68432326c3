"""Crash safety: a library run killed with SIGKILL midway (the CLI, its LocalCluster and every worker,
the whole process group) leaves no half-written file under a final name, and a rerun finishes the
library, redoing nothing that had been completed."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from impress.batch.library import build_library
from impress.batch.store import TaskStore
from impress.sample_data import PACKAGE_DATA
from impress.usd import skel, variants
from pxr import Sdf

DATA = PACKAGE_DATA  # the bundled copies (impress/data)
SMALL = DATA / "library" / "small.toml"


def records(out: Path) -> dict[str, dict]:
    done = out / ".impress" / "done"
    found = {}
    for p in done.glob("*.json") if done.is_dir() else []:
        if p.name.startswith("."):  # a record being written (pathlib's glob shows dot-files)
            continue
        try:
            found[p.stem] = json.loads(p.read_text())
        except ValueError:  # a record can only appear whole (atomic rename)
            raise AssertionError(f"half-written record {p}") from None
    return found


def test_sigkill_midway_then_rerun_finishes_without_redoing(tmp_path):
    out = tmp_path / "lib"
    proc = subprocess.Popen(
        [sys.executable, "-m", "impress.cli", "library", str(SMALL), "-o", str(out), "--workers", "1",
         "--clip-frames", "100"],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True,
        cwd=Path(__file__).resolve().parents[1])
    # Kill once the blends are committed and some (not all) turntables are: midway through the renders.
    deadline = time.monotonic() + 90
    try:
        while time.monotonic() < deadline:
            got = records(out)
            renders = [r for r in got.values() if r.get("stage") == "render"]
            if len(renders) >= 2:
                break
            assert proc.poll() is None, proc.stderr.read().decode()
            time.sleep(0.02)
        else:
            raise AssertionError("the run made no progress in 90 s")
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the CLI, its scheduler, nannies and workers
        proc.wait()
    assert proc.returncode == -signal.SIGKILL
    at_kill = records(out)
    store = TaskStore(out)
    complete = {k: r for k, r in at_kill.items() if store.lookup(k) is not None}
    assert complete == at_kill  # every record names intact files
    assert 2 <= sum(r["stage"] == "render" for r in complete.values()) < 8
    assert not (out / "library.json").exists() and not (out / "walker.usda").exists()
    # nothing half-written under a final name: every layer there opens and holds its animation
    for layer in (out / "variants").glob("*.usdc"):
        if layer.name.startswith("."):  # a temporary the kill interrupted (swept by the rerun, below)
            continue
        assert Sdf.Layer.FindOrOpen(str(layer)) is not None, layer
        assert skel.read_capture_layer(layer).num_frames > 1
    stamps = {f: (out / f).stat().st_mtime_ns for r in complete.values() for f in r["files"]}

    root = build_library(SMALL, out, workers=1, clip_frames=100, progress=False)
    doc = json.loads((out / "library.json").read_text())
    assert doc["run"]["reused"] == len(complete)
    assert {f: (out / f).stat().st_mtime_ns for f in stamps} == stamps  # nothing complete was redone
    assert len(doc["variants"]) == 8 and doc["failed"] == []
    assert all(v.get("renders") for v in doc["variants"])
    for v in doc["variants"]:
        for f in v["renders"]["frames"] + [v["renders"]["gif"]]:
            assert (out / f).is_file()
    names = variants.list_variants(variants.open_root(root, load=False))
    assert sorted(names) == sorted(v["name"] for v in doc["variants"])
    assert (out / "review" / "index.html").is_file()
    # no temporary left anywhere in the outputs, and every output readable by others (not 0600)
    leftovers = [p for p in out.rglob(".*") if ".impress" not in p.parts]
    assert leftovers == []
    mask = os.umask(0o022)
    os.umask(mask)
    private = [p for p in out.rglob("*") if ".impress" not in p.parts
               and p.stat().st_mode & 0o777 != ((0o777 if p.is_dir() else 0o666) & ~mask)]
    assert private == []

"""The real distributed path: a separately started `dask scheduler` and `dask worker` on loopback
(ports chosen free), driven by `impress library --scheduler tcp://...`, makes the same files, byte for
byte (library.json too, but for how the build ran), as the built-in LocalCluster run of the same spec,
and leaves the cluster's workers as it found them."""

from __future__ import annotations

import json
import os
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from impress.batch.library import build_library
from impress.sample_data import PACKAGE_DATA

DATA = PACKAGE_DATA  # the bundled copies (impress/data)
SMALL = DATA / "library" / "small.toml"
DASK = Path(sys.executable).with_name("dask")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_for_port(port: int, proc: subprocess.Popen, timeout: float = 30.0) -> None:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if proc.poll() is not None:
            raise RuntimeError(f"dask scheduler exited with status {proc.returncode}")
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.1)
    raise TimeoutError(f"no scheduler on port {port}")


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """`dask scheduler` + `dask worker` (2 worker processes) as separate processes on 127.0.0.1."""
    log = tmp_path_factory.mktemp("dask-logs")
    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1] / "pipeline")}
    procs = []
    try:
        sched = subprocess.Popen(
            [str(DASK), "scheduler", "--host", "127.0.0.1", "--port", str(port), "--dashboard-address", ":0"],
            stdout=open(log / "scheduler.log", "w"), stderr=subprocess.STDOUT, env=env, start_new_session=True)
        procs.append(sched)
        wait_for_port(port, sched)
        worker = subprocess.Popen(
            [str(DASK), "worker", address, "--nworkers", "2", "--nthreads", "1", "--host", "127.0.0.1",
             "--dashboard-address", ":0", "--death-timeout", "60"],
            stdout=open(log / "worker.log", "w"), stderr=subprocess.STDOUT, env=env, start_new_session=True)
        procs.append(worker)
        yield address
    finally:
        for p in reversed(procs):  # each started in its own session: end its whole group
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGTERM)
        for p in reversed(procs):
            try:
                p.wait(timeout=15)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()


def layer_files(folder: Path) -> dict[str, bytes]:
    return {p.relative_to(folder).as_posix(): p.read_bytes()
            for p in sorted(folder.rglob("*")) if p.is_file() and ".impress" not in p.parts
            and p.name != "library.json"}


def without_run(text: str) -> str:
    """library.json's text without its "run" object (scheduler, workers, elapsed time: how it was built)."""
    out, n = re.subn(r',\n  "run": \{[^{}]*\}', "", text)
    assert n == 1
    return out


def test_separate_scheduler_and_workers_make_the_same_files(cluster, tmp_path, run_cli):
    from distributed import Client

    def worker_plugins(c: Client) -> dict:
        return c.run(lambda dask_worker: sorted(dask_worker.plugins))  # (a lambda travels by value)

    with Client(cluster) as c:
        c.wait_for_workers(2, timeout=60)
        plugins = worker_plugins(c)
    local = tmp_path / "local"
    build_library(SMALL, local, workers=2, render=False, progress=False, clip_frames=80)
    farm = tmp_path / "farm"
    rc, out, err = run_cli("library", SMALL, "-o", farm, "--scheduler", cluster, "--workers", "2",
                           "--no-render", "--clip-frames", "80")
    assert rc == 0, err
    assert out.strip() == str(farm / "walker.usda")
    a, b = layer_files(local), layer_files(farm)
    assert sorted(a) == sorted(b)
    assert len([k for k in a if k.startswith("variants/") and k.count("/") == 1]) == 16  # 8, each in place too
    assert any("/clips/" in k for k in a)  # clipped variants travel the same way
    assert "features.csv" in a and "walker.usda" in a
    for name in a:
        assert a[name] == b[name], name
    ja, jb = ((d / "library.json").read_text() for d in (local, farm))
    assert without_run(ja) == without_run(jb)
    assert json.loads(jb)["run"]["scheduler"] == cluster and json.loads(ja)["run"]["scheduler"] == "LocalCluster"
    with Client(cluster) as c:  # nothing installed on the cluster's workers
        assert worker_plugins(c) == plugins


def test_unreachable_scheduler_is_a_one_line_error(tmp_path, run_cli, monkeypatch):
    monkeypatch.setattr("impress.batch.graph.CONNECT_TIMEOUT", "1s")
    rc, out, err = run_cli("library", SMALL, "-o", tmp_path / "lib", "--scheduler",
                           f"tcp://127.0.0.1:{free_port()}", "--no-render")
    assert rc == 2
    assert "cannot connect to the Dask scheduler" in err and "Traceback" not in err
    assert not (tmp_path / "lib").exists()  # refused before any work

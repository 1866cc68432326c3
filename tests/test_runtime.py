"""The LocalCluster workers impress starts: one USD and one BLAS thread in every worker (impress.runtime),
in effect from the worker's start, also when the program that starts the cluster imports USD and numpy
at its top (as the `impress` command does, and as a worker process then does too, before Dask hands it
any setting of its own); and Dask's own settings otherwise, unless `lean` is asked for."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import dask
import distributed  # noqa: F401 - (the defaults of its settings)
import pytest
from impress.batch.graph import LEAN_CLUSTER_CONFIG, dask_client
from impress.errors import InputError
from impress.runtime import WORKER_ENV

ROOT = Path(__file__).resolve().parents[1]

# A program like the impress command: impress (USD) and numpy imported first, then the cluster. Each
# worker reports its USD thread limit, its BLAS threads (OpenBLAS as numpy bundles it, when found)
# and its environment.
PROGRAM = textwrap.dedent(
    """
    import impress, numpy  # noqa: F401 - before anything else, as in the impress command
    import json


    def probe():
        import ctypes, glob, os
        from pxr import Work

        blas = None
        for lib in glob.glob(os.path.join(os.path.dirname(numpy.__file__), os.pardir, "numpy.libs", "*openblas*")):
            lib_ = ctypes.CDLL(lib)
            for sym in ("scipy_openblas_get_num_threads64_", "openblas_get_num_threads64_",
                        "openblas_get_num_threads"):
                if hasattr(lib_, sym):
                    blas = getattr(lib_, sym)()
        return {"usd": Work.GetConcurrencyLimit(), "blas": blas, "env": dict(os.environ), "pid": os.getpid()}


    if __name__ == "__main__":
        from impress.batch.graph import dask_client

        with dask_client(None, 2) as client:
            print(json.dumps(list(client.run(probe).values())))
    """
)


def test_local_cluster_workers_run_one_usd_and_one_blas_thread(tmp_path):
    program = tmp_path / "program.py"
    program.write_text(PROGRAM)
    env = {k: v for k, v in os.environ.items() if k not in WORKER_ENV}  # none of it inherited
    out = subprocess.run([sys.executable, str(program)], capture_output=True, text=True, timeout=180, env=env,
                         check=True, cwd=ROOT)
    workers = json.loads(out.stdout.strip().splitlines()[-1])
    assert len(workers) == 2 and len({w["pid"] for w in workers}) == 2
    for w in workers:
        assert {k: w["env"].get(k) for k in WORKER_ENV} == WORKER_ENV
        assert w["usd"] == 1  # USD read its limit as it loaded (Work.SetConcurrencyLimit later would spin)
        assert w["blas"] in (None, 1)  # None: no OpenBLAS found beside numpy to ask


def _worker_settings(keys: list[str]) -> dict:
    import dask

    return {k: dask.config.get(k) for k in keys}


def test_local_cluster_keeps_dask_settings_unless_lean_is_asked_for():
    """By default the LocalCluster's workers run with Dask's own settings; `lean` (opt-in) is the one
    way impress changes them, and only on the cluster it starts itself."""
    keys = sorted(LEAN_CLUSTER_CONFIG)
    stock = {k: dask.config.get(k) for k in keys}
    assert stock != LEAN_CLUSTER_CONFIG
    for lean, want in ((False, stock), (True, LEAN_CLUSTER_CONFIG)):
        with dask_client(None, 1, lean=lean) as client:
            assert list(client.run(_worker_settings, keys).values()) == [want]
    with pytest.raises(InputError, match="not a cluster given by address"):
        with dask_client("tcp://127.0.0.1:1", lean=True):
            pass

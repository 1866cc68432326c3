"""Shared fixtures: real data paths, and a helper to run the CLI in-process."""

from __future__ import annotations

import os

import pytest
from hypothesis import settings
from impress import sample_data

# The suite replays the same pseudo-random examples on every run (CI's result depends on the submission
# alone, whether or not the runner sets CI); exploring new examples is asked for with
# HYPOTHESIS_PROFILE=explore (which keeps what failed in .hypothesis/ to replay first) or tools/fuzz.py.
# What a run finds goes into the test as an @example.
settings.register_profile("replay", derandomize=True, database=None)
settings.register_profile("explore")
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "replay"))


@pytest.fixture(scope="session")
def walks(bvh_path):
    """The real Bandai walks by style (normal, sad, happy, angry, tired), parsed once a session."""
    from impress.formats.bvh import read_bvh

    return {s: read_bvh(bvh_path(f"bandai/dataset-1_walk_{s}_001.bvh"))
            for s in ("normal", "sad", "happy", "angry", "tired")}


@pytest.fixture(scope="session")
def spectra(walks):
    """The walks analysed (impress.spectral.analyze, 3 cycles), once a session."""
    from impress.spectral import analyze

    return {s: analyze(m) for s, m in walks.items()}


@pytest.fixture(scope="session")
def bvh_path():
    """Return the path of a real BVH by its path under data/bvh."""
    return sample_data.bvh_file


@pytest.fixture
def run_cli(capsys):
    """Run `impress ARGS...` in-process; return (exit status, stdout, stderr)."""
    from impress.cli import main

    def run(*args: str):
        try:
            rc = main([str(a) for a in args])
        except SystemExit as exc:  # argparse usage errors
            rc = exc.code
        out = capsys.readouterr()
        return rc, out.out, out.err

    return run


@pytest.fixture(scope="session")
def postgres():
    """A throwaway PostgreSQL server on 127.0.0.1 (tools/throwaway_postgres.py: Debian's postgresql,
    initdb into a temporary folder, run as the postgres user when the tests run as root), started on
    first use and stopped after the session. Skipped, saying why, only where the server binaries are
    absent; any other failure to start it is an error."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "tools" / "throwaway_postgres.py"
    spec = importlib.util.spec_from_file_location("throwaway_postgres", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    if mod.server_bin() is None:
        pytest.skip("no PostgreSQL server binaries under /usr/lib/postgresql/*/bin: install Debian's postgresql "
                    "(tools/system_deps.sh does as root; make test runs it)")
    pg = mod.ThrowawayPostgres().start()
    try:
        yield pg
    finally:
        pg.stop()


@pytest.fixture
def postgres_url(postgres, request):
    """A fresh database on the throwaway server, named for the test."""
    import re

    name = "t_" + re.sub(r"[^a-z0-9]+", "_", request.node.name.lower())[:50] + f"_{os.getpid()}"
    return postgres.create_database(name)

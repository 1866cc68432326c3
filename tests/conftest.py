"""Shared fixtures: real data paths, and a helper to run the CLI in-process."""

from __future__ import annotations

import os

import pytest
from hypothesis import settings
from impress import sample_data

# CI replays the same pseudo-random examples on every run, so that a submission's CI result depends on
# the submission alone; a developer's run explores new examples (and keeps those that failed in
# .hypothesis/ to replay first). What a run finds goes into the test as an @example.
settings.register_profile("ci", derandomize=True, database=None)
if os.environ.get("CI"):
    settings.load_profile("ci")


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

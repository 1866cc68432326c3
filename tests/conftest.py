"""Shared fixtures: real data paths, and a helper to run the CLI in-process."""

from __future__ import annotations

import pytest

from pipeline import sample_data


@pytest.fixture(scope="session")
def bvh_path():
    """Return the path of a real BVH by its path under data/bvh."""
    return sample_data.bvh_file


@pytest.fixture
def run_cli(capsys):
    """Run `impress ARGS...` in-process; return (exit status, stdout, stderr)."""
    from pipeline.cli import main

    def run(*args: str):
        try:
            rc = main([str(a) for a in args])
        except SystemExit as exc:  # argparse usage errors
            rc = exc.code
        out = capsys.readouterr()
        return rc, out.out, out.err

    return run

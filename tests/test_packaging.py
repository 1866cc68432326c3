"""What the wheel ships and what starting the command costs, checked from the source tree: every
package of pipeline/impress/ is in pyproject.toml's package list (it is spelt out there, for the
schemas' mapping), and `impress --help` loads neither numpy nor USD."""

from __future__ import annotations

import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_pyproject_lists_every_package_of_the_tree():
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    src = ROOT / "pipeline"
    found = {".".join(p.parent.relative_to(src).parts) for p in (src / "impress").rglob("__init__.py")}
    assert set(cfg["packages"]) == found | {"impress.schemas"}
    assert cfg["package-dir"] == {"impress": "pipeline/impress", "impress.schemas": "schemas"}
    assert (ROOT / "schemas" / "__init__.py").is_file() and (ROOT / "schemas" / "plugInfo.json").is_file()


def test_help_loads_no_numpy_usd_or_dask():
    code = ("import sys, impress.cli\n"
            "try:\n    impress.cli.main(['--help'])\nexcept SystemExit:\n    pass\n"
            "print(sorted(m for m in ('numpy', 'pxr', 'scipy', 'dask', 'pyrender') if m in sys.modules))")
    got = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert got.stdout.strip().splitlines()[-1] == "[]"

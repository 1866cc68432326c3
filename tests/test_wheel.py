"""The wheel a studio deploys: built from this checkout, installed (not editable) into a throwaway venv
outside it, and run from an empty folder, as `pip install impress` into a site venv would be: the
schemas and the demo's data come from the installed package, never from the checkout. The install
takes about a minute (pip's cache keeps it offline); `-m "not wheel"` skips this module."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.wheel

ROOT = Path(__file__).resolve().parents[1]


def _env() -> dict[str, str]:
    """A clean environment: no PYTHONPATH and no plugin path leaking the checkout in."""
    drop = ("PYTHONPATH", "PXR_PLUGINPATH_NAME", "IMPRESS_SCHEMA_DIR", "VIRTUAL_ENV")
    return {k: v for k, v in os.environ.items() if k not in drop}


@pytest.fixture(scope="module")
def venv(tmp_path_factory) -> Path:
    """A fresh venv outside the checkout holding the wheel built from it, installed with its dependencies."""
    base = tmp_path_factory.mktemp("wheel")
    dist = base / "dist"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", str(dist),
                    str(ROOT)], check=True, capture_output=True, env=_env())
    (wheel,) = dist.glob("impress-*.whl")
    env = base / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(env)], check=True, env=_env())
    subprocess.run([str(env / "bin" / "pip"), "install", "-q", "--no-compile", str(wheel)], check=True,
                   capture_output=True, env=_env())
    return env


def run(venv: Path, *args: str, cwd: Path, **kw) -> subprocess.CompletedProcess:
    return subprocess.run([str(venv / "bin" / args[0]), *args[1:]], cwd=cwd, env=_env(), capture_output=True,
                          text=True, timeout=600, **kw)


def test_installed_package_is_the_wheel_not_the_checkout(venv, tmp_path):
    got = run(venv, "python", "-c", "import impress, impress._schemas as s; print(impress.__file__); "
              "print(s.schema_dir()); print(impress.__version__)", cwd=tmp_path)
    assert got.returncode == 0, got.stderr
    module, schemas, version = got.stdout.split()
    assert Path(module).is_relative_to(venv) and Path(schemas).is_relative_to(venv)
    assert (Path(schemas) / "plugInfo.json").is_file() and not Path(module).is_relative_to(ROOT)
    assert run(venv, "impress", "--version", cwd=tmp_path).stdout.strip() == f"impress {version}"


def test_blend_from_an_empty_folder(venv, tmp_path):
    """A blend of two bundled walks written by the installed tool: a valid USD layer whose animation
    carries ImpressionAPI (the schema registered from site-packages), with no error from UsdValidation."""
    where = run(venv, "python", "-c", "from impress.sample_data import bvh_file as f; "
                "print(f('bandai/dataset-1_walk_normal_001.bvh')); print(f('bandai/dataset-1_walk_sad_001.bvh'))",
                cwd=tmp_path)
    normal, sad = where.stdout.split()
    assert Path(normal).is_relative_to(venv)
    got = run(venv, "impress", "blend", normal, sad, "-w", "0.5", "-o", "x.usda", cwd=tmp_path)
    assert got.returncode == 0, got.stderr
    check = run(venv, "python", "-c", """
import json, impress
from pxr import Usd, UsdValidation
from impress.usd.impression import read_impression
stage = Usd.Stage.Open('x.usda')
anim = stage.GetPrimAtPath('/x/Skeleton/Animation')
ctx = UsdValidation.ValidationContext(UsdValidation.ValidationRegistry().GetOrLoadAllValidators())
errors = [e for e in ctx.Validate(stage) if e.GetType() == UsdValidation.ValidationErrorType.Error]
print(json.dumps({"api": anim.HasAPI('ImpressionAPI'), "weights": list(read_impression(anim)['weights']),
                  "errors": [e.GetMessage() for e in errors]}))
""", cwd=tmp_path)
    assert check.returncode == 0, check.stderr
    facts = json.loads(check.stdout)
    assert facts == {"api": True, "weights": [0.5], "errors": []}


def test_beside_a_studio_package_called_pipeline(venv, tmp_path):
    """A studio's own `pipeline` package on PYTHONPATH does not shadow impress."""
    studio = tmp_path / "studio"
    (studio / "pipeline").mkdir(parents=True)
    (studio / "pipeline" / "__init__.py").write_text("STUDIO = True\n")
    got = subprocess.run([str(venv / "bin" / "impress"), "--help"], cwd=tmp_path, capture_output=True, text=True,
                         env={**_env(), "PYTHONPATH": str(studio)})
    assert got.returncode == 0 and "blend" in got.stdout, got.stderr


def test_demo_from_an_empty_folder(venv, tmp_path):
    """`impress demo` from an empty folder: the whole pipeline on the package's bundled data, which it
    names with its licenses; every variant of the demo library made, its review page written. The review
    renders at 3 frames per second and 64 px (`--fps`, `--size`): the same code paths as the default
    15 fps at 256 px, for a quarter of the suite's time less."""
    got = run(venv, "impress", "demo", "-o", "demo", "--fps", "3", "--size", "64", cwd=tmp_path)
    assert got.returncode == 0, got.stderr[-2000:]
    assert "CC BY-NC 4.0" in got.stdout and "non-commercial" in got.stdout
    lib = tmp_path / "demo" / "library"
    doc = json.loads((lib / "library.json").read_text())
    assert doc["failed"] == [] and len(doc["variants"]) == 19
    assert all((lib / v["layer"]).is_file() for v in doc["variants"])
    assert (lib / "review" / "index.html").is_file() and (lib / "licenses").is_dir()
    used = (lib / "walker.toml").read_text()  # the spec it built from, with the renders asked for
    assert "fps = 3\n" in used and "size = [64, 64]\n" in used
    frames = sorted((lib / "renders" / doc["variants"][0]["name"]).glob("*.png"))
    import OpenImageIO as oiio

    spec = oiio.ImageInput.open(str(frames[0])).spec()
    assert (spec.width, spec.height) == (64, 64)
    assert sorted(p.name for p in (tmp_path / "demo" / "capture").glob("*.usdc")) == sorted(
        [f"{n}.usdc" for n in ("dataset-1_walk_angry_001", "dataset-1_walk_happy_001", "dataset-1_walk_normal_001",
                               "dataset-1_walk_sad_001", "dataset-1_walk_tired_001", "131_01", "walk_emulated")])

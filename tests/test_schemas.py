"""The codeless USD schemas in schemas/: generated from schema.usda, registered on `import impress`,
applied and read back through impress.usd.impression."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from impress._schemas import schema_dir
from impress.errors import InputError
from impress.usd.impression import (
    IMPRESSION_FIELDS,
    apply_capture,
    apply_impression,
    read_capture,
    read_impression,
)
from pxr import Sdf, Usd

SCHEMAS = Path(__file__).resolve().parents[1] / "schemas"  # the source; a wheel ships it as impress.schemas


def env_without_impress() -> dict[str, str]:
    """This process's environment without the plugin path `import impress` put there (which a child
    inherits, and which would register the schemas in it before its own `import impress`)."""
    return {k: v for k, v in os.environ.items() if k != "PXR_PLUGINPATH_NAME"}


def test_registry_knows_both_apis():
    reg = Usd.SchemaRegistry()
    for api, ns in (("ImpressionAPI", "impression:"), ("CaptureAPI", "capture:")):
        prim_def = reg.FindAppliedAPIPrimDefinition(api)
        assert prim_def is not None, api
        names = prim_def.GetPropertyNames()
        assert names and all(n.startswith(ns) for n in names)
        assert reg.IsAppliedAPISchema(api)
    declared = reg.FindAppliedAPIPrimDefinition("ImpressionAPI").GetPropertyNames()
    assert set(IMPRESSION_FIELDS.values()) == set(declared)


def test_plug_info_type_names_differ_from_aliases():
    info = json.loads("\n".join(ln for ln in (SCHEMAS / "plugInfo.json").read_text().splitlines()
                                if not ln.lstrip().startswith("#")))
    types = info["Plugins"][0]["Info"]["Types"]
    assert set(types) == {"ImpressImpressionAPI", "ImpressCaptureAPI", "ImpressContactsAPI"}
    for type_name, t in types.items():
        assert t["alias"]["UsdSchemaBase"] != type_name
        assert t["schemaKind"] == "singleApplyAPI"
    assert schema_dir() == SCHEMAS


def test_generated_files_are_up_to_date(tmp_path):
    """Regenerating from schema.usda reproduces the committed generatedSchema.usda."""
    shutil.copy(SCHEMAS / "schema.usda", tmp_path / "schema.usda")
    shutil.copy(SCHEMAS / "plugInfo.json", tmp_path / "plugInfo.json")
    cmd = [sys.executable, "-m", "pxr.Usd.usdGenSchema", "-q", str(tmp_path / "schema.usda"), str(tmp_path)]
    subprocess.run(cmd, check=True, capture_output=True)
    assert (tmp_path / "generatedSchema.usda").read_text() == (SCHEMAS / "generatedSchema.usda").read_text()
    assert (tmp_path / "plugInfo.json").read_text() == (SCHEMAS / "plugInfo.json").read_text()


def test_impression_round_trip_through_a_file(tmp_path):
    path = tmp_path / "blend.usda"
    stage = Usd.Stage.CreateNew(str(path))
    prim = stage.DefinePrim("/Walk/Skeleton/Animation", "SkelAnimation")
    fields = dict(
        names=["sad", "happy"], weights=[0.5, -0.25], standard="normal.bvh",
        comparisons=["sad.bvh", "happy.usdc"],
        standard_range=[10, 140], comparison_ranges=[[0, 200], [5, 120]], standard_frequency=0.93,
        comparison_frequencies=[0.6, 1.1], frequency=0.79, cycles=3, output_cycles=3.0, harmonics=40,
        clamped_samples=0, periodicity=[1.5, 2.0, 1.1],
    )
    apply_impression(prim, **fields)
    stage.GetRootLayer().Save()
    del stage
    text = Sdf.Layer.FindOrOpen(str(path)).ExportToString()
    assert 'prepend apiSchemas = ["ImpressionAPI"]' in text
    reopened = Usd.Stage.Open(str(path))
    prim = reopened.GetPrimAtPath("/Walk/Skeleton/Animation")
    assert prim.HasAPI("ImpressionAPI")
    back = read_impression(prim)
    assert back.keys() == fields.keys()
    for k, v in fields.items():
        if k in ("names", "standard", "comparisons", "standard_range", "comparison_ranges", "cycles"):
            assert back[k] == v, k
        else:
            assert back[k] == pytest.approx(v), k
    assert str(prim.GetAttribute("impression:weights").GetTypeName()) == "double[]"


def test_capture_round_trip_and_errors():
    stage = Usd.Stage.CreateInMemory()
    prim = stage.DefinePrim("/Take/Skeleton/Animation", "SkelAnimation")
    with pytest.raises(InputError, match="no CaptureAPI"):
        read_capture(prim)
    apply_capture(prim, device="MotionStar Wireless", sensor_count=16, residuals=[0.001, 0.0021],
                  residual_joints=["LeftKnee", "RightKnee"])
    assert prim.HasAPI("CaptureAPI") and not prim.HasAPI("ImpressionAPI")
    got = read_capture(prim)
    assert got["device"] == "MotionStar Wireless" and got["sensor_count"] == 16
    assert got["residuals"] == pytest.approx([0.001, 0.0021])
    assert got["residual_joints"] == ["LeftKnee", "RightKnee"]
    with pytest.raises(TypeError, match="no field"):
        apply_impression(prim, weight=0.5)


def test_importing_impress_is_what_registers_them():
    """In a fresh interpreter USD alone does not know the plugin; `import impress` registers it, and
    the schema registry (built on first use, so after the import) then knows both APIs."""
    code = (
        "from pxr import Plug\n"
        "before = Plug.Registry().GetPluginWithName('impress') is not None\n"
        "import impress\n"
        "from pxr import Usd\n"
        "after = Usd.SchemaRegistry().FindAppliedAPIPrimDefinition('ImpressionAPI') is not None\n"
        "stage = Usd.Stage.CreateInMemory()\n"
        "prim = stage.DefinePrim('/A', 'SkelAnimation')\n"
        "print(before, after, prim.ApplyAPI('CaptureAPI'), prim.HasAPI('CaptureAPI'))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True,
                         env=env_without_impress()).stdout.split()
    assert out == ["False", "True", "True", "True"]


def test_a_registry_built_before_the_import_is_named_in_the_error():
    """USD builds its schema registry once; a stage opened before `import impress` cannot learn the
    schemas later, and the helpers say so instead of failing obscurely."""
    code = (
        "from pxr import Usd\n"
        "stage = Usd.Stage.CreateInMemory()\n"
        "prim = stage.DefinePrim('/A', 'SkelAnimation')\n"
        "from impress.usd.impression import apply_impression\n"
        "try:\n"
        "    apply_impression(prim, weights=[0.5])\n"
        "except InputError as exc:\n"
        "    print(exc)\n"
    )
    code = code.replace("try:", "from impress.errors import InputError\ntry:")
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True,
                         env=env_without_impress()).stdout
    assert "import impress before" in out


def test_missing_schemas_are_one_line_and_exit_2(tmp_path, bvh_path):
    """An installation whose schemas cannot be found (here: IMPRESS_SCHEMA_DIR at an empty folder) is
    told in one line, naming the plugInfo.json looked for, with exit status 2 and no output written."""
    empty = tmp_path / "empty"
    empty.mkdir()
    out = tmp_path / "x.usda"
    walk = bvh_path("bandai/dataset-1_walk_normal_001.bvh")
    sad = bvh_path("bandai/dataset-1_walk_sad_001.bvh")
    env = {**env_without_impress(), "IMPRESS_SCHEMA_DIR": str(empty)}
    proc = subprocess.run([sys.executable, "-m", "impress.cli", "blend", str(walk), str(sad), "-w", "0.5", "-o",
                           str(out)], capture_output=True, text=True, env=env)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "ImpressionAPI" in lines[0] and str(empty / "plugInfo.json") in lines[0], lines
    assert "Traceback" not in proc.stderr and not out.exists() and list(tmp_path.iterdir()) == [empty]

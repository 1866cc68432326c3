"""`impress ingest` and `impress inspect`, and the one-line errors with exit status 2."""

from __future__ import annotations

import json

import numpy as np
import pytest
from impress import sample_data
from impress.formats.bvh import read_bvh
from impress.usd.skel import read_capture_layer


def test_ingest_and_inspect_real_take(tmp_path, run_cli):
    src = sample_data.bvh_file("bandai/dataset-1_walk_happy_001.bvh")
    rc, out, err = run_cli("ingest", src, "-o", tmp_path / "happy.usdc", "--name", "happy")
    assert rc == 0, err
    assert "22 joints, 213 frames at 30 fps" in out
    back = read_capture_layer(tmp_path / "happy.usdc")
    assert back.metadata["prim"] == "/happy"
    assert np.abs(back.world_positions() - read_bvh(src).world_positions()).max() < 1e-5
    for target in (src, tmp_path / "happy.usdc"):
        rc, out, err = run_cli("inspect", target, "--json")
        assert rc == 0, err
        info = json.loads(out)
        assert (info["joints"], info["frames"], info["fps"]) == (22, 213, 30.0)
        assert info["duration_s"] == pytest.approx(212 / 30)


def test_units_scale_lengths(tmp_path, run_cli):
    src = sample_data.bvh_file("bandai/dataset-1_walk_normal_001.bvh")
    assert run_cli("ingest", src, "-o", tmp_path / "mm.usda", "--units", "mm")[0] == 0
    cm = read_bvh(src, units="cm")
    mm = read_capture_layer(tmp_path / "mm.usda")
    np.testing.assert_allclose(mm.world_positions() * 10, cm.world_positions(), atol=1e-5)


def test_units_take_a_plain_factor(tmp_path, run_cli):
    """--units 0.0254 is metres per file unit: the same figure as --units in, 2.54 times the cm one."""
    src = sample_data.bvh_file("bandai/dataset-1_walk_normal_001.bvh")
    for units, name in (("0.0254", "factor"), ("in", "inch")):
        rc, out, err = run_cli("ingest", src, "-o", tmp_path / f"{name}.usdc", "--units", units)
        assert rc == 0 and "3.37 m tall" in err and "--units cm gives 1.33 m" in err, err  # said, and written
    factor, inch = (read_capture_layer(tmp_path / f"{n}.usdc").world_positions() for n in ("factor", "inch"))
    np.testing.assert_allclose(factor, inch, atol=1e-6)
    np.testing.assert_allclose(factor, read_bvh(src, units="cm").world_positions() * 2.54, atol=1e-5)
    for bad in ("furlong", "0", "-1", "nan", "inf"):
        rc, out, err = run_cli("inspect", src, "--units", bad)
        assert rc == 2 and len(err.strip().splitlines()) == 1 and "--units" in err, (bad, err)


def test_implausible_height_is_one_warning_naming_the_factor(tmp_path, run_cli):
    """CMU's BVH is in its ASF unit (1/0.45 inch): read as cm the figure is a quarter of a metre tall.
    The layer is still written (the user may mean it); one warning line names the file and the factor
    that gives a 1.7 m figure, and that factor does."""
    import re

    from impress.ingest import figure_height

    src = sample_data.bvh_file("cmu/131_01.bvh")
    rc, out, err = run_cli("ingest", src, "-o", tmp_path / "cmu.usdc")
    assert rc == 0 and (tmp_path / "cmu.usdc").is_file()
    (line,) = err.strip().splitlines()
    assert line.startswith(f"impress ingest: warning: {src}: the figure is 0.") and "implausible" in line, line
    factor = re.search(r"--units (\S+) would make it 1.7 m", line).group(1)
    assert figure_height(read_bvh(src, units=factor)) == pytest.approx(1.7, rel=1e-3)
    rc, out, err = run_cli("ingest", src, "-o", tmp_path / "cmu2.usdc", "--units", "0.056444")
    assert rc == 0 and err == ""
    assert 1.2 < figure_height(read_capture_layer(tmp_path / "cmu2.usdc")) < 1.8
    # a person-sized figure says nothing
    rc, out, err = run_cli("inspect", sample_data.bvh_file("bandai/dataset-1_walk_normal_001.bvh"))
    assert rc == 0 and err == "" and re.search(r"height +1\.3\d* m", out), out


BROKEN = {
    "truncated.bvh": lambda t: t[: len(t) // 2],
    "channels.bvh": lambda t: t.replace("\n", " 0\n", t.count("\n") - 3)[::1],
    "nonnumeric.bvh": lambda t: t[: t.rindex("\n", 0, len(t) - 2)] + "\n1 2 x\n",
    "unclosed.bvh": lambda t: t.replace("}\nMOTION", "MOTION"),
}


@pytest.mark.parametrize("name", sorted(BROKEN))
def test_malformed_bvh_one_line_error_exit_2_nothing_written(tmp_path, run_cli, name):
    text = sample_data.bvh_file("bandai/dataset-1_walk_angry_001.bvh").read_text()
    bad = tmp_path / name
    bad.write_text(BROKEN[name](text))
    rc, out, err = run_cli("ingest", bad, "-o", tmp_path / "out.usdc")
    assert rc == 2
    assert err.startswith(f"impress ingest: error: {bad}:line ") and err.count("\n") == 1, err
    assert "Traceback" not in err
    assert list(tmp_path.iterdir()) == [bad]  # no output, no temporary left behind


def test_other_user_mistakes(tmp_path, run_cli):
    src = sample_data.bvh_file("bandai/dataset-1_walk_angry_001.bvh")
    rc, _, err = run_cli("ingest", tmp_path / "missing.bvh", "-o", tmp_path / "o.usdc")
    assert rc == 2 and "missing.bvh" in err
    rc, _, err = run_cli("ingest", src, "-o", tmp_path / "o.abc")
    assert rc == 2 and ".usdc or .usda" in err
    (tmp_path / "x.fbx").write_text("")
    rc, _, err = run_cli("inspect", tmp_path / "x.fbx")
    assert rc == 2 and "unknown motion format" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.fbx"]


def test_outputs_have_ordinary_permissions(tmp_path, run_cli):
    import os
    import stat

    src = sample_data.bvh_file("bandai/dataset-1_walk_angry_001.bvh")
    assert run_cli("ingest", src, "-o", tmp_path / "a.usdc")[0] == 0
    mask = os.umask(0)
    os.umask(mask)
    assert stat.S_IMODE((tmp_path / "a.usdc").stat().st_mode) == 0o666 & ~mask


def test_a_reader_that_stops_early_is_not_an_error():
    """`impress inspect X | head -0`: the pipe's reader gone before the output is written ends the command
    quietly with status 0, as for any Unix filter (no 'Broken pipe' error, no exit status 2)."""
    import os
    import subprocess
    import sys

    src = sample_data.bvh_file("bandai/dataset-1_walk_happy_001.bvh")
    r, w = os.pipe()
    os.close(r)
    try:
        got = subprocess.run([sys.executable, "-m", "impress.cli", "inspect", str(src), "--json"], stdout=w,
                             stderr=subprocess.PIPE, text=True, timeout=60)
    finally:
        os.close(w)
    assert (got.returncode, got.stderr) == (0, "")

"""Features of the real Bandai and CMU walks: cadence against the known gait periods, mixed skeletons
in one table (missing joints empty, never zero), the CSV/JSON writer and `impress analyze`."""

from __future__ import annotations

import csv
import json
import math

import pytest
from impress.analysis import analyze_paths, read_table, write_table

WALKS = {  # gait periods from ../shared/data/README.md
    "normal": ("bandai/dataset-1_walk_normal_001.bvh", 1.07),
    "sad": ("bandai/dataset-1_walk_sad_001.bvh", 1.67),
    "angry": ("bandai/dataset-1_walk_angry_001.bvh", 0.77),
}


@pytest.fixture(scope="module")
def walk_rows(bvh_path):
    paths = [bvh_path(rel) for rel, _ in WALKS.values()]
    return dict(zip(WALKS, analyze_paths(paths), strict=True))


def test_cadence_orders_sad_normal_angry(walk_rows):
    cad = {k: r["cadence_steps_per_min"] for k, r in walk_rows.items()}
    assert cad["sad"] < cad["normal"] < cad["angry"]
    for name, (_, period) in WALKS.items():
        row = walk_rows[name]
        assert row["fundamental_hz"] == pytest.approx(1 / period, rel=0.05)
        assert row["cadence_steps_per_min"] == pytest.approx(120 / period, rel=0.05)
        assert row["periodicity"] > 0.85
        # plausible human gait: stride 0.8..1.8 m, walking speed = stride x stride frequency
        assert 0.8 < row["stride_length_m"] < 1.8
        assert row["travel_speed_mps"] == pytest.approx(row["stride_length_m"] * row["fundamental_hz"], rel=1e-9)
        assert 1.2 < row["bbox_height_m"] < 1.6
        assert row["lr_speed_corr_halfcycle"] > 0.9  # a walk alternates left and right
        assert row["lr_speed_corr"] < 0
    # the sad walk is slower, shorter-strided and moves its hands less
    assert walk_rows["sad"]["stride_length_m"] < walk_rows["normal"]["stride_length_m"]
    assert walk_rows["sad"]["speed_mps:Hand_R"] < walk_rows["normal"]["speed_mps:Hand_R"]
    assert walk_rows["sad"]["rom_deg:UpperLeg_L"] < walk_rows["normal"]["rom_deg:UpperLeg_L"]


def test_mixed_skeletons_leave_missing_joints_empty(bvh_path, tmp_path, walk_rows):
    cmu = analyze_paths([bvh_path("cmu/131_01.bvh")], units="in")
    rows = [walk_rows["normal"], *cmu]
    csv_path, json_path = write_table(rows, tmp_path / "f.csv")
    with open(csv_path, newline="") as fh:
        table = list(csv.DictReader(fh))
    bandai, cmu_row = table
    # per-joint columns of the other skeleton are empty, not zero
    assert bandai["rom_deg:LowerArm_L"] not in ("", "0") and cmu_row["rom_deg:LowerArm_L"] == ""
    assert cmu_row["rom_deg:LeftElbow"] not in ("", "0") and bandai["rom_deg:LeftElbow"] == ""
    # effectors line up under canonical labels for both skeletons
    for col in ("speed_mps:Hand_L", "speed_mps:Foot_R", "speed_mps:Head"):
        assert float(bandai[col]) > 0 and float(cmu_row[col]) > 0
    doc = json.loads(json_path.read_text())
    assert doc["format"] == "impress-features/1"
    assert doc["rows"][1]["rom_deg:LowerArm_L"] is None
    described = {c["name"]: c["description"] for c in doc["columns"]}
    assert "degrees" in described["rom_deg:LowerArm_L"] and "Hz" in described["fundamental_hz"]
    back = read_table(csv_path)
    assert math.isnan(back[1]["rom_deg:LowerArm_L"])
    assert back[0]["fundamental_hz"] == pytest.approx(walk_rows["normal"]["fundamental_hz"], rel=1e-9)
    assert read_table(json_path)[0]["impressions"] == []


def test_cli_analyze_writes_csv_and_json(run_cli, bvh_path, tmp_path):
    out = tmp_path / "out" / "features.csv"
    rc, stdout, err = run_cli("analyze", bvh_path(WALKS["angry"][0]), "-o", out, "--plot", tmp_path / "p.png",
                              "--feature", "cadence_steps_per_min")
    assert rc == 0, err
    assert out.is_file() and out.with_suffix(".json").is_file() and (tmp_path / "p.png").stat().st_size > 5000
    assert "1 rows" in stdout
    rc, stdout, err = run_cli("analyze", bvh_path(WALKS["angry"][0]), "--json")
    assert rc == 0 and json.loads(stdout)["rows"][0]["cadence_steps_per_min"] > 140


def test_cli_analyze_bad_input_is_one_line_and_writes_nothing(run_cli, tmp_path):
    bad = tmp_path / "broken.bvh"
    bad.write_text("HIERARCHY\nROOT Hips\n{\n")
    out = tmp_path / "features.csv"
    for args in ([bad, "-o", out], [tmp_path / "missing.bvh", "-o", out], [tmp_path / "notes.txt", "-o", out]):
        if args[0].name == "notes.txt":
            args[0].write_text("x")
        rc, stdout, err = run_cli("analyze", *args)
        assert rc == 2
        assert err.count("\n") == 1 and "Traceback" not in err and str(args[0]) in err
    assert list(tmp_path.glob("features*")) == [] and not list(tmp_path.glob(".features*"))


def test_usd_capture_layer_gives_the_bvh_features(bvh_path, tmp_path, walk_rows):
    from impress.usd.load import load_motion
    from impress.usd.skel import write_capture_layer

    layer = write_capture_layer(load_motion(bvh_path(WALKS["normal"][0])), tmp_path / "normal.usdc")
    (row,) = analyze_paths([layer])
    ref = walk_rows["normal"]
    assert row["kind"] == "motion" and row["frames"] == ref["frames"]
    for col in ("fundamental_hz", "cadence_steps_per_min", "stride_length_m", "rom_deg:LowerArm_L",
                "speed_peak_mps:Hand_R", "bbox_volume_m3", "lr_rom_asym_pct"):
        assert row[col] == pytest.approx(ref[col], rel=1e-3), col  # float32 time samples in the layer

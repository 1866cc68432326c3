"""Analysis of a real impression library (built by impress.batch from the bundled walks): one row per
variant read through the asset root's composed variants, the fundamental the blend recorded and its
linearity in the weight, the library's features.csv/json and the features-against-weight plot."""

from __future__ import annotations

import json

import pytest
from impress.analysis import analyze_paths, plot_features_vs_weight, write_library_features
from impress.sample_data import PACKAGE_DATA

SPEC = PACKAGE_DATA / "library" / "small.toml"


@pytest.fixture(scope="module")
def library(tmp_path_factory):
    from impress.batch.library import build_library

    out = tmp_path_factory.mktemp("lib") / "walker"
    root = build_library(SPEC, out, scheduler="serial", render=False, progress=False)
    return out, root, json.loads((out / "library.json").read_text())


@pytest.fixture(scope="module")
def rows(library):
    out, _, _ = library
    return analyze_paths([out])


def _frequencies(library) -> dict[str, float]:
    """Standard and comparison fundamentals as the blend recorded them (ImpressionAPI of the layers)."""
    from impress.usd import skel
    from impress.usd.impression import read_impression

    out, _, lib = library
    freqs: dict[str, float] = {}
    for v in lib["variants"]:
        if v["kind"] != "impression":
            continue
        stage = skel.open_stage(out / v["layer"])
        anim = next(p for p in stage.Traverse() if p.GetTypeName() == "SkelAnimation")
        info = read_impression(anim)
        freqs["standard"] = info["standard_frequency"]
        freqs[info["names"][0]] = info["comparison_frequencies"][0]
    return freqs


def test_one_row_per_variant_plus_originals(library, rows):
    _, _, lib = library
    names = [v["name"] for v in lib["variants"]]
    variant_rows = [r for r in rows if r["kind"] != "original"]
    assert sorted(r["variant"] for r in variant_rows) == sorted(names)
    assert sorted(r["variant"] for r in rows if r["kind"] == "original") == [
        "original:happy", "original:sad", "original:standard"]
    by_name = {r["variant"]: r for r in rows}
    for v in lib["variants"]:
        r = by_name[v["name"]]
        assert r["kind"] == v["kind"] and r["impressions"] == v["impressions"] and r["weights"] == v["weights"]
        assert r["frames"] == v["frames"]
    assert by_name["bittersweet"]["weight:sad"] == 0.5 and by_name["bittersweet"]["weight:happy"] == 0.3


def test_fundamental_agrees_with_blend_and_is_linear_in_weight(library, rows):
    freqs = _frequencies(library)
    fs = freqs["standard"]
    blended = [r for r in rows if r["kind"] in ("impression", "mix")]
    assert len(blended) == 7
    for r in blended:
        # what the analysis measures on the variant is what the blend recorded ...
        assert r["fundamental_hz"] == pytest.approx(r["fundamental_hz_recorded"], rel=0.005), r["variant"]
        # ... and that is linear in the weights, f = f_std + sum_i w_i (f_i - f_std), up to the loop's
        # length being a whole number of frames (at most half a frame over the variant's frames)
        expected = fs + sum(w * (freqs[n] - fs) for n, w in zip(r["impressions"], r["weights"], strict=True))
        rounding = 0.5 / r["frames"]
        assert r["fundamental_hz_recorded"] == pytest.approx(expected, rel=rounding + 1e-3), r["variant"]
        assert r["fundamental_hz"] == pytest.approx(expected, rel=rounding + 0.005), r["variant"]
        assert r["cadence_steps_per_min"] == pytest.approx(120 * r["fundamental_hz"], rel=1e-9)
    sad = sorted((r["weights"][0], r["cadence_steps_per_min"]) for r in blended if r["impressions"] == ["sad"])
    assert [c for _, c in sad] == sorted((c for _, c in sad), reverse=True)  # sadder walks step slower


def test_library_features_files_and_plot(library, tmp_path, rows):
    out, root, _ = library
    csv_path, json_path = write_library_features(out, plot="features.png")
    assert csv_path == out / "features.csv" and json_path == out / "features.json"
    doc = json.loads(json_path.read_text())
    assert len(doc["rows"]) == len(rows)
    assert (out / "features.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    png = plot_features_vs_weight(rows, ["fundamental_hz", "speed_mps:Hand_R"], tmp_path / "two.png")
    from matplotlib.image import imread

    img = imread(png)
    assert img.shape[1] > img.shape[0] > 200  # two panels side by side
    # the asset root alone: one row per variant, no originals
    assert len(analyze_paths([root])) == len(json.loads((out / "library.json").read_text())["variants"])


def test_trends_rank_what_moves_with_sad(library, rows, run_cli, tmp_path):
    from impress.analysis.trends import feature_trends

    sad = {t["feature"]: t for t in feature_trends(rows) if t["impression"] == "sad"}
    cad = sad["cadence_steps_per_min"]
    assert cad["slope_per_weight"] < 0 and cad["r2"] > 0.95 and cad["points"] == 4
    assert cad["original"] == pytest.approx(next(r for r in rows if r["variant"] == "original:sad")[
        "cadence_steps_per_min"])
    out, _, _ = library
    rc, stdout, err = run_cli("analyze", out / "walker.usda", "--trends", tmp_path / "trends.csv")
    assert rc == 0, err
    assert (tmp_path / "trends.csv").is_file() and (tmp_path / "trends.json").is_file()
    assert any(line.startswith("sad: ") for line in stdout.splitlines())


def test_trend_reach_beyond_the_original():
    from impress.analysis.trends import feature_trends

    def row(kind, imps, ws, x):
        return {"kind": kind, "impressions": imps, "weights": ws, "x_m": x}

    rows = [row("standard", [], [], 1.0), row("original", ["sad"], [1.0], 2.0)]
    rows += [row("impression", ["sad"], [w], 1.0 + w) for w in (-0.5, 0.5, 1.0, 1.5)]
    (t,) = feature_trends(rows)
    assert t["slope_per_weight"] == pytest.approx(1.0) and t["r2"] == pytest.approx(1.0)
    assert t["slope_pct_of_standard"] == pytest.approx(100.0)
    assert t["farthest_weight"] == 1.5 and t["beyond_original"] == pytest.approx(0.5)

"""Ratings back in the analysis: `impress analyze LIBRARY_DIR` joins each variant's ratings (mean, spread,
count per scale) from the library's review database to its features row, and `--trends` relates them to
the weights and to the features. On SQLite and on a real PostgreSQL server (--db)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from impress import sample_data
from impress.analysis import read_table
from impress.analysis.ratings import rating_trends
from impress.analysis.reviewdb import SCALE_KEYS, ReviewDB

SPEC = """name = "walker"
standard = "{d}/dataset-1_walk_normal_001.bvh"
weights = [0.5, 1.0, 1.5]
[impressions]
sad = "{d}/dataset-1_walk_sad_001.bvh"
"""
# three observers' brightness ratings (gloomy 1 .. cheerful 7) and one of weight; sad_p150 was also
# rated on an earlier build of it (another layer sha256): that rating must not count
BRIGHT = {"standard": [5, 4, 5], "sad_p050": [4, 4, 3], "sad_p100": [3, 2, 3], "sad_p150": [2, 1, 1]}


@pytest.fixture(scope="module")
def library(tmp_path_factory) -> Path:
    from impress.batch.library import build_library

    base = tmp_path_factory.mktemp("rated")
    spec = base / "walker.toml"
    bandai = Path(sample_data.bvh_file("bandai/dataset-1_walk_normal_001.bvh")).parent
    spec.write_text(SPEC.format(d=bandai.as_posix()))
    build_library(spec, base / "walker", scheduler="serial", render=False, features=False, progress=False)
    return base / "walker"


def _rate(db_arg, library: Path) -> None:
    doc = json.loads((library / "library.json").read_text())
    shas = {v["name"]: v["sha256"] for v in doc["variants"]}
    with ReviewDB.open(db_arg, library) as db:
        for name, values in BRIGHT.items():
            for k, value in enumerate(values):
                db.set_ratings("walker", name, shas[name], f"observer-{k}", {"brightness": value})
        db.set_ratings("walker", "sad_p100", shas["sad_p100"], "observer-0", {"weight": 6})
        db.set_ratings("walker", "sad_p150", "0" * 64, "observer-9", {"brightness": 7})


@pytest.mark.parametrize("backend", ["sqlite", "postgresql"])
def test_analyze_joins_ratings_and_relates_them_to_weights_and_features(library, tmp_path, backend, request,
                                                                        run_cli):
    db = tmp_path / "review.sqlite" if backend == "sqlite" else request.getfixturevalue("postgres_url")
    _rate(db, library)
    rc, out, err = run_cli("analyze", library, "-o", tmp_path / "f.csv", "--trends", tmp_path / "t.csv", "--db", db,
                           "--ratings", tmp_path / "r.csv")
    assert rc == 0, err
    rows = {r["variant"]: r for r in read_table(tmp_path / "f.json")}
    for name, values in BRIGHT.items():
        r = rows[name]
        mean = sum(values) / 3
        sd = math.sqrt(sum((v - mean) ** 2 for v in values) / 2)
        assert (r["rating:brightness"], r["rating_n:brightness"]) == (pytest.approx(mean), 3)
        assert r["rating_sd:brightness"] == pytest.approx(sd)
    assert rows["sad_p100"]["rating:weight"] == 6 and math.isnan(rows["sad_p100"]["rating_sd:weight"])
    assert rows["standard"]["rating_n:weight"] == 0 and math.isnan(rows["standard"]["rating:weight"])
    assert all(f"rating:{k}" in rows["standard"] for k in SCALE_KEYS)
    assert math.isnan(rows["original:sad"]["rating:brightness"])  # an input capture is not rated
    described = {c["name"]: c["description"] for c in json.loads((tmp_path / "f.json").read_text())["columns"]}
    assert "gloomy .. 7 cheerful" in described["rating:brightness"]
    # against the weight: brightness falls as sadness rises (the standard is w = 0)
    trends = {(t["impression"], t["feature"]): t for t in json.loads((tmp_path / "t.json").read_text())["rows"]}
    fall = trends[("sad", "rating:brightness")]
    assert fall["points"] == 4 and fall["slope_per_weight"] < -1.5 and fall["r2"] > 0.9
    assert ("sad", "rating_n:brightness") not in trends  # counts and spreads are not features
    # against the features: each scale's strongest features first, with r over the rated variants
    rt = json.loads((tmp_path / "t.ratings.json").read_text())
    assert rt["format"] == "impress-rating-trends/1"
    bright = [r for r in rt["rows"] if r["scale"] == "brightness"]
    assert bright and all(r["variants"] == 4 and r["ratings"] == 12 for r in bright)
    assert abs(bright[0]["pearson_r"]) >= abs(bright[-1]["pearson_r"]) and abs(bright[0]["pearson_r"]) > 0.9
    assert bright[0]["words"] == "gloomy .. cheerful"
    cadence = next(r for r in bright if r["feature"] == "cadence_steps_per_min")
    assert cadence["pearson_r"] > 0.5  # sadder walks step slower and were rated gloomier
    assert not [r for r in rt["rows"] if r["scale"] == "weight"]  # one rated variant is not a trend
    assert "ratings: brightness (gloomy .. cheerful):" in out
    # every rating itself, for the study's own statistics: one row per rater, variant and scale
    raw = json.loads((tmp_path / "r.json").read_text())
    assert raw["format"] == "impress-ratings/1"
    got = sorted((r["variant"], r["scale"], r["rater"], r["value"], r["current"]) for r in raw["rows"])
    want = sorted([(n, "brightness", f"observer-{k}", v, True) for n, vs in BRIGHT.items() for k, v in enumerate(vs)]
                  + [("sad_p100", "weight", "observer-0", 6, True), ("sad_p150", "brightness", "observer-9", 7, False)])
    assert got == want
    stale = next(r for r in raw["rows"] if r["rater"] == "observer-9")
    assert (stale["weight:sad"], stale["low"], stale["high"]) == (1.5, "gloomy", "cheerful")
    assert stale["kind"] == "impression"
    csv_rows = read_table(tmp_path / "r.csv")
    assert len(csv_rows) == len(want) and {r["variant"] for r in csv_rows} == set(BRIGHT)


def test_analyze_without_a_review_database_adds_nothing_and_makes_none(library, tmp_path, run_cli):
    assert not (library / "review.sqlite").exists()
    rc, out, err = run_cli("analyze", library, "-o", tmp_path / "f.csv", "--trends", tmp_path / "t.csv")
    assert rc == 0, err
    assert not any(k.startswith("rating") for k in read_table(tmp_path / "f.json")[0])
    assert not (tmp_path / "t.ratings.csv").exists() and not (library / "review.sqlite").exists()
    rc, _, err = run_cli("analyze", library, "--ratings", tmp_path / "r.csv")  # no ratings: just the header
    assert rc == 0, err
    assert (tmp_path / "r.csv").read_text().startswith("input,variant,kind,")
    assert read_table(tmp_path / "r.csv") == []
    assert not (library / "review.sqlite").exists()
    rc, _, err = run_cli("analyze", library, "--db", tmp_path / "none.sqlite")
    assert rc == 2 and "no such review database" in err
    bvh = sample_data.bvh_file("bandai/dataset-1_walk_normal_001.bvh")
    rc, _, err = run_cli("analyze", bvh, "--db", tmp_path / "none.sqlite")
    assert rc == 2 and "give a LIBRARY_DIR input" in err
    rc, _, err = run_cli("analyze", bvh, "--ratings", tmp_path / "r2.csv")
    assert rc == 2 and "give a LIBRARY_DIR input" in err and not (tmp_path / "r2.csv").exists()


def test_rating_trends_need_rated_variants_that_vary():
    rows = [{"variant": f"v{k}", "rating:vigor": float(k), "rating_n:vigor": 2, "speed": 1.0 + k, "flat": 3.0}
            for k in range(4)]
    (t,) = rating_trends(rows)
    assert (t["scale"], t["feature"], t["variants"], t["ratings"]) == ("vigor", "speed", 4, 8)
    assert t["pearson_r"] == pytest.approx(1.0) and t["spearman_rho"] == pytest.approx(1.0)
    assert t["slope_per_unit"] == pytest.approx(1.0)
    assert rating_trends(rows[:2]) == []

"""Impression libraries built on a real Dask LocalCluster (one cluster shared by this module) from real
Bandai walks with the real blend: the root lists exactly the spec's variants, each selection gives its
layer's animation, ImpressionAPI carries the spec's weights, library.json says what was made from
what, a rerun redoes nothing, a failing variant is reported by name while the others finish, and
value-clipped variants read back exactly the monolithic ones."""

from __future__ import annotations

import io
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from impress.batch.graph import dask_client
from impress.batch.library import LibraryIncomplete, build_library
from impress.batch.spec import load_spec
from impress.batch.store import sha256_file
from impress.sample_data import PACKAGE_DATA
from impress.usd import skel, variants
from impress.usd.impression import read_impression
from pxr import Sdf, Usd

DATA = PACKAGE_DATA  # the bundled copies (impress/data)
SMALL = DATA / "library" / "small.toml"
ANIM = "/walker/Skeleton/Animation"


@pytest.fixture(scope="module")
def client():
    with dask_client(None, 2) as c:
        yield c


@pytest.fixture(scope="module")
def library(client, tmp_path_factory):
    out = tmp_path_factory.mktemp("lib") / "walker"
    root = build_library(SMALL, out, client=client, render=False, progress=False)
    return out, root


def files_state(folder: Path) -> dict[str, tuple[int, int]]:
    return {p.relative_to(folder).as_posix(): (p.stat().st_ino, p.stat().st_mtime_ns)
            for p in folder.rglob("*") if p.is_file() and ".impress" not in p.parts}


def test_root_lists_exactly_the_spec_variants(library):
    out, root = library
    spec = load_spec(SMALL)
    assert root == out / "walker.usda"
    stage = Usd.Stage.Open(str(root), Usd.Stage.LoadNone)
    assert sorted(variants.list_variants(stage)) == sorted(v.name for v in spec.variants)
    assert sorted(variants.list_variants(stage)) == sorted(
        ["standard", "sad_m050", "sad_p050", "sad_p100", "happy_m050", "happy_p050", "happy_p100", "bittersweet"])
    assert variants.selected_variant(stage) == "standard"
    # LoadNone: the root alone, no variant layer opened, no animation data
    assert [lyr.identifier for lyr in stage.GetUsedLayers() if not lyr.anonymous] == [str(root)]
    assert not stage.GetPrimAtPath(ANIM).GetAttribute("rotations").HasValue()


def test_each_selection_gives_its_layer_and_weights(library):
    out, root = library
    spec = load_spec(SMALL)
    frames = set()
    for v in spec.variants:
        stage = variants.open_root(root, v.name)
        composed = skel.read_capture_layer(stage)
        layer = skel.read_capture_layer(out / "variants" / f"{v.name}.usdc")
        np.testing.assert_array_equal(composed.rotations, layer.rotations)
        np.testing.assert_array_equal(composed.translations, layer.translations)
        frames.add(composed.num_frames)
        info = read_impression(stage.GetPrimAtPath(ANIM))
        assert info["names"] == list(v.impressions) and info["weights"] == list(v.weights), v.name
        if v.kind != "standard":
            assert info["standard_frequency"] > 0 and info["frequency"] > 0
            assert (out / "variants" / info["standard"]).resolve() == spec.standard
    assert len(frames) > 2  # the blends really differ (tempo follows the weights)
    # extrapolating sad (a slower walk) the other way speeds the walk up; further towards sad slows it
    f = {}
    for v in ("sad_m050", "sad_p050", "sad_p100"):
        stage = variants.open_root(root, v)  # kept alive while its prims are read
        f[v] = read_impression(stage.GetPrimAtPath(ANIM))["frequency"]
    assert f["sad_m050"] > f["sad_p050"] > f["sad_p100"]


def test_library_json_says_what_was_made_from_what(library):
    out, root = library
    doc = json.loads((out / "library.json").read_text())
    spec = load_spec(SMALL)
    assert doc["format"] == "impress-library/1" and doc["name"] == "walker" and doc["root"] == "walker.usda"
    assert set(doc["inputs"]) == {"standard", "sad", "happy"}
    for key, entry in doc["inputs"].items():
        assert entry["sha256"] == sha256_file(entry["path"]) and Path(entry["path"]) == spec.input_path(key)
    assert [v["name"] for v in doc["variants"]] == [v.name for v in spec.variants]
    for entry in doc["variants"]:
        layer = out / entry["layer"]
        assert entry["layer"] == f"variants/{entry['name']}.usdc"
        assert entry["sha256"] == sha256_file(layer)
        motion = skel.read_capture_layer(layer)
        assert entry["frames"] == motion.num_frames and entry["fps"] == motion.fps == 30.0
        assert entry["fundamental_hz"] > 0 and entry["fundamental_hz_standard"] > 0
        assert isinstance(entry["clamped"], int) and entry["clipped"] is False
    mix = next(v for v in doc["variants"] if v["name"] == "bittersweet")
    assert mix["kind"] == "mix" and mix["impressions"] == ["sad", "happy"] and mix["weights"] == [0.5, 0.3]
    assert doc["failed"] == []
    lic = DATA / "bvh" / "bandai" / "LICENSE-dataset-1-CC-BY-NC-4.0.txt"
    assert [x["path"] for x in doc["licenses"]] == [f"licenses/{lic.name}"]
    assert (out / "licenses" / lic.name).read_bytes() == lic.read_bytes()


def test_library_writes_the_features_of_every_variant_and_original(library):
    out, _ = library
    from impress.analysis import read_table

    rows = {r["variant"]: r for r in read_table(out / "features.json")}
    spec = load_spec(SMALL)
    assert set(rows) == {v.name for v in spec.variants} | {f"original:{k}" for k in ("standard", "sad", "happy")}
    recorded = {v["name"]: v for v in json.loads((out / "library.json").read_text())["variants"]}
    for name, v in recorded.items():  # the analysis measures what the blend recorded
        assert rows[name]["input"] == "walker.usda"  # library files named relative to the library
        assert rows[name]["fundamental_hz"] == pytest.approx(v["fundamental_hz"], rel=0.01)
    assert (out / "features.csv").read_text().startswith("input,")


def test_rerun_redoes_nothing(library, client, capsys):
    out, root = library
    before = files_state(out)
    build_library(SMALL, out, client=client, render=False)
    after = files_state(out)
    assert {k: v for k, v in after.items() if k != "library.json" and k != "walker.usda"} == \
        {k: v for k, v in before.items() if k != "library.json" and k != "walker.usda"}
    assert "9/9 done (9 already done)" in capsys.readouterr().err  # 8 layers and the features table
    assert json.loads((out / "library.json").read_text())["run"]["reused"] == 8


def test_a_new_weight_makes_only_the_new_variant(library, client, tmp_path):
    """A weight finer than 0.01 (any weight in the range is) adds its variant, named with its digits."""
    out, _ = library
    copy = tmp_path / "walker"
    shutil.copytree(out, copy)
    spec = tmp_path / "spec.toml"
    spec.write_text(SMALL.read_text().replace("weights = [-0.5, 0.5, 1.0]", "weights = [-0.5, 0.5, 1.0, 0.125]")
                    .replace('"../bvh/', f'"{(DATA / "bvh").resolve()}/'))
    before = files_state(copy)
    build_library(spec, copy, client=client, render=False, progress=False)
    after = files_state(copy)
    new = sorted(k for k in after if k not in before)
    assert new == ["variants/happy_p0125.inplace.usdc", "variants/happy_p0125.usdc",
                   "variants/sad_p0125.inplace.usdc", "variants/sad_p0125.usdc"]  # each with its in-place form
    assert all(after[k] == before[k] for k in before if k.startswith("variants/"))
    stage = variants.open_root(copy / "walker.usda", "sad_p0125")
    assert read_impression(stage.GetPrimAtPath(ANIM))["weights"] == [0.125]
    del stage  # (an open stage keeps its root layer, as it is now, in USD's layer registry)
    doc = json.loads((copy / "library.json").read_text())
    assert next(v for v in doc["variants"] if v["name"] == "sad_p0125")["weights"] == [0.125]
    f = {}  # the tempo lies between those of its neighbours
    for v in doc["variants"]:
        f[v["name"]] = v["fundamental_hz"]
    assert f["standard"] > f["sad_p0125"] > f["sad_p050"]
    # and back: the variants the spec no longer has are removed, nothing else is touched
    spec.write_text(SMALL.read_text().replace('"../bvh/', f'"{(DATA / "bvh").resolve()}/'))
    build_library(spec, copy, client=client, render=False, progress=False)
    again = files_state(copy)
    assert sorted(k for k in after if k not in again) == new
    assert all(again[k] == before[k] for k in before if k.startswith("variants/"))
    assert "sad_p0125" not in variants.list_variants(variants.open_root(copy / "walker.usda", load=False))


FAILING = f"""
name = "walker"
standard = "{DATA / 'bvh/bandai/dataset-1_walk_normal_001.bvh'}"
weights = [0.5, 5.0]
[impressions]
sad = "{DATA / 'bvh/bandai/dataset-1_walk_sad_001.bvh'}"
happy = "{DATA / 'bvh/bandai/dataset-1_walk_happy_001.bvh'}"
[[mix]]
name = "toofar"
weights = {{ sad = 4.0, happy = 0.5 }}
"""


def test_failing_variant_is_reported_by_name_and_the_others_finish(client, tmp_path):
    """Weights that extrapolate a slower walk past a standstill (a blended tempo below 0 Hz) fail their
    blends in the middle of the build; they are reported by variant name, once, and every other variant
    is made and in the root."""
    spec = tmp_path / "spec.toml"
    spec.write_text(FAILING)
    out = tmp_path / "lib"
    stream = io.StringIO()
    with pytest.raises(LibraryIncomplete) as info:
        build_library(spec, out, client=client, render=False, features=False, progress=stream)
    assert set(info.value.failures) == {"sad_p500", "toofar"}
    assert all("extrapolate too far" in msg for msg in info.value.failures.values())
    assert (info.value.made, info.value.total) == (4, 6) and info.value.reported
    said = stream.getvalue()
    assert said.count("sad_p500: failed:") == 1 and said.count("toofar: failed:") == 1
    assert "Traceback" not in said
    root = out / "walker.usda"
    assert sorted(variants.list_variants(variants.open_root(root, load=False))) == [
        "happy_p050", "happy_p500", "sad_p050", "standard"]
    doc = json.loads((out / "library.json").read_text())
    assert sorted(f["name"] for f in doc["failed"]) == ["sad_p500", "toofar"]
    assert not (out / "variants" / "sad_p500.usdc").exists()
    log = (out / ".impress" / "build.log").read_text()  # the tracebacks, for whoever looks into it
    assert info.value.log == out / ".impress" / "build.log"
    assert log.count("Traceback (most recent call last)") == 2 and "in synthesize" in log
    # once the weights are fixed, the rebuild is whole and the log of the failures is gone
    spec.write_text(FAILING.replace("5.0]", "1.5]").replace("sad = 4.0", "sad = 0.4"))
    build_library(spec, out, client=client, render=False, features=False, progress=False)
    assert not (out / ".impress" / "build.log").exists()


def test_cli_reports_each_failure_once_and_counts_what_was_made(tmp_path, run_cli):
    spec = tmp_path / "spec.toml"
    spec.write_text(FAILING)
    rc, out, err = run_cli("library", spec, "-o", tmp_path / "lib", "--scheduler", "serial", "--no-features")
    assert rc == 1 and out == ""
    assert err.count("sad_p500: failed: the blended fundamental frequency") == 1
    assert err.count("toofar: failed:") == 1 and "Traceback" not in err
    lib = tmp_path / "lib"
    assert err.strip().splitlines()[-1] == (f"impress library: 2 failed; 4 of 6 variant(s) made, in {lib}; "
                                            f"tracebacks in {lib / '.impress' / 'build.log'}")
    rc, _, quiet = run_cli("library", spec, "-o", tmp_path / "lib2", "--scheduler", "serial", "--no-features",
                           "--quiet")
    assert rc == 1 and quiet.count("sad_p500: failed:") == 1 and quiet.count("toofar: failed:") == 1
    assert len(quiet.strip().splitlines()) == 3


def test_inputs_that_cannot_be_blended_are_refused_before_any_work(tmp_path, run_cli):
    """Each input is loaded and analysed by the spec check: a standard with no stable period (the CMU
    take starts, walks and stops) and an impression on a skeleton the standard's cannot be matched to
    (the sad walk without its legs: on another rig it would be retargeted) are refused in one line
    naming the spec's key, nothing written."""
    from impress.motion import Motion, Skeleton

    sad_motion = skel.read_capture_layer(_ingested(tmp_path, DATA / "bvh/bandai/dataset-1_walk_sad_001.bvh"))
    sk = sad_motion.skeleton
    keep = [j for j, n in enumerate(sk.names) if not any(w in n for w in ("Leg", "Foot", "Toes"))]
    index = {j: i for i, j in enumerate(keep)}
    legless = Skeleton([sk.names[j] for j in keep], [index.get(int(sk.parents[j]), -1) for j in keep],
                       sk.offsets[keep])
    sad = tmp_path / "inputs" / "sad_legless.usdc"
    skel.write_capture_layer(Motion(legless, sad_motion.fps, sad_motion.translations[:, keep],
                                    sad_motion.rotations[:, keep]), sad)
    cases = [
        ("standard", "no stable period", FAILING.replace("bandai/dataset-1_walk_normal_001.bvh", "cmu/131_01.bvh")),
        ("impressions.sad", "have no match in it: UpperLeg_L",
         FAILING.replace(f'"{DATA / "bvh/bandai/dataset-1_walk_sad_001.bvh"}"', f'"{sad}"')),
    ]
    for key, words, text in cases:
        spec = tmp_path / "spec.toml"
        spec.write_text(text)
        rc, out, err = run_cli("library", spec, "-o", tmp_path / "lib", "--no-render")
        assert rc == 2 and out == "", err
        assert err.startswith(f"impress library: error: {spec}:{key}: ") and words in err, err
        assert "cannot be blended" in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err
        assert not (tmp_path / "lib").exists()


def _ingested(tmp_path: Path, bvh: Path) -> Path:
    from impress.formats.bvh import read_bvh

    return skel.write_capture_layer(read_bvh(bvh), tmp_path / "inputs" / f"{bvh.stem}.usdc")


def test_clipped_library_reads_back_the_monolithic_values(library, client, tmp_path):
    out, _ = library
    clipped = tmp_path / "clipped"
    root = build_library(SMALL, clipped, client=client, render=False, progress=False, clip_frames=40)
    doc = json.loads((clipped / "library.json").read_text())
    assert all(v["clipped"] == (v["frames"] > 40) for v in doc["variants"])
    assert sum(v["clipped"] for v in doc["variants"]) >= 6
    for v in doc["variants"]:
        a = skel.read_capture_layer(variants.open_root(root, v["name"]))
        b = skel.read_capture_layer(out / "variants" / f"{v['name']}.usdc")
        np.testing.assert_array_equal(a.rotations, b.rotations, err_msg=v["name"])
        np.testing.assert_array_equal(a.translations, b.translations, err_msg=v["name"])
        if v["clipped"]:
            for f in v["clip_files"]:
                assert Sdf.Layer.FindOrOpen(str(clipped / f)) is not None
    assert_published(clipped)
    # nothing left over: every file in variants/ belongs to a listed variant
    listed = ({v["layer"] for v in doc["variants"]} | {f for v in doc["variants"] for f in v["clip_files"]}
              | {v["inplace_layer"] for v in doc["variants"]})
    on_disk = {p.relative_to(clipped).as_posix() for p in (clipped / "variants").rglob("*") if p.is_file()}
    assert on_disk == listed
    # built again without clips: each variant is one layer again, its bundle gone
    build_library(SMALL, clipped, client=client, render=False, progress=False)
    assert sorted(p.name for p in (clipped / "variants").iterdir()) == sorted(
        f"{v['name']}{kind}.usdc" for v in doc["variants"] for kind in ("", ".inplace"))


def test_root_and_variants_pass_usd_validation(library):
    from pxr import UsdValidation

    out, root = library
    validators = UsdValidation.ValidationRegistry().GetOrLoadAllValidators()
    stages = [Usd.Stage.Open(str(root), Usd.Stage.LoadNone)] + [variants.open_root(root, v)
                                                               for v in ("standard", "sad_m050", "bittersweet")]
    for stage in stages:
        errors = [e.GetMessage() for e in UsdValidation.ValidationContext(validators).Validate(stage)
                  if e.GetType() == UsdValidation.ValidationErrorType.Error]
        assert errors == []


def assert_published(out: Path) -> None:
    """Temporaries are private (mkstemp's 0600, mkdtemp's 0700); published outputs are ordinary files."""
    import os

    mask = os.umask(0o022)
    os.umask(mask)
    for p in out.rglob("*"):
        if ".impress" in p.parts:
            continue
        want = (0o777 if p.is_dir() else 0o666) & ~mask
        assert p.stat().st_mode & 0o777 == want, p


def test_outputs_are_readable_by_others(library):
    assert_published(library[0])


def test_a_second_run_on_the_same_folder_is_refused(tmp_path):
    from impress.batch.store import library_lock
    from impress.errors import InputError

    out = tmp_path / "lib"
    with library_lock(out), pytest.raises(InputError, match=r"another impress library run \(pid \d+\)"):
        build_library(SMALL, out, scheduler="serial", render=False, progress=False)
    assert not (out / "variants").exists()


def test_demo_library(client, tmp_path):
    """The demo's library (impress.batch.build_demo_library): the bundled Bandai walks, normal as the
    standard, four impressions at four weights and two mixes, on the bundled Cesium Man, with the data's
    licenses (renders are exercised by the crash test; here the layers only)."""
    from impress.batch import build_demo_library

    out = tmp_path / "demo"
    root = build_demo_library(out, client=client, render=False, progress=False)
    names = variants.list_variants(variants.open_root(root, load=False))
    assert len(names) == 1 + 4 * 4 + 2 and {"bittersweet", "weary_temper", "tired_p150", "angry_m050"} <= set(names)
    doc = json.loads((out / "library.json").read_text())
    assert sorted(doc["inputs"]) == ["angry", "happy", "sad", "standard", "tired"]
    assert (out / "licenses" / "LICENSE-dataset-1-CC-BY-NC-4.0.txt").is_file()
    assert (out / "licenses" / "LICENSE.md").is_file() and doc["character"]["asset"] == "character/CesiumMan.usda"
    tired = skel.read_capture_layer(variants.open_root(root, "tired_p100"))  # the root plays the character
    assert tired.num_frames > 30 and tired.skeleton.num_joints == 19
    blend = skel.read_capture_layer(out / "variants" / "tired_p100.usdc")  # the blend, on the standard's rig
    assert blend.num_frames == tired.num_frames and blend.skeleton.num_joints == 22
    # a shot of it: the agents play the character, looping its in-place layers
    from impress.usd.shots import make_shot
    from pxr import UsdSkel

    shot, agents = make_shot(out, tmp_path / "shot.usda", agents=3, frames="0:80", seed=2)
    stage = Usd.Stage.Open(str(shot))
    cache = UsdSkel.Cache()
    for agent in agents:
        prim = stage.GetPrimAtPath(f"/shot/{agent.name}")
        cache.Populate(UsdSkel.Root(prim), Usd.PrimDefaultPredicate)
        skeleton = next(p for p in Usd.PrimRange(prim) if p.IsA(UsdSkel.Skeleton))
        query = cache.GetSkelQuery(UsdSkel.Skeleton(skeleton))
        layer = out / next(v for v in doc["variants"] if v["name"] == agent.variant)["character_inplace_layer"]
        own = Usd.Stage.Open(str(layer))
        own_skeleton = next(p for p in own.Traverse() if p.IsA(UsdSkel.Skeleton))
        own_query = UsdSkel.Cache().GetSkelQuery(UsdSkel.Skeleton(own_skeleton))
        frames = int(own.GetEndTimeCode()) + 1
        t = 60
        np.testing.assert_allclose(np.array(query.ComputeJointLocalTransforms(t)),
                                   np.array(own_query.ComputeJointLocalTransforms((t + agent.offset) % frames)),
                                   atol=1e-5)
        assert any(p.GetTypeName() == "Mesh" for p in Usd.PrimRange(prim))  # the character's skin


def test_a_stale_record_is_not_taken_for_this_runs_outcome(library, client, tmp_path):
    """Records are read back from the store instead of fetched from the workers, so one left by an
    earlier run must not pass for this run's: a variant whose layer was damaged is redone, and when
    that fails it is reported failed, not made."""
    out = tmp_path / "walker"
    shutil.copytree(library[0], out)
    layer = out / "variants" / "sad_p050.usdc"
    layer.unlink()
    layer.mkdir()  # the layer cannot be written back under its name now
    (layer / "keep").write_text("")
    with pytest.raises(LibraryIncomplete) as info:
        build_library(SMALL, out, client=client, render=False, progress=False)
    assert list(info.value.failures) == ["sad_p050"]
    assert "sad_p050" not in variants.list_variants(variants.open_root(out / "walker.usda", load=False))

"""Foot contacts in the USD layers and through the commands: ContactsAPI on blend, capture and library
variant layers (value clips too), `impress blend --feet keep|clean`, `[blend] feet` in library specs,
and the feet columns of the features table."""

from __future__ import annotations

import json

import numpy as np
import pytest
from impress.analysis import analyze_paths, features_of, read_table
from impress.batch.library import build_library
from impress.batch.spec import load_spec
from impress.errors import InputError
from impress.formats.bvh import read_bvh
from impress.sample_data import PACKAGE_DATA
from impress.spectral import analyze, synthesize
from impress.spectral.feet import detect_contacts
from impress.usd import clips
from impress.usd.contacts import CONTACTS_API, read_contacts, stage_contacts
from impress.usd.skel import read_capture_layer
from pxr import Usd, UsdSkel, UsdValidation

SMALL = PACKAGE_DATA / "library" / "small.toml"


def _walk(bvh_path, style: str):
    return bvh_path(f"bandai/dataset-1_walk_{style}_001.bvh")


def _anim(stage):
    return next(p for p in stage.Traverse() if p.IsA(UsdSkel.Animation))


@pytest.mark.parametrize("feet", ["clean", "keep"])
def test_blend_layers_record_their_plants(run_cli, bvh_path, tmp_path, feet):
    out = tmp_path / f"{feet}.usdc"
    args = ["blend", _walk(bvh_path, "normal"), _walk(bvh_path, "happy"), "-w", "1.5", "-o", out]
    rc, stdout, err = run_cli(*args, *(["--feet", "keep"] if feet == "keep" else []))
    assert rc == 0, err
    assert ("feet held on 12 plants" in stdout) == (feet == "clean"), stdout  # heel and toe, 3 cycles
    normal, happy = (analyze(read_bvh(_walk(bvh_path, s))) for s in ("normal", "happy"))
    want = synthesize(normal, [(happy, 1.5)], feet=feet)
    stage = Usd.Stage.Open(str(out))
    anim = _anim(stage)
    assert anim.HasAPI(CONTACTS_API)
    contacts, done = read_contacts(anim, np.arange(want.motion.num_frames))
    assert done == feet and contacts.timing == "blended"
    assert contacts.joints == ("Foot_L", "Toes_L", "Foot_R", "Toes_R")
    np.testing.assert_array_equal(contacts.planted, want.contacts.planted)
    np.testing.assert_allclose(contacts.ground, want.contacts.ground)
    motion = read_capture_layer(out)
    assert np.abs(motion.translations - want.motion.translations).max() < 1e-5  # float32 in the layer
    validators = UsdValidation.ValidationRegistry().GetOrLoadAllValidators()
    errors = [e.GetMessage() for e in UsdValidation.ValidationContext(validators).Validate(stage)
              if e.GetType() == UsdValidation.ValidationErrorType.Error]
    assert errors == []
    # the analysis reads the layer's own plants: what the blend held, not what a detector would guess
    row = analyze_paths([out])[0]
    feats = features_of(motion, contacts=contacts)
    assert row["plant_slide_max_cm"] == pytest.approx(feats["plant_slide_max_cm"])
    assert (row["plant_slide_max_cm"] < 0.01) == (feet == "clean")


def test_a_bad_feet_option_is_one_line(run_cli, bvh_path, tmp_path):
    rc, _, err = run_cli("blend", _walk(bvh_path, "normal"), _walk(bvh_path, "sad"), "-w", "0.5", "--feet",
                         "hold", "-o", tmp_path / "x.usdc")
    assert rc == 2 and "--feet" in err and "invalid choice" in err and not (tmp_path / "x.usdc").exists()
    with pytest.raises(InputError, match="feet must be one of clean, keep"):
        synthesize(analyze(read_bvh(_walk(bvh_path, "normal"))), [], feet="hold")


def test_feet_given_by_name_on_the_command_line(run_cli, bvh_path, tmp_path):
    """--foot-joints: the feet the blend is planted on are the ones given (here the heels alone), recorded
    in the layer, and what its analysis measures; a joint the skeleton lacks is one line naming it."""
    out = tmp_path / "heels.usdc"
    args = ["blend", _walk(bvh_path, "normal"), _walk(bvh_path, "sad"), "-w", "1.5", "-o", out]
    rc, stdout, err = run_cli(*args, "--foot-joints", "L=Foot_L", "R=Foot_R")
    assert rc == 0, err
    assert "feet held on 6 plants" in stdout, stdout  # a heel a cycle per foot, 3 cycles
    stage = Usd.Stage.Open(str(out))
    contacts, done = read_contacts(_anim(stage), np.arange(5))
    assert contacts.joints == ("Foot_L", "Foot_R") and done == "clean"
    row = analyze_paths([out])[0]
    assert row["plant_slide_max_cm"] < 0.01  # the heels' plants, as held (not the toes, which were not)
    rc, _, err = run_cli(*args, "--foot-joints", "L=Ankle_L", "R=Foot_R")
    assert rc == 2 and "no joint named 'Ankle_L' for the L foot" in err and len(err.strip().splitlines()) == 1
    rc, _, err = run_cli(*args, "--foot-joints", "L=Foot_L,Toes_L,X", "R=Foot_R")
    assert rc == 2 and "expected SIDE=HEEL or SIDE=HEEL,TOE" in err


def test_ingested_captures_carry_their_detected_plants(run_cli, bvh_path, tmp_path):
    out = tmp_path / "sad.usda"
    rc, _, err = run_cli("ingest", _walk(bvh_path, "sad"), "-o", out)
    assert rc == 0, err
    motion = read_bvh(_walk(bvh_path, "sad"))
    contacts = stage_contacts(Usd.Stage.Open(str(out)), motion.num_frames)
    want = detect_contacts(motion)
    np.testing.assert_array_equal(contacts.planted, want.planted)
    assert contacts.timing == "detected"
    assert "contacts:planted" in out.read_text()  # time-sampled, one bool per contact joint


def test_value_clipped_layers_read_back_their_plants(bvh_path, tmp_path):
    from impress.usd.blends import blend_files

    mono = tmp_path / "mono.usdc"
    res = blend_files(_walk(bvh_path, "normal"), [(_walk(bvh_path, "tired"), 0.5, None)], mono, name="walker",
                      out_cycles=6)
    entry = tmp_path / "clipped.usdc"
    clips.write_clipped(mono, entry, "/walker/Skeleton/Animation", 40, tag="t")
    stage = Usd.Stage.Open(str(entry))
    contacts = stage_contacts(stage, res.motion.num_frames)
    assert contacts is not None and contacts.num_frames == res.motion.num_frames > 80
    np.testing.assert_array_equal(contacts.planted, res.contacts.planted)


def test_library_spec_feet_key(tmp_path):
    text = SMALL.read_text() + '\n[blend]\nfeet = "keep"\n'  # (a table after the top-level keys)
    spec_path = tmp_path / "keep.toml"
    spec_path.write_text(text.replace("../bvh", str(PACKAGE_DATA / "bvh")))
    assert load_spec(spec_path).blend == {"feet": "keep"}
    bad = tmp_path / "bad.toml"
    bad.write_text(spec_path.read_text().replace('feet = "keep"', 'feet = "hold"'))
    with pytest.raises(InputError) as info:
        load_spec(bad)
    assert str(info.value).startswith(f"{bad.resolve()}:blend.feet: ") and "\n" not in str(info.value)
    # a library built with feet = "keep": its variants are the blends as synthesised, plants recorded
    out = tmp_path / "lib"
    build_library(spec_path, out, scheduler="serial", render=False, features=False, progress=False)
    doc = json.loads((out / "library.json").read_text())
    assert doc["blend"] == {"feet": "keep"}
    stage = Usd.Stage.Open(str(out / "variants" / "sad_p050.usdc"))
    got = read_contacts(_anim(stage), np.arange(5))
    assert got is not None and got[1] == "keep"
    std_stage = Usd.Stage.Open(str(out / "variants" / "standard.usdc"))  # (held: its prims live with it)
    standard = read_contacts(_anim(std_stage), np.arange(5))
    # the standard is a loop through the same synthesis at w = 0 (shots loop it): its feet as every variant's
    assert standard is not None and standard[1] == "keep" and standard[0].joints == got[0].joints
    # [blend] foot_joints: the library's feet given by name (the heels alone here), on every variant
    heels = tmp_path / "heels.toml"
    heels.write_text(spec_path.read_text().replace('feet = "keep"', 'foot_joints = { L = ["Foot_L"], R = ["Foot_R"] }'))
    assert load_spec(heels).blend == {"foot_joints": {"L": ["Foot_L"], "R": ["Foot_R"]}}
    out = tmp_path / "heels"
    build_library(heels, out, scheduler="serial", render=False, features=False, progress=False)
    for name in ("standard", "sad_p050"):
        stage = Usd.Stage.Open(str(out / "variants" / f"{name}.usdc"))
        got = read_contacts(_anim(stage), np.arange(5))
        assert got[0].joints == ("Foot_L", "Foot_R"), name
    for text in ('foot_joints = { L = ["Foot_L"] }', 'foot_joints = { L = [], R = ["Foot_R"] }',
                 'foot_joints = { L = ["Foot_L", "Toes_L", "X"], R = ["Foot_R"] }'):
        bad.write_text(spec_path.read_text().replace('feet = "keep"', text))
        with pytest.raises(InputError, match=r":blend\.foot_joints"):
            load_spec(bad)


def test_features_describe_the_feet_columns(bvh_path, tmp_path):
    from impress.analysis import write_table

    rows = analyze_paths([_walk(bvh_path, "normal")])
    csv_path, json_path = write_table(rows, tmp_path / "features.csv")
    doc = json.loads(json_path.read_text())
    described = {c["name"]: c["description"] for c in doc["columns"]}
    for col in ("skate_gmd", "skate_humos", "plant_slide_cm", "plant_slide_max_cm", "floor_penetration_cm",
                "floor_height_m", "plants_per_cycle:Foot_L", "duty_factor:Foot_R"):
        assert described[col], col
    row = read_table(json_path)[0]
    assert row["skate_gmd"] == pytest.approx(0.111, abs=0.005)  # the figure for the normal walk
    assert row["plants_per_cycle:Foot_L"] == pytest.approx(1.0, abs=0.05)
    assert 0.45 < row["duty_factor:Foot_L"] < 0.6
    # a skeleton without feet: the columns are there, empty, not zero
    hands = read_bvh(_walk(bvh_path, "normal"))
    from dataclasses import replace

    from impress.motion import Skeleton

    sk = hands.skeleton
    renamed = Skeleton(names=[n.replace("Foot", "Paw").replace("Toes", "Claw") for n in sk.names],
                       parents=sk.parents, offsets=sk.offsets, channels=sk.channels)
    feats = features_of(replace(hands, skeleton=renamed))
    assert np.isnan(feats["skate_gmd"]) and np.isnan(feats["duty_factor:Foot_L"])

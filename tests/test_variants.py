"""Asset roots: the impression variant set lists exactly the variants, each selection gives its layer's
animation through a payload, the default is the standard, and LoadNone opens no animation at all."""

from __future__ import annotations

import numpy as np
import pytest
from impress.formats.bvh import read_bvh
from impress.usd import skel, variants
from impress.usd.impression import apply_impression, read_impression
from pxr import Sdf, Usd, UsdSkel

STYLES = {"standard": "normal", "sad_p100": "sad", "happy_p100": "happy", "angry_p100": "angry"}


@pytest.fixture(scope="module")
def library(tmp_path_factory, bvh_path):
    out = tmp_path_factory.mktemp("root")
    entries = []
    for vname, style in STYLES.items():
        motion = read_bvh(bvh_path(f"bandai/dataset-1_walk_{style}_001.bvh"))
        layer = out / "variants" / f"{vname}.usdc"

        def annotate(stage, skel_prim, anim_prim, vname=vname):
            apply_impression(anim_prim, names=[vname.split("_")[0]], weights=[1.0])

        skel.write_capture_layer(motion, layer, name="walker", annotate=annotate)
        entries.append((vname, f"variants/{vname}.usdc"))
    root = variants.write_asset_root(out / "walker.usda", "walker", out / "variants" / "standard.usdc", entries)
    return out, root


def test_root_lists_exactly_the_variants_with_standard_default(library):
    out, root = library
    stage = variants.open_root(root, load=False)
    assert sorted(variants.list_variants(stage)) == sorted(STYLES)
    assert variants.selected_variant(stage) == "standard"
    prim = stage.GetDefaultPrim()
    assert prim.GetPath() == Sdf.Path("/walker") and prim.IsA(UsdSkel.Root)
    assert prim.GetVariantSets().GetNames() == ["impression"]
    assert variants.variant_payloads(root) == {v: f"./variants/{v}.usdc" for v in STYLES}
    # the root is thin text: no time samples of its own
    layer = Sdf.Layer.FindOrOpen(str(root))
    assert layer.GetFileFormat().formatId == "usda"
    assert "timeSamples" not in layer.ExportToString()


def test_load_none_opens_no_animation_layer(library):
    out, root = library
    stage = Usd.Stage.Open(str(root), Usd.Stage.LoadNone)
    used = {Sdf.Layer.FindOrOpen(str(root)).identifier}
    assert {lyr.identifier for lyr in stage.GetUsedLayers() if not lyr.anonymous} == used
    anim = stage.GetPrimAtPath("/walker/Skeleton/Animation")
    assert anim and not anim.IsLoaded()
    assert not anim.GetAttribute("rotations").HasValue()
    # the skeleton itself is there, unloaded: joints and rest pose for browsing
    sk = UsdSkel.Skeleton(stage.GetPrimAtPath("/walker/Skeleton"))
    assert len(sk.GetJointsAttr().Get()) == 22


@pytest.mark.parametrize("vname", list(STYLES))
def test_selecting_a_variant_gives_its_animation(library, vname):
    out, root = library
    stage = variants.open_root(root, vname)
    composed = skel.read_capture_layer(stage)
    direct = skel.read_capture_layer(out / "variants" / f"{vname}.usdc")
    assert composed.num_frames == direct.num_frames
    np.testing.assert_array_equal(composed.rotations, direct.rotations)
    np.testing.assert_array_equal(composed.translations, direct.translations)
    anim = stage.GetPrimAtPath("/walker/Skeleton/Animation")
    assert read_impression(anim)["names"] == [vname.split("_")[0]]
    # the selection went to the session layer: the root file is untouched
    assert variants.selected_variant(variants.open_root(root, load=False)) == "standard"


def test_variants_differ_and_skel_binds(library):
    out, root = library
    sad = skel.read_capture_layer(variants.open_root(root, "sad_p100"))
    std = skel.read_capture_layer(variants.open_root(root, "standard"))
    assert sad.num_frames != std.num_frames
    pos = skel.usd_world_positions(variants.open_root(root, "sad_p100"))
    assert pos.shape == (sad.num_frames, 22, 3)
    np.testing.assert_allclose(pos, sad.world_positions(), atol=1e-4)


def test_unknown_variant_is_refused(library):
    from impress.errors import InputError

    with pytest.raises(InputError, match="no variant 'joyful'.*have: "):
        variants.open_root(library[1], "joyful")

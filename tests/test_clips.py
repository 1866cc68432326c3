"""Value clips: a long take authored as clips (UsdUtils.StitchClips, manifest and topology) reads back
exactly the monolithic layer's values at every frame, across clip boundaries too, directly and through
an asset root's payload."""

from __future__ import annotations

import numpy as np
import pytest
from impress.formats.bvh import read_bvh
from impress.usd import clips, skel, variants
from pxr import Sdf, Usd

ANIM = "/walker/Skeleton/Animation"
CLIP = 50


@pytest.fixture(scope="module")
def take(tmp_path_factory, bvh_path):
    out = tmp_path_factory.mktemp("clips")
    motion = read_bvh(bvh_path("bandai/dataset-1_walk_sad_001.bvh"))  # 347 frames
    mono = skel.write_capture_layer(motion, out / "mono.usdc", name="walker")
    files = clips.write_clipped(mono, out / "variants" / "sad_p100.usdc", ANIM, CLIP, tag="t1")
    return out, motion, mono, files


def test_bounds_cover_the_take_and_share_boundary_frames():
    assert clips.clip_bounds(0, 346, 50) == [(a, min(a + 50.0, 346.0)) for a in range(0, 346, 50)]
    assert clips.clip_bounds(0, 100, 50) == [(0.0, 50.0), (50.0, 100.0)]
    assert clips.clip_bounds(0, 100.5, 50) == [(0.0, 50.0), (50.0, 100.5)]  # no one-frame tail clip
    assert clips.clip_bounds(0, 10, 50) == [(0.0, 10.0)]


def test_bundle_layout(take):
    out, motion, mono, files = take
    entry = files[-1]
    assert entry == out / "variants" / "sad_p100.usdc"
    bundle = out / "variants" / "sad_p100.clips-t1"
    clip_files = sorted((bundle / "clips").glob("*.usdc"))
    assert len(clip_files) == 7  # 0-50, 50-100, ..., 300-346
    assert (bundle / "sad_p100.topology.usdc").is_file() and (bundle / "sad_p100.manifest.usdc").is_file()
    stitched = Sdf.Layer.FindOrOpen(str(bundle / "sad_p100.usdc"))
    info = stitched.GetPrimAtPath(ANIM).GetInfo("clips")["default"]
    assert [Sdf.AssetPath(p).path for p in info["assetPaths"]] == [f"./clips/{p.name}" for p in clip_files]
    assert info["manifestAssetPath"].path == "./sad_p100.manifest.usdc"
    assert list(stitched.subLayerPaths) == ["./sad_p100.topology.usdc"]
    # each clip holds its own frames only (plus the shared boundary frame)
    first = Sdf.Layer.FindOrOpen(str(clip_files[1]))
    times = first.ListTimeSamplesForPath(Sdf.Path(ANIM + ".rotations"))
    assert times[0] == 50.0 and times[-1] == 100.0 and len(times) == 51
    # the topology has no time samples, the attributes' defaults and schemas only
    topo = Sdf.Layer.FindOrOpen(str(bundle / "sad_p100.topology.usdc"))
    assert not topo.ListTimeSamplesForPath(Sdf.Path(ANIM + ".rotations"))
    assert clips.bundle_of(entry) == bundle
    assert not [p for p in (out / "variants").iterdir() if p.name.startswith(".")]


def _values(stage, times, attr):
    a = stage.GetPrimAtPath(ANIM).GetAttribute(attr)
    return np.stack([np.asarray(a.Get(float(t)), dtype=np.float64) for t in times])


def test_clips_equal_monolithic_at_every_frame(take):
    out, motion, mono, files = take
    a, b = Usd.Stage.Open(str(mono)), Usd.Stage.Open(str(files[-1]))
    frames = np.arange(-2, motion.num_frames + 2)  # held values outside the range too
    for attr in ("translations", "rotations", "scales"):
        np.testing.assert_array_equal(_values(a, frames, attr), _values(b, frames, attr), err_msg=attr)
    assert a.GetPrimAtPath(ANIM).GetAttribute("joints").Get() == b.GetPrimAtPath(ANIM).GetAttribute("joints").Get()
    read_a, read_b = skel.read_capture_layer(mono), skel.read_capture_layer(files[-1])
    np.testing.assert_array_equal(read_a.rotations, read_b.rotations)
    np.testing.assert_array_equal(read_a.translations, read_b.translations)
    assert read_b.num_frames == motion.num_frames and read_b.fps == motion.fps


def test_clips_interpolate_like_monolithic_across_boundaries(take):
    """Between frames, in particular between the last frame of one clip and the first of the next,
    the clipped layer interpolates inside one clip exactly as the monolithic layer does (to float32
    rounding of the interpolation parameter)."""
    out, motion, mono, files = take
    a, b = Usd.Stage.Open(str(mono)), Usd.Stage.Open(str(files[-1]))
    times = np.concatenate([np.arange(0, motion.num_frames - 1) + 0.5,
                            [k * CLIP + d for k in range(1, 7) for d in (-0.75, -0.25, 0.25, 0.75)]])
    for attr in ("translations", "rotations"):
        va, vb = _values(a, times, attr), _values(b, times, attr)
        np.testing.assert_allclose(va, vb, rtol=0, atol=2.5e-7, err_msg=attr)
    # and the values do move across a boundary (not held at the clip's last sample)
    va = _values(b, [CLIP - 1, CLIP - 0.5, CLIP], "rotations")
    assert not np.array_equal(va[0], va[1]) and not np.array_equal(va[1], va[2])


def test_clipped_layer_through_an_asset_root(take):
    out, motion, mono, files = take
    std = skel.write_capture_layer(motion, out / "variants" / "standard.usdc", name="walker")
    root = variants.write_asset_root(out / "walker.usda", "walker", files[-1],
                                     [("standard", "variants/standard.usdc"), ("sad_p100", "variants/sad_p100.usdc")])
    via_root = skel.read_capture_layer(variants.open_root(root, "sad_p100"))
    direct = skel.read_capture_layer(std)
    np.testing.assert_array_equal(via_root.rotations, direct.rotations)
    unloaded = Usd.Stage.Open(str(root), Usd.Stage.LoadNone)
    used = [lyr.identifier for lyr in unloaded.GetUsedLayers()]
    assert all("variants" not in u for u in used), used


def test_rewrite_replaces_the_bundle(take, tmp_path):
    out, motion, mono, files = take
    entry = tmp_path / "v.usdc"
    clips.write_clipped(mono, entry, ANIM, 100, tag="old")
    clips.write_clipped(mono, entry, ANIM, 120, tag="new")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["v.clips-new", "v.usdc"]
    assert len(list((tmp_path / "v.clips-new" / "clips").iterdir())) == 3
    np.testing.assert_array_equal(skel.read_capture_layer(entry).rotations, skel.read_capture_layer(mono).rotations)

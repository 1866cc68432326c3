"""A library on a character: the spec's [character] (Khronos' CesiumMan, imported from its glTF) makes the
asset root reference the character, every variant retargeted onto it and played by the variant set;
its turntables draw the skinned, textured mesh. And an impression on another skeleton is retargeted."""

from __future__ import annotations

import json

import numpy as np
import pytest
from impress import sample_data
from impress.batch.library import build_library
from impress.usd import skel, variants
from pxr import Usd, UsdGeom, UsdSkel

SIZE = (128, 128)


def _spec(tmp_path, extra: str = "", sad: str | None = None) -> str:
    walk = lambda s: sample_data.bvh_file(f"bandai/dataset-1_walk_{s}_001.bvh").as_posix()  # noqa: E731
    text = f'''name = "walker"
standard = "{walk('normal')}"
weights = [0.5, 1.0]
[impressions]
sad = "{sad or walk('sad')}"
{extra}'''
    path = tmp_path / "spec.toml"
    path.write_text(text)
    return path


@pytest.fixture(scope="module")
def library(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("on_cesium")
    spec = _spec(tmp, f'''[render]
turntable = 3
size = [{SIZE[0]}, {SIZE[1]}]
review = false
[character]
asset = "{sample_data.character_file().as_posix()}"
''')
    root = build_library(spec, tmp / "lib", scheduler="serial", features=False, progress=False)
    return root


def skinned(stage: Usd.Stage, mesh_path, time: float) -> np.ndarray:
    """The mesh's points as UsdSkel skins them at `time` (its queries; the stage's layers untouched)."""
    cache = UsdSkel.Cache()
    cache.Populate(UsdSkel.Root(stage.GetDefaultPrim()), Usd.PrimDefaultPredicate)
    mesh = stage.GetPrimAtPath(mesh_path)
    query = cache.GetSkinningQuery(mesh)
    skel = cache.GetSkelQuery(UsdSkel.BindingAPI(mesh).GetInheritedSkeleton())
    xforms = skel.ComputeSkinningTransforms(Usd.TimeCode(time))
    points = UsdGeom.Mesh(mesh).GetPointsAttr().Get()
    assert query.ComputeSkinnedPoints(xforms, points, Usd.TimeCode(time))
    return np.array(points)


def test_the_root_references_the_character_and_every_variant_plays_it(library):
    lib = library.parent
    doc = json.loads((lib / "library.json").read_text())
    assert doc["character"]["asset"] == "character/CesiumMan.usda" and doc["character"]["map"]["leg_joint_L_1"] == \
        "UpperLeg_L"
    stage = Usd.Stage.Open(str(library))
    root = stage.GetDefaultPrim()
    assert root.IsA(UsdSkel.Root) and Usd.ModelAPI(root).GetKind() == "component"
    names = variants.list_variants(stage)
    assert set(names) == {
        v["name"] for v in doc["variants"]}
    mesh_path = next(p.GetPath() for p in stage.Traverse() if p.IsA(UsdGeom.Mesh))
    bind = np.array(UsdGeom.Mesh(stage.GetPrimAtPath(mesh_path)).GetPointsAttr().Get())
    frame10 = {}
    for v in doc["variants"]:
        composed = variants.open_root(library, v["name"])
        motion = skel.read_capture_layer(composed)
        assert motion.num_frames == v["frames"] and motion.skeleton.num_joints == 19  # the character's joints
        pts = skinned(composed, mesh_path, 10.0)
        assert np.isfinite(pts).all() and np.abs(pts - bind).max() > 0.05  # the walk deforms the mesh
        frame10[v["name"]] = pts
        layer = skel.read_capture_layer(lib / v["character_layer"])
        np.testing.assert_allclose(layer.rotations, motion.rotations, atol=1e-6)  # the payload is that layer
    # the variant set switches animations: each variant poses the character its own way
    a, b, c = frame10.values()
    assert np.abs(a - b).max() > 0.01 and np.abs(b - c).max() > 0.01


def test_its_turntables_show_the_textured_mesh_not_capsules(library):
    from impress.render.images import read_image
    from impress.render.source import load_render_scene
    from impress.render.turntable import Turntable

    lib = library.parent
    doc = json.loads((lib / "library.json").read_text())
    v = next(v for v in doc["variants"] if v["name"] == "sad_p100")
    png, meta = read_image(lib / v["renders"]["frames"][0])
    assert meta["source"] == v["character_layer"] and meta["skinned_meshes"]
    motion, _, skins = load_render_scene(lib / v["character_layer"])
    with Turntable(motion, size=SIZE, steps=3, skins=skins) as tt:
        mine = tt.render(0)[0].astype(np.float64) / 255.0
        mesh = tt.figure_mask(0)
        with Turntable(motion, size=SIZE, steps=3) as caps:  # the capsule figure, seen by the same camera
            caps.camera_poses = tt.camera_poses
            capsule = caps.figure_mask(0)
    assert np.abs(mine - png[..., :3]).mean() < 0.01  # the library's frame is the skinned render
    beyond = mesh & ~capsule
    assert mesh.sum() > 300 and beyond.sum() > 0.2 * mesh.sum(), (mesh.sum(), beyond.sum())
    # textured: CesiumMan's blue and green stripes, colours neither the capsules nor the ground have
    rgb = png[..., :3][mesh]
    coloured = (rgb[:, 2] > rgb[:, 0] + 0.15) | (rgb[:, 1] > rgb[:, 0] + 0.15)
    assert coloured.mean() > 0.05, coloured.mean()


def test_impress_render_of_the_root_draws_the_character(library, tmp_path, run_cli):
    from impress.render.images import read_meta

    rc, _, err = run_cli("render", library, "--variant", "impression=sad_p050", "-o", tmp_path / "r",
                         "--turntable", "1", "--size", "96x96", "--no-gif")
    assert rc == 0, err
    meta = read_meta(tmp_path / "r" / "frame_0000.png")
    assert meta["variant"] == "sad_p050" and meta["skinned_meshes"] == ["/walker/Geom/Cesium_Man"]


def test_an_impression_on_a_renamed_rig_is_retargeted_onto_the_standards(tmp_path):
    """The sad walk with one joint renamed (Spine -> Torso: it broke a library half-way before) is
    matched and retargeted; its variants are the original's."""
    sad = tmp_path / "sad_renamed.bvh"
    original = sample_data.bvh_file("bandai/dataset-1_walk_sad_001.bvh")
    sad.write_text(original.read_text().replace("JOINT Spine", "JOINT Torso"))
    a = build_library(_spec(tmp_path, sad=sad.as_posix()), tmp_path / "renamed", scheduler="serial",
                      features=False, render=False, progress=False)
    (tmp_path / "orig").mkdir()
    b = build_library(_spec(tmp_path / "orig"), tmp_path / "original", scheduler="serial", features=False,
                      render=False, progress=False)
    for name in ("sad_p050", "sad_p100"):
        ma = skel.read_capture_layer(a.parent / "variants" / f"{name}.usdc")
        mb = skel.read_capture_layer(b.parent / "variants" / f"{name}.usdc")
        assert ma.skeleton.names == mb.skeleton.names  # the standard's skeleton
        np.testing.assert_allclose(ma.world_positions(), mb.world_positions(), atol=1e-4)


def test_the_librarys_files_include_its_character_and_every_layer_form(library, run_cli):
    """What a command reading the library must never write over (batch.manifest Library.files) holds the
    character's copy with its texture and every variant's character and in-place layers: an output aimed
    at one of them is refused and the file kept."""
    from impress.batch.manifest import read_library

    lib = read_library(library.parent)
    files = {p.relative_to(lib.dir).as_posix() for p in lib.files()}
    textures = [p for p in (lib.dir / "character" / "textures").iterdir() if p.is_file()]
    assert textures and {"character/CesiumMan.usda", *(p.relative_to(lib.dir).as_posix() for p in textures)} <= files
    for v in lib.variants:
        assert {v.info["character_layer"], v.info["inplace_layer"], v.info["character_inplace_layer"]} <= files
    target = lib.dir / lib.variants[1].info["character_inplace_layer"]
    before = target.read_bytes()
    rc, _, err = run_cli("shot", lib.dir, "-o", target, "--agents", "1", "--frames", "1:4")
    assert rc == 2 and "input" in err and target.read_bytes() == before

"""Offscreen rendering on EGL (llvmpipe here): turntables of a real walk, images and their metadata,
the render CLI's inputs (layers, asset-root variants) and its errors. Small images: llvmpipe is slow."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from impress.formats.bvh import read_bvh
from impress.render import gl
from impress.render.images import gif_frame_count, read_image, read_meta, to_linear, write_exr, write_png
from impress.render.source import load_render_input
from impress.render.turntable import Turntable, parse_size, render_turntable
from impress.usd.skel import write_capture_layer

ROOT = Path(__file__).resolve().parent.parent
WALK = "bandai/dataset-1_walk_normal_001.bvh"


@pytest.fixture(scope="module")
def walk(bvh_path):
    return read_bvh(bvh_path(WALK))


def test_turntable_of_a_real_walk_shows_the_figure_upright_and_moving(walk):
    sk = walk.skeleton
    head = sk.index("Head")
    feet = [sk.index(n) for n in ("Foot_L", "Foot_R", "Toes_L", "Toes_R")]
    with Turntable(walk, size=(160, 128), steps=8) as tt:
        images, shares = [], []
        for k in range(tt.steps):
            color, depth = tt.render(k)
            assert color.shape == (128, 160, 3) and color.dtype == np.uint8
            mask = tt.figure_mask(k)
            shares.append(mask.mean())
            images.append(color.astype(np.int16))
            xy = tt.project_joints(k)
            # the head projects above (smaller y than) every foot, and inside the picture
            assert xy[head, 1] < xy[feet, 1].min() - 0.25 * 128, (k, xy[head], xy[feet])
            assert 0 <= xy[head, 0] < 160 and 0 <= xy[head, 1] < 128
            hx, hy = np.clip(np.round(xy[head]).astype(int), 0, [159, 127])
            assert mask[max(hy - 3, 0):hy + 4, max(hx - 3, 0):hx + 4].any()  # the head is drawn where it projects
            assert (depth > 0).mean() > mask.mean()  # the ground is drawn as well
        assert np.all(np.array(shares) > 0.02) and np.all(np.array(shares) < 0.35), shares
        for a, b in zip(images, images[1:], strict=False):
            assert np.abs(a - b).mean() > 1.0  # successive frames differ (camera and pose move)
        # playing samples the whole walk evenly; the camera goes once around; only those frames are posed
        assert tt.frames[0] == 0 and tt.frames[-1] > 0.8 * walk.num_frames
        assert tt.scene.geo.bones.shape[0] == len(np.unique(tt.frames)) == 8
        assert np.allclose(np.diff(tt.angles), 2 * np.pi / 8)


def test_held_frame_turntable_poses_one_frame(walk):
    with Turntable(walk, size=64, steps=3, frame=40) as tt:
        assert list(tt.frames) == [40, 40, 40]
    with pytest.raises(Exception, match="outside the motion"):
        Turntable(walk, size=64, steps=3, frame=walk.num_frames)


def test_render_turntable_writes_png_exr_gif_with_metadata(walk, tmp_path):
    meta = {"source": "walk.usdc", "variant": "sad_p050", "weight": 0.5, "impressions": ["sad"]}
    pngs = render_turntable(walk[::4], tmp_path / "tt", steps=4, size=(96, 80), exr=True, meta=meta,
                            gif=tmp_path / "tt.gif")
    assert [p.name for p in pngs] == [f"frame_{k:04d}.png" for k in range(4)]
    assert gif_frame_count(tmp_path / "tt.gif") == 4
    for k, png in enumerate(pngs):
        exr = png.with_suffix(".exr")
        m = read_meta(exr)
        assert m["variant"] == "sad_p050" and m["weight"] == 0.5 and m["source"] == "walk.usdc"
        assert m["step"] == k and m["frame"] == (k * walk[::4].num_frames) // 4
        assert read_meta(png) == m  # PNG carries the same facts
        rgb, _ = read_image(png)
        lin, _ = read_image(exr)
        assert lin.shape == (80, 96, 5)  # R G B A Z
        alpha = lin[..., 3]
        assert set(np.unique(alpha)) <= {0.0, 1.0} and 0 < alpha.mean() < 1
        # linear half = the PNG's display values through pyrender's 2.2 gamma, premultiplied
        expect = to_linear(np.round(rgb[..., :3] * 255)) * alpha[..., None]
        assert np.abs(lin[..., :3] - expect).max() < 2e-3
        assert (lin[..., 4][alpha > 0] > 0).all() and (lin[..., 4][alpha == 0] == 0).all()

    import OpenImageIO as oiio

    spec = oiio.ImageInput.open(str(pngs[0].with_suffix(".exr"))).spec()
    assert spec.channelformats[:4] == (oiio.TypeDesc("half"),) * 4
    assert spec.getattribute("impress:variant") == "sad_p050"  # typed per-key attributes, for any EXR tool
    assert spec.getattribute("impress:frame") == 0


def test_image_metadata_round_trips(tmp_path):
    meta = {"source": "a b/c.usdc", "variant": "happy_m050", "weight": -0.5, "frame": 12, "flag": True,
            "weights": [0.25, 0.75], "nested": {"x": 1}}
    px = np.zeros((4, 5, 3), np.uint8)
    px[1, 2] = (255, 128, 0)
    write_png(tmp_path / "a.png", px, meta)
    write_exr(tmp_path / "a.exr", np.ones((4, 5, 4), np.float32) * 0.25, np.full((4, 5), 2.5), meta)
    for name in ("a.png", "a.exr"):
        assert read_meta(tmp_path / name) == meta
    back, _ = read_image(tmp_path / "a.png")
    assert np.array_equal(np.round(back * 255).astype(np.uint8), px)


def test_parse_size():
    assert parse_size("640x360") == (640, 360) and parse_size(256) == (256, 256) and parse_size("128") == (128, 128)
    for bad in ("axb", "0x10", "10x-1"):
        with pytest.raises(Exception, match="size"):
            parse_size(bad)


# ---- inputs: layers and asset roots with variants ------------------------------------------------------
def _asset_root(tmp_path: Path, variants: dict[str, Path], fps: float = 10.0) -> Path:
    """A tiny asset root: SkelRoot /walker whose variant set 'impression' payloads capture layers
    (metres, Y up, the layers' frame rate: the stage metadata comes from the root layer)."""
    from pxr import Sdf, Usd, UsdGeom, UsdSkel

    root = tmp_path / "walker.usda"
    stage = Usd.Stage.CreateNew(str(root))
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
    stage.SetTimeCodesPerSecond(fps)
    prim = UsdSkel.Root.Define(stage, "/walker").GetPrim()
    stage.SetDefaultPrim(prim)
    vset = prim.GetVariantSets().AddVariantSet("impression")
    for name, layer in variants.items():
        vset.AddVariant(name)
        vset.SetVariantSelection(name)
        with vset.GetVariantEditContext():
            prim.GetPayloads().AddPayload(Sdf.Payload("./" + os.path.relpath(layer, tmp_path), "/walker"))
    if variants:
        vset.SetVariantSelection(next(iter(variants)))
    stage.GetRootLayer().Save()
    return root


@pytest.fixture(scope="module")
def layers(tmp_path_factory, bvh_path):
    d = tmp_path_factory.mktemp("layers")
    normal = read_bvh(bvh_path(WALK))[:60:3]
    sad = read_bvh(bvh_path("bandai/dataset-1_walk_sad_001.bvh"))[:60:3]
    from impress.usd.impression import write_blend_layer

    return {
        "standard": (write_capture_layer(normal, d / "standard.usdc", name="walker"), normal),
        "sad_p100": (write_blend_layer(sad, {"names": ["sad"], "weights": [1.0]}, d / "sad_p100.usdc",
                                       name="walker"), sad),
    }


def test_variant_selection_reads_the_payloaded_animation(tmp_path, layers):
    root = _asset_root(tmp_path, {k: v[0] for k, v in layers.items()})
    before = root.read_bytes()
    for name, (_, motion) in layers.items():
        got, meta = load_render_input(root, f"impression={name}")
        assert meta["variant"] == name and meta["source"] == str(root)
        dot = np.abs(np.sum(got.rotations * motion.rotations, axis=-1))  # q and -q are one rotation
        assert np.allclose(dot, 1.0, atol=1e-5)
        assert np.allclose(got.world_positions(), motion.world_positions(), atol=1e-4)
        assert got.fps == pytest.approx(motion.fps)
    assert meta["weight"] == 1.0 and meta["impressions"] == ["sad"]
    assert root.read_bytes() == before  # the selection lives in the session layer only
    # without --variant: the root's own selection, named in the metadata
    got, meta = load_render_input(root)
    assert meta["variant"] == "standard" and meta["variant_set"] == "impression"
    assert np.allclose(got.world_positions(), layers["standard"][1].world_positions(), atol=1e-4)


def test_render_cli_on_a_variant_writes_frames(tmp_path, layers, run_cli):
    root = _asset_root(tmp_path, {k: v[0] for k, v in layers.items()})
    rc, out, err = run_cli("render", root, "-o", tmp_path / "out", "--variant", "impression=sad_p100",
                           "--turntable", "3", "--size", "64x48", "--exr")
    assert rc == 0, err
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == [
        "frame_0000.exr", "frame_0000.png", "frame_0001.exr", "frame_0001.png", "frame_0002.exr",
        "frame_0002.png", "turntable.gif"]
    m = read_meta(tmp_path / "out" / "frame_0001.exr")
    assert m["variant"] == "sad_p100" and m["weight"] == 1.0 and m["source"] == str(root)
    # a plain capture layer, holding one frame
    rc, _, err = run_cli("render", layers["standard"][0], "-o", tmp_path / "std", "--turntable", "2",
                         "--size", "48", "--frame", "5", "--no-gif")
    assert rc == 0, err
    assert [read_meta(p)["frame"] for p in sorted((tmp_path / "std").glob("*.png"))] == [5, 5]


def test_render_cli_errors_are_one_line_and_write_nothing(tmp_path, layers, run_cli):
    from pxr import Usd, UsdSkel

    # a layer with a Skeleton but no animation
    still = tmp_path / "still.usda"
    stage = Usd.Stage.CreateNew(str(still))
    UsdSkel.Root.Define(stage, "/walker")
    skel = UsdSkel.Skeleton.Define(stage, "/walker/Skeleton")
    skel.GetJointsAttr().Set(["Hips", "Hips/Spine"])
    from pxr import Gf, Vt

    skel.GetRestTransformsAttr().Set(Vt.Matrix4dArray([Gf.Matrix4d(1), Gf.Matrix4d(1).SetTranslate((0, 0.2, 0))]))
    stage.GetRootLayer().Save()
    empty_set = tmp_path / "empty.usda"
    st = Usd.Stage.CreateNew(str(empty_set))
    p = UsdSkel.Root.Define(st, "/walker").GetPrim()
    p.GetVariantSets().AddVariantSet("impression")
    st.GetRootLayer().Save()
    root = _asset_root(tmp_path, {k: v[0] for k, v in layers.items()})
    cases = [
        ((still,), "no animation"),
        ((empty_set, "--variant", "impression=sad_p050"), "has no variants"),
        ((root, "--variant", "impression=cheerful_p050"), "no variant 'cheerful_p050'"),
        ((root, "--variant", "mood=sad_p100"), "no prim has a variant set 'mood'"),
        ((root, "--variant", "sad_p100"), "must be SET=NAME"),
        ((layers["standard"][0], "--frame", "999"), "outside the motion"),
        ((layers["standard"][0], "--size", "big"), "is not WxH"),
        ((tmp_path / "missing.usdc",), "no such file"),
    ]
    for k, (args, expect) in enumerate(cases):
        out = tmp_path / f"out{k}"
        rc, _, err = run_cli("render", *args, "-o", out, "--size", "32") if "--size" not in args else \
            run_cli("render", *args, "-o", out)
        assert rc == 2, (args, err)
        assert expect in err and err.count("\n") == 1 and "Traceback" not in err, err
        assert not out.exists() or not any(out.iterdir())


def test_unknown_variant_names_the_known_ones(tmp_path, layers):
    root = _asset_root(tmp_path, {k: v[0] for k, v in layers.items()})
    with pytest.raises(Exception, match=r"\(have: sad_p100, standard\)"):
        load_render_input(root, "impression=nope")


def test_no_gl_context_is_a_clear_error(tmp_path, layers, monkeypatch):
    # A machine whose EGL has no vendor library (no Mesa): one line, the fix, exit status 2, no frames.
    env = dict(os.environ, __EGL_VENDOR_LIBRARY_FILENAMES=str(tmp_path / "none.json"), PYOPENGL_PLATFORM="egl")
    proc = subprocess.run([sys.executable, "-m", "impress.cli", "render", str(layers["standard"][0]), "-o",
                           str(tmp_path / "out"), "--size", "32", "--turntable", "1"],
                          cwd=ROOT, env=env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert "no GL context" in proc.stderr and "libegl1 libegl-mesa0 libgl1-mesa-dri" in proc.stderr
    assert "PYOPENGL_PLATFORM=egl" in proc.stderr and "Traceback" not in proc.stderr
    assert not list((tmp_path / "out").glob("*.png"))
    # a platform other than EGL is refused up front, naming it
    monkeypatch.setenv("PYOPENGL_PLATFORM", "osmesa")
    with pytest.raises(gl.GLContextError, match="'osmesa'"):
        gl.offscreen_renderer(8, 8)


def test_renderer_is_llvmpipe_or_a_gpu():
    r = gl.offscreen_renderer(8, 8)
    try:
        info = gl.renderer_info(r)
    finally:
        r.delete()
    # Mesa's software rasteriser here ('llvmpipe (LLVM 15.0.6, 256 bits)'), a GPU's driver where there is
    # one; never a context that failed to say what it is. pyrender's shaders need OpenGL 3.3 core.
    import re

    assert re.search(r"llvmpipe|softpipe|NVIDIA|AMD|Radeon|Intel|Apple", f"{info['vendor']} {info['renderer']}"), info
    major, minor = map(int, re.match(r"(\d+)\.(\d+)", info["version"]).groups())
    assert (major, minor) >= (3, 3), info


def test_deleting_one_renderer_leaves_the_others_working(walk):
    # pyrender's EGL delete terminates the display every context shares; ours must not
    a = gl.offscreen_renderer(16, 16)
    with Turntable(walk[::20], size=16, steps=1) as tt:  # makes and deletes its own renderer
        tt.render(0)
    with Turntable(walk[::20], size=16, steps=1, renderer=a) as tt:
        color, _ = tt.render(0)
    assert color.shape == (16, 16, 3)
    a.delete()


def test_turntables_sharing_a_renderer_draw_what_they_would_alone(walk):
    # Two scenes in one renderer, alternating: pyrender drops and re-adds each scene's meshes from the
    # context, and the figure's all-frames instance buffer must come back each time.
    a, b = walk[:60], walk[60:120]
    with Turntable(a, size=48, steps=3) as ta, Turntable(b, size=48, steps=3) as tb:
        alone = [ta.render(k)[0] for k in range(3)]
        mixed = []
        for k in range(3):
            tb.render(k)
            mixed.append(ta.render(k)[0])
    for x, y in zip(alone, mixed, strict=True):
        assert (np.abs(x.astype(int) - y).max(axis=-1) > 2).mean() < 0.002


# ---- skinned meshes -----------------------------------------------------------------------------------
def _skinned_layer(path: Path, motion) -> Path:
    """A capture layer plus two meshes bound to its Skeleton: a tube along the left thigh, its points
    blended between hip and knee (vertex interpolation, two influences, the mesh's own skel:joints
    order), and a box on the head, rigid (constant interpolation)."""
    import trimesh
    from pxr import Gf, Usd, UsdGeom, UsdSkel, Vt

    write_capture_layer(motion, path, name="walker")
    stage = Usd.Stage.Open(str(path))
    skel = UsdSkel.Skeleton(stage.GetPrimAtPath("/walker/Skeleton"))
    joints = list(skel.GetJointsAttr().Get())
    bind = np.array(skel.GetBindTransformsAttr().Get())
    names = motion.skeleton.names
    hip, knee, head = (names.index(n) for n in ("UpperLeg_L", "LowerLeg_L", "Head"))
    a, b = bind[hip][3, :3], bind[knee][3, :3]
    tube = trimesh.creation.cylinder(radius=0.06, segment=[a, b], sections=10)
    box = trimesh.creation.box(extents=(0.2, 0.25, 0.22))
    box.apply_translation(bind[head][3, :3] + [0, 0.1, 0])

    def mesh(name, tm):
        m = UsdGeom.Mesh.Define(stage, f"/walker/{name}")
        m.GetPointsAttr().Set(Vt.Vec3fArray.FromNumpy(tm.vertices.astype(np.float32)))
        m.GetFaceVertexCountsAttr().Set([3] * len(tm.faces))
        m.GetFaceVertexIndicesAttr().Set(Vt.IntArray.FromNumpy(tm.faces.ravel().astype(np.int32)))
        api = UsdSkel.BindingAPI.Apply(m.GetPrim())
        api.CreateSkeletonRel().SetTargets([skel.GetPath()])
        api.CreateGeomBindTransformAttr().Set(Gf.Matrix4d(1))
        return api

    t = np.clip((tube.vertices - a) @ (b - a) / np.dot(b - a, b - a), 0, 1)
    api = mesh("Thigh", tube)
    api.CreateJointsAttr().Set([joints[knee], joints[hip]])
    api.CreateJointIndicesPrimvar(False, 2).Set(Vt.IntArray.FromNumpy(np.tile([1, 0], len(t)).astype(np.int32)))
    api.CreateJointWeightsPrimvar(False, 2).Set(Vt.FloatArray.FromNumpy(np.c_[1 - t, t].ravel().astype(np.float32)))
    api = mesh("Head", box)
    api.CreateJointIndicesPrimvar(True, 1).Set([head])
    api.CreateJointWeightsPrimvar(True, 1).Set([1.0])
    stage.GetRootLayer().Save()
    return path


def test_skinning_matches_usdskel_bake(tmp_path, walk):
    import shutil

    from impress.render.skin import read_skins, skinned_points
    from impress.usd.skel import read_capture_layer
    from pxr import Usd, UsdGeom, UsdSkel

    motion = walk[:40:4]
    layer = _skinned_layer(tmp_path / "skinned.usda", motion)
    shutil.copy(layer, tmp_path / "baked.usda")
    baked = Usd.Stage.Open(str(tmp_path / "baked.usda"))
    assert UsdSkel.BakeSkinning(UsdSkel.Root(baked.GetPrimAtPath("/walker")))
    stage = Usd.Stage.Open(str(layer))
    skins = {s.path: s for s in read_skins(stage)}
    assert set(skins) == {"/walker/Thigh", "/walker/Head"}
    m = read_capture_layer(stage)
    for path, skin in skins.items():
        ours = skinned_points(skin, m)
        mesh = UsdGeom.Mesh(baked.GetPrimAtPath(path))
        rest = np.array(mesh.GetPointsAttr().Get(0.0 if path.endswith("Thigh") else Usd.TimeCode.Default()))
        for f in range(m.num_frames):
            if path.endswith("Thigh"):  # deformed: UsdSkel bakes points
                theirs = np.array(mesh.GetPointsAttr().Get(float(f)))
            else:  # rigid: UsdSkel bakes a transform
                x = np.array(UsdGeom.Xformable(mesh).ComputeLocalToWorldTransform(float(f)))
                theirs = rest @ x[:3, :3] + x[3, :3]
            assert np.abs(ours[f] - theirs).max() < 1e-4, (path, f)
    # the head box rides with the head joint
    head = motion.skeleton.index("Head")
    offset = skinned_points(skins["/walker/Head"], m).mean(axis=1) - m.world_positions()[:, head]
    assert np.linalg.norm(offset, axis=-1).max() < 0.2 and np.ptp(m.world_positions()[:, head, 2]) > 0.3


def test_render_draws_the_skinned_meshes_instead_of_capsules(tmp_path, walk, run_cli):
    from impress.render.skin import read_skins
    from pxr import Usd

    layer = _skinned_layer(tmp_path / "skinned.usda", walk[:40:4])
    rc, _, err = run_cli("render", layer, "-o", tmp_path / "out", "--turntable", "2", "--size", "64", "--no-gif")
    assert rc == 0, err
    assert read_meta(tmp_path / "out" / "frame_0001.png")["skinned_meshes"] == ["/walker/Thigh", "/walker/Head"]
    skins = read_skins(Usd.Stage.Open(str(layer)))
    with Turntable(walk[:40:4], size=(96, 96), steps=2, skins=skins) as tt:
        assert [n.name for n in tt.scene.figure_nodes] == ["skin", "skin"]
        masks = [tt.figure_mask(k) for k in range(2)]
        colors = [tt.render(k)[0] for k in range(2)]
    assert all(0.002 < mk.mean() < 0.3 for mk in masks)
    assert np.abs(colors[0].astype(int) - colors[1]).mean() > 1.0

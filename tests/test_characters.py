"""`impress character import` on Khronos' CesiumMan, held to the glTF itself: the file is read here
independently (pygltflib for the JSON and buffers, one struct.unpack per element for the accessors, the
node hierarchy multiplied out by scipy), and the UsdSkel asset must pose and skin exactly as glTF
does. Also: the mannequin, the glTF reader's errors, .glb."""

from __future__ import annotations

import base64
import json
import shutil
import struct
from pathlib import Path

import numpy as np
import pytest
from impress import sample_data
from pxr import Gf, Usd, UsdGeom, UsdShade, UsdSkel, UsdValidation, Vt
from scipy.spatial.transform import Rotation

CESIUM = sample_data.character_file()
_FMT = {5126: "f", 5123: "H", 5121: "B", 5125: "I"}
_N = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}


class Reference:
    """CesiumMan read the plain way: pygltflib's document, each accessor element unpacked on its own."""

    def __init__(self, path: Path) -> None:
        import pygltflib

        self.g = pygltflib.GLTF2().load(str(path))
        self.data = self.g.get_data_from_buffer_uri(self.g.buffers[0].uri)
        self.parent = {c: i for i, n in enumerate(self.g.nodes) for c in (n.children or [])}

    def accessor(self, i: int) -> np.ndarray:
        a = self.g.accessors[i]
        view = self.g.bufferViews[a.bufferView]
        n, fmt = _N[a.type], "<" + _FMT[a.componentType] * _N[a.type]
        stride = view.byteStride or struct.calcsize(fmt)
        start = (view.byteOffset or 0) + (a.byteOffset or 0)
        return np.array([struct.unpack_from(fmt, self.data, start + k * stride) for k in range(a.count)],
                        dtype=np.float64).reshape(a.count, n)

    def local(self, i: int, pose: dict | None = None) -> np.ndarray:
        n = self.g.nodes[i]
        if n.matrix:
            return np.array(n.matrix).reshape(4, 4).T
        pose = pose or {}
        t = pose.get((i, "translation"), n.translation or [0, 0, 0])
        r = pose.get((i, "rotation"), n.rotation or [0, 0, 0, 1])
        s = pose.get((i, "scale"), n.scale or [1, 1, 1])
        m = np.eye(4)
        m[:3, :3] = Rotation.from_quat(r).as_matrix() @ np.diag(s)
        m[:3, 3] = t
        return m

    def world(self, i: int, pose: dict | None = None) -> np.ndarray:
        m = self.local(i, pose)
        while i in self.parent:
            i = self.parent[i]
            m = self.local(i, pose) @ m
        return m

    def skinned(self, pose: dict | None = None) -> np.ndarray:
        """glTF's skinning: sum_i w_i (world of joint i) @ IBM_i @ p, weights normalised."""
        skin = self.g.skins[0]
        prim = self.g.meshes[0].primitives[0]
        ibm = self.accessor(skin.inverseBindMatrices).reshape(-1, 4, 4).transpose(0, 2, 1)
        p = self.accessor(prim.attributes.POSITION)
        j = self.accessor(prim.attributes.JOINTS_0).astype(int)
        w = self.accessor(prim.attributes.WEIGHTS_0)
        w /= w.sum(axis=1, keepdims=True)
        m = np.stack([self.world(n, pose) @ ibm[k] for k, n in enumerate(skin.joints)])
        return np.einsum("pk,pkab,pb->pa", w, m[j], np.c_[p, np.ones(len(p))])[:, :3]

    def poses(self) -> list[dict]:
        """The walk at every key: {(node, path): value}."""
        anim = self.g.animations[0]
        tracks = {}
        for ch in anim.channels:
            s = anim.samplers[ch.sampler]
            tracks[(ch.target.node, ch.target.path)] = self.accessor(s.output)
        count = len(next(iter(tracks.values())))
        return [{k: v[f] for k, v in tracks.items()} for f in range(count)]


@pytest.fixture(scope="session")
def reference() -> Reference:
    return Reference(CESIUM)


@pytest.fixture(scope="session")
def cesium(tmp_path_factory) -> Path:
    """CesiumMan imported once for the session: the asset, its textures and its walk beside it."""
    from impress.cli import main

    out = tmp_path_factory.mktemp("cesium") / "CesiumMan.usda"
    assert main(["character", "import", str(CESIUM), "-o", str(out)]) == 0
    return out


def mesh_of(stage: Usd.Stage) -> UsdGeom.Mesh:
    meshes = [p for p in stage.Traverse() if p.IsA(UsdGeom.Mesh)]
    assert len(meshes) == 1
    return UsdGeom.Mesh(meshes[0])


def test_bind_pose_points_are_the_gltf_positions_under_its_node_transforms(cesium, reference):
    stage = Usd.Stage.Open(str(cesium))
    mesh = mesh_of(stage)
    skel = UsdSkel.Skeleton(stage.GetPrimAtPath("/CesiumMan/Skeleton"))
    node = next(i for i, n in enumerate(reference.g.nodes) if n.mesh is not None)
    m = reference.world(node)
    p = reference.accessor(reference.g.meshes[0].primitives[0].attributes.POSITION)
    expected = p @ m[:3, :3].T + m[:3, 3]
    # UsdSkel's own skinning with the Skeleton posed in its bind transforms
    cache = UsdSkel.Cache()
    root = UsdSkel.Root(stage.GetDefaultPrim())
    cache.Populate(root, Usd.PrimDefaultPredicate)
    query = cache.GetSkinningQuery(mesh.GetPrim())
    bind = skel.GetBindTransformsAttr().Get()
    points = mesh.GetPointsAttr().Get()
    xforms = Vt.Matrix4dArray([Gf.Matrix4d(1.0)] * len(bind))  # skinning transforms at bind: bind^-1 @ bind
    assert query.ComputeSkinnedPoints(xforms, points)  # poses `points` in place
    np.testing.assert_allclose(np.array(points), expected, atol=1e-5)
    # and the bind transforms are the joints' world transforms in the glTF's scene (Y up)
    for n in reference.g.skins[0].joints:
        name = reference.g.nodes[n].name
        j = list(skel.GetJointNamesAttr().Get()).index(name)
        np.testing.assert_allclose(np.array(bind[j]).T, reference.world(n), atol=1e-5)
    assert UsdGeom.GetStageUpAxis(stage) == "Y" and UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    extent = np.array(mesh.GetExtentAttr().Get())
    assert 1.4 < extent[1, 1] - extent[0, 1] < 1.6  # a 1.5 m figure standing up Y


def test_its_walk_skinned_by_usdskel_is_gltf_skinning_at_every_frame(cesium, reference, tmp_path):
    layers = sorted(cesium.parent.glob("CesiumMan.*.usdc"))
    assert len(layers) == 1
    for f in [cesium, *layers]:
        shutil.copy(f, tmp_path / f.name)
    shutil.copytree(cesium.parent / "textures", tmp_path / "textures")
    stage = Usd.Stage.Open(str(tmp_path / layers[0].name))
    poses = reference.poses()
    assert stage.GetEndTimeCode() == len(poses) - 1 and stage.GetTimeCodesPerSecond() == 24
    assert UsdSkel.BakeSkinning(stage.Traverse(), Gf.Interval(0, len(poses) - 1))
    mesh = mesh_of(stage)
    for f, pose in enumerate(poses):
        baked = np.array(mesh.GetPointsAttr().Get(float(f)))
        np.testing.assert_allclose(baked, reference.skinned(pose), atol=1e-4, err_msg=f"frame {f}")


def test_the_asset_is_valid_usd_with_materials_textures_and_original_names(cesium):
    validators = UsdValidation.ValidationRegistry().GetOrLoadAllValidators()
    for layer in [cesium, *cesium.parent.glob("CesiumMan.*.usdc")]:
        stage = Usd.Stage.Open(str(layer))
        errors = [e.GetMessage() for e in UsdValidation.ValidationContext(validators).Validate(stage)
                  if e.GetType() == UsdValidation.ValidationErrorType.Error]
        assert not errors, (layer, errors)
    stage = Usd.Stage.Open(str(cesium))
    root = stage.GetDefaultPrim()
    assert root.IsA(UsdSkel.Root) and Usd.ModelAPI(root).GetKind() == "component"
    skel = UsdSkel.Skeleton(stage.GetPrimAtPath("/CesiumMan/Skeleton"))
    assert len(skel.GetJointsAttr().Get()) == 19
    assert "Skeleton_arm_joint_L__4_" in skel.GetJointNamesAttr().Get()
    mesh = mesh_of(stage)
    assert UsdSkel.BindingAPI(mesh.GetPrim()).GetSkeletonRel().GetTargets() == [skel.GetPath()]
    st = UsdGeom.PrimvarsAPI(mesh).GetPrimvar("st")
    assert st.GetInterpolation() == "vertex" and len(st.Get()) == len(mesh.GetPointsAttr().Get())
    assert len(mesh.GetNormalsAttr().Get()) == len(mesh.GetPointsAttr().Get())
    material, _ = UsdShade.MaterialBindingAPI(mesh.GetPrim()).ComputeBoundMaterial()
    surface = material.ComputeSurfaceSource()[0]
    assert surface.GetIdAttr().Get() == "UsdPreviewSurface"
    texture = surface.GetInput("diffuseColor").GetConnectedSources()[0][0].source
    file = UsdShade.Shader(texture.GetPrim()).GetInput("file").Get()
    copied = Path(file.resolvedPath)
    assert copied.is_file() and copied.parent == cesium.parent / "textures"
    assert copied.read_bytes()[:3] == b"\xff\xd8\xff"  # the JPEG, copied beside the asset


def test_its_walk_reads_back_as_a_motion_of_the_characters_skeleton(cesium):
    from impress.usd.load import load_motion

    layer = next(cesium.parent.glob("CesiumMan.*.usdc"))
    motion = load_motion(layer)
    assert motion.num_frames == 46 and motion.fps == 24 and motion.skeleton.num_joints == 19
    pos = motion.world_positions()
    assert pos[:, :, 1].max() < 1.6 and pos[:, :, 1].min() > -0.05  # standing, Y up, on the floor


def test_a_glb_imports_like_the_gltf(cesium, tmp_path, run_cli):
    """The same character packed as a binary .glb (JSON chunk + BIN chunk, buffer views instead of URIs)."""
    doc = json.loads(CESIUM.read_text())
    ref = Reference(CESIUM)
    image = base64.b64decode(doc["images"][0]["uri"].partition(",")[2])
    blob = bytearray(ref.data)
    blob += b"\0" * (-len(blob) % 4)
    doc["bufferViews"].append({"buffer": 0, "byteOffset": len(blob), "byteLength": len(image)})
    doc["images"][0] = {"bufferView": len(doc["bufferViews"]) - 1, "mimeType": "image/jpeg"}
    blob += image + b"\0" * (-len(image) % 4)
    doc["buffers"] = [{"byteLength": len(blob)}]
    js = json.dumps(doc).encode()
    js += b" " * (-len(js) % 4)
    glb = tmp_path / "cesium.glb"
    glb.write_bytes(struct.pack("<4sII", b"glTF", 2, 12 + 8 + len(js) + 8 + len(blob))
                    + struct.pack("<II", len(js), 0x4E4F534A) + js + struct.pack("<II", len(blob), 0x004E4942) + blob)
    rc, out, err = run_cli("character", "import", glb, "-o", tmp_path / "from_glb.usdc")
    assert rc == 0, err
    stage_a, stage_b = Usd.Stage.Open(str(cesium)), Usd.Stage.Open(str(tmp_path / "from_glb.usdc"))
    a, b = mesh_of(stage_a).GetPointsAttr().Get(), mesh_of(stage_b).GetPointsAttr().Get()
    np.testing.assert_array_equal(np.array(a), np.array(b))
    assert (tmp_path / "textures" / "from_glb_image_0.jpg").read_bytes() == image


def _broken(tmp_path: Path, edit) -> Path:
    doc = json.loads(CESIUM.read_text())
    edit(doc)
    path = tmp_path / "broken.gltf"
    path.write_text(json.dumps(doc))
    return path


@pytest.mark.parametrize("case, expect", [
    ("not_gltf", "not a glTF file"),
    ("no_skin", "no skin"),
    ("accessor_past_its_view", "accessors[3]"),
    ("missing_buffer_file", "buffers[0].uri"),
    ("joint_out_of_range", "skins[0].joints[2]"),
    ("gltf_1", "asset.version"),
])
def test_bad_files_are_one_line_naming_the_file_and_place(tmp_path, run_cli, case, expect):
    if case == "not_gltf":
        src = tmp_path / "walk.gltf"
        shutil.copy(sample_data.bvh_file("cmu/131_01.bvh"), src)
    else:
        def edit(doc):
            if case == "no_skin":
                del doc["skins"]
                for n in doc["nodes"]:
                    n.pop("skin", None)
            elif case == "accessor_past_its_view":
                doc["accessors"][3]["count"] *= 2
            elif case == "missing_buffer_file":
                doc["buffers"][0]["uri"] = "gone.bin"
            elif case == "joint_out_of_range":
                doc["skins"][0]["joints"][2] = 99
            elif case == "gltf_1":
                doc["asset"]["version"] = "1.0"
        src = _broken(tmp_path, edit)
    out = tmp_path / "out" / "char.usda"
    rc, stdout, err = run_cli("character", "import", src, "-o", out)
    assert rc == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and str(src) in lines[0] and expect in lines[0], err
    assert "Traceback" not in err
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").rglob("*"))


def test_the_reader_decodes_every_accessor_as_the_plain_reader_does(reference):
    from impress.formats.gltf import read_gltf

    doc = read_gltf(CESIUM)
    for i in range(len(reference.g.accessors)):
        np.testing.assert_array_equal(doc.accessor(i).astype(np.float64), reference.accessor(i), err_msg=str(i))


def test_a_mannequin_dresses_every_bone_with_smooth_weights(tmp_path, run_cli):
    from impress.usd.load import load_motion

    bvh = sample_data.bvh_file("bandai/dataset-1_walk_normal_001.bvh")
    rc, out, err = run_cli("character", "mannequin", bvh, "-o", tmp_path / "bandai.usda")
    assert rc == 0, err
    stage = Usd.Stage.Open(str(tmp_path / "bandai.usda"))
    mesh = mesh_of(stage)
    query = UsdSkel.BindingAPI(mesh.GetPrim())
    k = query.GetJointIndicesPrimvar().GetElementSize()
    idx = np.array(query.GetJointIndicesPrimvar().Get()).reshape(-1, k)
    w = np.array(query.GetJointWeightsPrimvar().Get()).reshape(-1, k)
    np.testing.assert_allclose(w.sum(axis=1), 1.0, atol=1e-6)
    pts = np.array(mesh.GetPointsAttr().Get())
    motion = load_motion(bvh)
    names = motion.skeleton.names
    # every joint that drives a bone (all but the fixed joint_Root) moves some of the body
    assert set(np.unique(idx[w > 0.01])) == set(range(len(names))) - {names.index("joint_Root")}
    # weights are smooth: at an elbow points are shared between upper arm and forearm
    upper, lower = names.index("UpperArm_L"), names.index("LowerArm_L")
    shared = ((idx == upper) & (w > 0.2)).any(axis=1) & ((idx == lower) & (w > 0.2)).any(axis=1)
    assert shared.sum() >= 16
    # the body is around the skeleton: every bone's midpoint is inside the mesh's bounds, and near points
    rest = motion.skeleton.rest_world_positions()
    for c, p in enumerate(motion.skeleton.parents):
        if p > 0:
            mid = 0.5 * (rest[c] + rest[p])
            assert np.linalg.norm(pts - mid, axis=1).min() < 0.12
    # the motion's layer beside it plays the mannequin, and skins it without NaNs
    layer = tmp_path / "bandai.dataset-1_walk_normal_001.usdc"
    anim = Usd.Stage.Open(str(layer))
    assert UsdSkel.BakeSkinning(anim.Traverse(), Gf.Interval(0, 10))
    baked = np.array(mesh_of(anim).GetPointsAttr().Get(10.0))
    assert np.isfinite(baked).all() and np.abs(baked - pts).max() > 0.05

"""Skinned meshes: where a layer binds UsdGeom.Mesh prims to its Skeleton, the turntable draws them,
deformed by the motion, instead of the capsule figure.

`read_skins(stage)` reads every mesh the SkelRoot's skinning bindings target (points, triangulated
faces, joint influences mapped to the Skeleton's joint order, geomBindTransform, the Skeleton's bind
transforms) through UsdSkel's own queries; `skinned_points(skin, motion)` is linear blend skinning
(UsdSkel's "classicLinear") of all frames at once: one einsum, no loop over frames or vertices.
Lengths are metres (the stage's metersPerUnit applied), like the Motion's. Transforms above the
SkelRoot are not applied (capture layers author none).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from impress.errors import InputError
from impress.motion import Motion


@dataclass(frozen=True)
class Skin:
    """One skinned mesh. points [P,3] in skeleton space at bind time (geomBindTransform applied);
    faces [T,3]; joints [P,K] skeleton joint indices and weights [P,K] (normalised per point);
    inv_bind [J,4,4] inverses of the Skeleton's world bind transforms (column-vector convention).
    Its look, from the bound UsdPreviewSurface: uvs [P,2] (primvars:st, USD's origin bottom left) or
    None, color (linear RGBA: the diffuse colour, or the texture's scale), texture (the resolved path of
    the diffuse colour's UsdUVTexture) or None, metallic, roughness."""

    path: str
    points: np.ndarray
    faces: np.ndarray
    joints: np.ndarray
    weights: np.ndarray
    inv_bind: np.ndarray
    uvs: np.ndarray | None = None
    color: tuple[float, float, float, float] | None = None
    texture: str | None = None
    metallic: float = 0.0
    roughness: float = 0.55


def _col(m) -> np.ndarray:
    """USD (row-vector) matrices -> column-vector convention numpy [...,4,4]."""
    return np.swapaxes(np.array(m, dtype=np.float64), -1, -2).copy()


def triangulate(counts: np.ndarray, indices: np.ndarray) -> np.ndarray:
    """Polygons (faceVertexCounts, faceVertexIndices) -> [T,3] triangles by fans, vectorised."""
    counts = np.asarray(counts, dtype=np.int64)
    indices = np.asarray(indices, dtype=np.int64)
    if counts.sum() != len(indices) or (counts < 3).any():
        raise ValueError("faceVertexCounts do not match faceVertexIndices")
    start = np.concatenate([[0], np.cumsum(counts)[:-1]])
    tris_per = counts - 2
    face = np.repeat(np.arange(len(counts)), tris_per)
    k = np.arange(tris_per.sum()) - np.repeat(np.cumsum(tris_per) - tris_per, tris_per)
    s = start[face]
    return np.stack([indices[s], indices[s + k + 1], indices[s + k + 2]], axis=-1)


def read_skins(stage, root_path: str | None = None) -> list[Skin]:
    """The skinned meshes under the SkelRoot at root_path (default: the default prim), [] when none."""
    from pxr import Usd, UsdGeom, UsdSkel

    prim = stage.GetPrimAtPath(root_path) if root_path else stage.GetDefaultPrim()
    if not prim:
        return []
    root = UsdSkel.Root.Find(prim) if not prim.IsA(UsdSkel.Root) else UsdSkel.Root(prim)
    if not root:
        return []
    ident = stage.GetRootLayer().identifier
    mpu = UsdGeom.GetStageMetersPerUnit(stage)
    cache = UsdSkel.Cache()
    cache.Populate(root, Usd.PrimDefaultPredicate)
    skins = []
    for binding in cache.ComputeSkelBindings(root, Usd.PrimDefaultPredicate):
        skel = binding.GetSkeleton()
        joints = [str(j) for j in skel.GetJointsAttr().Get() or []]
        bind = skel.GetBindTransformsAttr().Get()
        if bind is None or len(bind) != len(joints):
            raise InputError(f"Skeleton {skel.GetPath()} has skinned meshes but no bind transforms", ident)
        bind = _col(bind)
        bind[:, :3, 3] *= mpu
        inv_bind = np.linalg.inv(bind)
        for query in binding.GetSkinningTargets():
            mesh_prim = query.GetPrim()
            if not mesh_prim.IsA(UsdGeom.Mesh) or not query.HasJointInfluences():
                continue
            mesh = UsdGeom.Mesh(mesh_prim)
            where = f"{mesh_prim.GetPath()}"
            points = np.asarray(mesh.GetPointsAttr().Get(), dtype=np.float64).reshape(-1, 3)
            try:
                faces = triangulate(mesh.GetFaceVertexCountsAttr().Get(), mesh.GetFaceVertexIndicesAttr().Get())
            except (TypeError, ValueError) as exc:
                raise InputError(f"mesh {where}: {exc}", ident) from None
            idx, w = query.ComputeJointInfluences()
            k = query.GetNumInfluencesPerComponent()
            idx = np.asarray(idx, dtype=np.int64).reshape(-1, k)
            w = np.asarray(w, dtype=np.float64).reshape(-1, k)
            if str(query.GetInterpolation()) == "constant":
                idx, w = np.repeat(idx, len(points), axis=0), np.repeat(w, len(points), axis=0)
            if len(idx) != len(points):
                raise InputError(f"mesh {where}: {len(idx)} joint influences for {len(points)} points", ident)
            order = query.GetJointOrder()
            if order:  # indices into the mesh's own skel:joints: map them to the Skeleton's order
                lookup = {j: i for i, j in enumerate(joints)}
                missing = [str(j) for j in order if str(j) not in lookup]
                if missing:
                    raise InputError(f"mesh {where}: skel:joints {missing[0]!r} is not a joint of {skel.GetPath()}",
                                     ident)
                idx = np.array([lookup[str(j)] for j in order], dtype=np.int64)[idx]
            if (idx < 0).any() or (idx >= len(joints)).any():
                raise InputError(f"mesh {where}: joint indices outside the skeleton's {len(joints)} joints", ident)
            total = w.sum(axis=1, keepdims=True)
            w = np.where(total > 0, w / np.where(total > 0, total, 1.0), 0.0)
            geom = _col(query.GetGeomBindTransform())
            pts = points @ geom[:3, :3].T + geom[:3, 3]
            look = _look(mesh, len(points), faces)
            if look.pop("face_varying", False):  # per face-vertex UVs: one point per face corner
                corners = faces.reshape(-1)
                pts, idx, w = pts[corners], idx[corners], w[corners]
                faces = np.arange(len(corners)).reshape(-1, 3)
            skins.append(Skin(where, pts * mpu, faces, idx, w, inv_bind, **look))
    return skins


def _look(mesh, num_points: int, faces: np.ndarray) -> dict:
    """uvs, color, texture, metallic, roughness of a Mesh from primvars:st and its bound UsdPreviewSurface."""
    from pxr import UsdGeom, UsdShade

    out: dict = {}
    st = UsdGeom.PrimvarsAPI(mesh).GetPrimvar("st")
    if st and st.HasValue():
        values = np.asarray(st.ComputeFlattened(), dtype=np.float64).reshape(-1, 2)
        interp = st.GetInterpolation()
        if interp == UsdGeom.Tokens.vertex and len(values) == num_points:
            out["uvs"] = values
        elif interp == UsdGeom.Tokens.faceVarying and len(values) == faces.size:
            out["uvs"], out["face_varying"] = values, True
    material, _ = UsdShade.MaterialBindingAPI(mesh.GetPrim()).ComputeBoundMaterial()
    if not material:
        return out
    surface = material.ComputeSurfaceSource()[0]
    if not surface or surface.GetIdAttr().Get() != "UsdPreviewSurface":
        return out
    for key in ("metallic", "roughness"):
        value = surface.GetInput(key)
        if value and value.Get() is not None:
            out[key] = float(value.Get())
    diffuse = surface.GetInput("diffuseColor")
    opacity = surface.GetInput("opacity")
    alpha = float(opacity.Get()) if opacity and opacity.Get() is not None else 1.0
    if not diffuse:
        return out
    if diffuse.HasConnectedSource():
        source = diffuse.GetConnectedSources()[0][0].source
        tex = UsdShade.Shader(source.GetPrim())
        if tex.GetIdAttr().Get() == "UsdUVTexture" and "uvs" in out:
            file = tex.GetInput("file")
            asset = file.Get() if file else None
            path = getattr(asset, "resolvedPath", "") if asset is not None else ""
            if path:
                out["texture"] = path
                scale = tex.GetInput("scale")
                out["color"] = tuple(float(c) for c in scale.Get()) if scale and scale.Get() is not None else (
                    1.0, 1.0, 1.0, alpha)
    elif diffuse.Get() is not None:
        out["color"] = (*(float(c) for c in diffuse.Get()), alpha)
    return out


def skinned_points(skin: Skin, motion: Motion) -> np.ndarray:
    """[F,P,3] the mesh's points in every frame of `motion` (linear blend skinning, metres)."""
    rot, pos = motion.world_transforms()
    f, j = pos.shape[:2]
    if skin.inv_bind.shape[0] != j:
        raise ValueError(f"skin of {skin.inv_bind.shape[0]} joints for a motion of {j}")
    world = np.zeros((f, j, 4, 4))
    world[..., :3, :3], world[..., :3, 3], world[..., 3, 3] = rot, pos, 1.0
    m = (world @ skin.inv_bind)[..., :3, :]  # [F,J,3,4] skinning transforms
    p, k = skin.joints.shape
    hom = np.c_[skin.points, np.ones(p)]  # [P,4]
    out = np.empty((f, p, 3))
    step = max(1, int(5e5 // max(p * k, 1)))  # frames per chunk: ~0.5M gathered 3x4 matrices (48 MB)
    for a in range(0, f, step):  # chunks of frames, each fully vectorised
        g = m[a:a + step][:, skin.joints]  # [c,P,K,3,4]
        out[a:a + step] = np.einsum("pk,cpkab,pb->cpa", skin.weights, g, hom, optimize=True)
    return out


def vertex_normals(points: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """[F,P,3] area-weighted vertex normals of [F,P,3] points over [T,3] faces, all frames at once."""
    from scipy.sparse import csr_matrix

    a, b, c = (points[:, faces[:, i]] for i in range(3))
    fn = np.cross(b - a, c - a)  # [F,T,3], length = twice the area
    t = len(faces)
    inc = csr_matrix((np.ones(3 * t), (faces.ravel(), np.repeat(np.arange(t), 3))), shape=(points.shape[1], t))
    n = (inc @ fn.transpose(1, 0, 2).reshape(t, -1)).reshape(points.shape[1], points.shape[0], 3)
    n = n.transpose(1, 0, 2)
    return n / np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-12)


_TEXTURES: dict[tuple[str, int, int], np.ndarray] = {}  # (path, size, mtime) -> RGB8: a library renders one texture


def _texture_pixels(path: str) -> np.ndarray:
    """[H,W,3] uint8 pixels of a texture file, decoded once per process while the file is unchanged."""
    import os

    st = os.stat(path)
    key = (path, st.st_size, st.st_mtime_ns)
    if key not in _TEXTURES:
        from impress.render.images import read_image

        pixels, _ = read_image(path)
        rgb = pixels[..., :3] if pixels.shape[-1] >= 3 else np.repeat(pixels[..., :1], 3, axis=-1)
        if len(_TEXTURES) > 8:
            _TEXTURES.clear()
        _TEXTURES[key] = np.clip(rgb * 255.0 + 0.5, 0, 255).astype(np.uint8)
    return _TEXTURES[key]


def skin_material(skin: Skin, fallback_rgb: tuple[float, float, float], roughness: float = 0.55):
    """The pyrender material of a skin: its texture times its colour, else its colour, else `fallback_rgb`
    (the capsule figure's). pyrender uploads an image bottom row first, so USD's st (t = 0 at the
    image's bottom) reads it as it is."""
    import pyrender

    color = skin.color or (*fallback_rgb, 1.0)
    texture = None
    if skin.texture is not None and skin.uvs is not None:
        texture = pyrender.Texture(source=_texture_pixels(skin.texture), source_channels="RGB")
    return pyrender.MetallicRoughnessMaterial(
        baseColorFactor=color, baseColorTexture=texture, metallicFactor=skin.metallic if skin.color else 0.0,
        roughnessFactor=skin.roughness if skin.color else roughness,
        alphaMode="BLEND" if color[3] < 1.0 else "OPAQUE")


class SkinFrames:
    """A skinned mesh as a pyrender Mesh whose vertices follow the motion: every frame's points and
    normals are computed up front; showing frame f rewrites the primitive's vertex buffer (positions
    and normals, interleaved as pyrender 0.1.45 lays them out) in place. Needs the context current."""

    def __init__(self, skin: Skin, motion: Motion, material) -> None:
        import pyrender

        self.skin = skin
        self.points = skinned_points(skin, motion)  # [F,P,3]
        normals = vertex_normals(self.points, skin.faces)
        parts = [self.points, normals]
        if skin.uvs is not None and getattr(material, "baseColorTexture", None) is not None:
            parts.append(np.broadcast_to(skin.uvs, self.points.shape[:2] + (2,)))
        self.interleaved = np.ascontiguousarray(np.concatenate(parts, axis=-1), dtype=np.float32)
        uv = self.interleaved[0, :, 6:8] if len(parts) == 3 else None
        prim = pyrender.Primitive(positions=self.interleaved[0, :, :3], normals=self.interleaved[0, :, 3:6],
                                  texcoord_0=uv, indices=skin.faces, material=material)
        self.primitive = prim
        self.mesh = pyrender.Mesh([prim], name=skin.path)

    def show(self, frame: int) -> None:
        from OpenGL import GL

        p = self.primitive
        data = self.interleaved[int(frame)]
        p.positions = data[:, :3]  # bounds, for pyrender's own bookkeeping
        if not p._in_context():
            p.normals = data[:, 3:6]
            return
        GL.glBindBuffer(GL.GL_ARRAY_BUFFER, p._buffers[0])
        GL.glBufferSubData(GL.GL_ARRAY_BUFFER, 0, data.nbytes, data)
        GL.glBindBuffer(GL.GL_ARRAY_BUFFER, 0)

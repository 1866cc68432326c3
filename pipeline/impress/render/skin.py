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
    inv_bind [J,4,4] inverses of the Skeleton's world bind transforms (column-vector convention)."""

    path: str
    points: np.ndarray
    faces: np.ndarray
    joints: np.ndarray
    weights: np.ndarray
    inv_bind: np.ndarray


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
            skins.append(Skin(where, pts * mpu, faces, idx, w, inv_bind))
    return skins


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


class SkinFrames:
    """A skinned mesh as a pyrender Mesh whose vertices follow the motion: every frame's points and
    normals are computed up front; showing frame f rewrites the primitive's vertex buffer (positions
    and normals, interleaved as pyrender 0.1.45 lays them out) in place. Needs the context current."""

    def __init__(self, skin: Skin, motion: Motion, material) -> None:
        import pyrender

        self.skin = skin
        self.points = skinned_points(skin, motion)  # [F,P,3]
        normals = vertex_normals(self.points, skin.faces)
        self.interleaved = np.ascontiguousarray(np.concatenate([self.points, normals], axis=-1), dtype=np.float32)
        prim = pyrender.Primitive(positions=self.interleaved[0, :, :3], normals=self.interleaved[0, :, 3:],
                                  indices=skin.faces, material=material)
        self.primitive = prim
        self.mesh = pyrender.Mesh([prim], name=skin.path)

    def show(self, frame: int) -> None:
        from OpenGL import GL

        p = self.primitive
        data = self.interleaved[int(frame)]
        p.positions = data[:, :3]  # bounds, for pyrender's own bookkeeping
        if not p._in_context():
            p.normals = data[:, 3:]
            return
        GL.glBindBuffer(GL.GL_ARRAY_BUFFER, p._buffers[0])
        GL.glBufferSubData(GL.GL_ARRAY_BUFFER, 0, data.nbytes, data)
        GL.glBindBuffer(GL.GL_ARRAY_BUFFER, 0)

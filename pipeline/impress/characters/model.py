"""A character in memory: a skeleton with its rest and bind poses, skinned meshes, materials and its own
animations, as numpy arrays. What `impress character import` reads from glTF and `impress character
mannequin` builds for any skeleton; impress.usd.character writes it as a UsdSkel asset.

Spaces: everything is in skeleton space, metres, Y up (the node transforms above the skeleton baked
in). Rest transforms are local (joint in its parent's frame), bind transforms world (skeleton space),
matrices in the column-vector convention (p' = M @ p).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from impress.motion import Motion, Skeleton


@dataclass(frozen=True)
class Texture:
    """An encoded image (JPEG/PNG bytes) for the asset to copy beside itself; wrap modes as UsdUVTexture
    spells them ('repeat', 'mirror', 'clamp')."""

    data: bytes
    suffix: str
    name: str
    wrap_s: str = "repeat"
    wrap_t: str = "repeat"


@dataclass(frozen=True)
class Material:
    """A metallic-roughness material: base colour factor (linear RGBA) times the base colour texture."""

    name: str
    base_color: tuple[float, float, float, float] = (0.8, 0.8, 0.8, 1.0)
    metallic: float = 0.0
    roughness: float = 0.6
    texture: Texture | None = None
    double_sided: bool = False


@dataclass(frozen=True)
class CharacterMesh:
    """A triangle mesh bound to the skeleton. points/normals [P,3] in skeleton space at bind time; uvs
    [P,2] in USD's convention (origin bottom left) or None; faces [T,3]; joints/weights [P,K] (joint
    indices into the skeleton, weights summing to 1 per point); material: index or None."""

    name: str
    points: np.ndarray
    normals: np.ndarray
    faces: np.ndarray
    joints: np.ndarray
    weights: np.ndarray
    uvs: np.ndarray | None = None
    material: int | None = None


@dataclass(frozen=True)
class Character:
    """A skinned character. skeleton: joint names (as the source spells them), parents first, with the
    rest translations as offsets; rest_rotations [J,4] local rest rotations (x, y, z, w); bind [J,4,4]
    world joint transforms at bind time; animations: the source's own motions, on this skeleton."""

    name: str
    skeleton: Skeleton
    rest_rotations: np.ndarray
    bind: np.ndarray
    meshes: list[CharacterMesh] = field(default_factory=list)
    materials: list[Material] = field(default_factory=list)
    animations: list[tuple[str, Motion]] = field(default_factory=list)
    metadata: dict = field(default_factory=dict)

    def rest_motion(self, fps: float = 30.0) -> Motion:
        """The rest pose as a one-frame Motion (what retargeting aims the target's bones from)."""
        return rest_pose(self.skeleton, self.rest_rotations, fps)


def rest_pose(skeleton: Skeleton, rest_rotations: np.ndarray | None = None, fps: float = 30.0,
              metadata: dict | None = None) -> Motion:
    """A one-frame Motion of `skeleton` at its rest offsets with `rest_rotations` [J,4] (identity when
    None: a BVH's zero pose)."""
    j = skeleton.num_joints
    q = np.tile([0.0, 0.0, 0.0, 1.0], (1, j, 1)) if rest_rotations is None else np.asarray(
        rest_rotations, dtype=np.float64).reshape(1, j, 4)
    return Motion(skeleton, fps, skeleton.offsets[None].copy(), q, metadata=dict(metadata or {}))


def file_part(name: str) -> str:
    """A name as a safe piece of a file name ('Walk Cycle/01' -> 'Walk_Cycle_01', '131_01' as it is)."""
    import re

    return re.sub(r"[^A-Za-z0-9._-]+", "_", name).strip("._") or "unnamed"


def vertex_normals(points: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """[P,3] area-weighted unit vertex normals of a triangle mesh (for meshes that bring none)."""
    a, b, c = (points[faces[:, i]] for i in range(3))
    fn = np.cross(b - a, c - a)
    n = np.zeros_like(points)
    for i in range(3):
        np.add.at(n, faces[:, i], fn)
    length = np.linalg.norm(n, axis=1, keepdims=True)
    return np.where(length > 1e-20, n / np.maximum(length, 1e-20), [0.0, 1.0, 0.0])

"""Skeleton and Motion: the one in-memory model every stage of the pipeline speaks.

A Motion of F frames and J joints is a handful of numpy arrays: local joint translations [F,J,3] in
metres and local joint rotations as unit quaternions [F,J,4] in scipy's (x, y, z, w) order, over a
Skeleton that holds the topology and rest pose. Joint order is parents-first (BVH declaration order).
The rotation maths (products, slerp, Euler angles, matrices) is impress.rotations'.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

import numpy as np

from impress.rotations import matrix_from_quat, qslerp

if TYPE_CHECKING:
    from scipy.spatial.transform import Rotation

def fps_problem(fps: float) -> str | None:
    """Why `fps` cannot be a motion's frame rate (not finite, or outside FPS_RANGE), or None."""
    if not np.isfinite(fps) or not FPS_RANGE[0] <= fps <= FPS_RANGE[1]:
        return f"a frame rate of {fps:g} fps is outside {FPS_RANGE[0]:g} .. {FPS_RANGE[1]:g}"
    return None


# The most frames a motion may have (2.3 hours at 120 fps; 10^6 frames of a 22-joint skeleton are 1.2 GB
# of float64 arrays): a file or an option asking for more is refused, not attempted.
MAX_FRAMES = 1_000_000
# The frame rates a motion may have (a BVH frame time of 1 us .. 1000 s; a USD timeCodesPerSecond).
FPS_RANGE = (1e-3, 1e6)
# The largest joint translation a motion may hold, metres: a performance happens in a room, and a float32
# USD layer holds positions beyond this with less than centimetre precision.
MAX_TRANSLATION_M = 1e5

# Channel names as BVH spells them; Skeleton.channels uses the same vocabulary for every source.
POSITION_CHANNELS = ("Xposition", "Yposition", "Zposition")
ROTATION_CHANNELS = ("Xrotation", "Yrotation", "Zrotation")


@dataclass(frozen=True, eq=False)
class Skeleton:
    """Joint topology and rest pose.

    names: joint names as the source spells them (may hold ':' and other non-identifier characters).
    parents: [J] parent index per joint, -1 for a root; parents come before children.
    offsets: [J,3] rest translation of each joint in its parent's frame, metres.
    channels: per joint, the animated channels in source order (e.g. ('Zrotation', 'Xrotation',
        'Yrotation')); the rotation order of a joint is the order of its rotation channels.
    limits: [J,3,2] lower/upper bounds in radians of the rotation vector relative to the rest pose,
        per axis (x, y, z); NaN where a joint has no limit. None when the source has none.
    end_sites: joint index -> end-site offset (metres), kept so BVH round trips are lossless.
    """

    names: tuple[str, ...]
    parents: np.ndarray
    offsets: np.ndarray
    channels: tuple[tuple[str, ...], ...] = ()
    limits: np.ndarray | None = None
    end_sites: dict[int, np.ndarray] = field(default_factory=dict)

    def __post_init__(self) -> None:
        names = tuple(str(n) for n in self.names)
        parents = np.asarray(self.parents, dtype=np.int64).reshape(-1)
        offsets = np.asarray(self.offsets, dtype=np.float64).reshape(-1, 3)
        j = len(names)
        if parents.shape != (j,) or offsets.shape != (j, 3):
            raise ValueError(f"skeleton of {j} joints has {parents.shape[0]} parents and {offsets.shape[0]} offsets")
        if len(set(names)) != j:
            raise ValueError("joint names must be unique")
        for i, p in enumerate(parents):
            if not -1 <= p < i:
                raise ValueError(f"joint {names[i]!r}: parent index {p} must come before it")
        channels = tuple(tuple(c) for c in self.channels) or tuple(
            (POSITION_CHANNELS if p < 0 else ()) + ("Zrotation", "Xrotation", "Yrotation") for p in parents
        )
        if len(channels) != j:
            raise ValueError(f"skeleton of {j} joints has channels for {len(channels)}")
        limits = None if self.limits is None else np.asarray(self.limits, dtype=np.float64).reshape(j, 3, 2)
        object.__setattr__(self, "names", names)
        object.__setattr__(self, "parents", parents)
        object.__setattr__(self, "offsets", offsets)
        object.__setattr__(self, "channels", channels)
        object.__setattr__(self, "limits", limits)
        object.__setattr__(
            self, "end_sites", {int(k): np.asarray(v, dtype=np.float64).reshape(3) for k, v in self.end_sites.items()}
        )

    @property
    def num_joints(self) -> int:
        return len(self.names)

    def index(self, name: str) -> int:
        """Index of a joint by name; KeyError naming the joint when absent."""
        try:
            return self.names.index(name)
        except ValueError:
            raise KeyError(f"no joint named {name!r}") from None

    def rotation_order(self, j: int) -> str:
        """The joint's rotation channels as an intrinsic scipy order, e.g. 'ZXY' (uppercase = intrinsic)."""
        order = "".join(c[0] for c in self.channels[j] if c in ROTATION_CHANNELS)
        return order

    @property
    def dof(self) -> np.ndarray:
        """[J] rotational degrees of freedom per joint (number of rotation channels)."""
        return np.array([len(self.rotation_order(j)) for j in range(self.num_joints)], dtype=np.int64)

    @property
    def translated(self) -> np.ndarray:
        """[J] bool: joints whose translation is animated (have position channels)."""
        return np.array([any(c in POSITION_CHANNELS for c in ch) for ch in self.channels], dtype=bool)

    def same_topology(self, other: Skeleton) -> bool:
        """True when both skeletons have the same joints with the same parents."""
        return self.names == other.names and np.array_equal(self.parents, other.parents)

    def children(self, j: int) -> np.ndarray:
        return np.flatnonzero(self.parents == j)

    def rest_world_positions(self) -> np.ndarray:
        """[J,3] joint positions in the rest pose (identity rotations), metres."""
        out = np.zeros((self.num_joints, 3))
        for j, p in enumerate(self.parents):
            out[j] = self.offsets[j] + (out[p] if p >= 0 else 0.0)
        return out

    def scaled(self, factor: float) -> Skeleton:
        """A copy with every length multiplied by factor."""
        return replace(
            self, offsets=self.offsets * factor, end_sites={k: v * factor for k, v in self.end_sites.items()}
        )


@dataclass(frozen=True, eq=False)
class Motion:
    """Animation of a Skeleton at a fixed frame rate.

    translations: [F,J,3] local joint translations, metres (rest offsets where a joint is not animated).
    rotations: [F,J,4] local joint rotations as unit quaternions, scipy (x, y, z, w) order.
    metadata: free-form facts carried from the source (file, units, impression...), JSON-compatible.
    """

    skeleton: Skeleton
    fps: float
    translations: np.ndarray
    rotations: np.ndarray
    metadata: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        t = np.asarray(self.translations, dtype=np.float64)
        q = np.asarray(self.rotations, dtype=np.float64)
        j = self.skeleton.num_joints
        if t.ndim != 3 or t.shape[1:] != (j, 3):
            raise ValueError(f"translations must be [F,{j},3], got {t.shape}")
        if q.shape != (t.shape[0], j, 4):
            raise ValueError(f"rotations must be [{t.shape[0]},{j},4], got {q.shape}")
        if not np.isfinite(self.fps) or self.fps <= 0:
            raise ValueError(f"fps must be positive, got {self.fps}")
        object.__setattr__(self, "translations", t)
        object.__setattr__(self, "rotations", q)
        object.__setattr__(self, "fps", float(self.fps))

    # ---- construction -------------------------------------------------------------------------
    @classmethod
    def from_rotations(
        cls, skeleton: Skeleton, fps: float, root_translation: np.ndarray, rotations: Rotation | np.ndarray, **kw
    ) -> Motion:
        """A Motion whose only animated translation is the root's (joints at their rest offsets)."""
        root = np.asarray(root_translation, dtype=np.float64).reshape(-1, 3)
        f, j = root.shape[0], skeleton.num_joints
        if hasattr(rotations, "as_quat"):  # a scipy Rotation of F*J elements, frame-major
            rotations = rotations.as_quat().reshape(f, j, 4)
        trans = np.broadcast_to(skeleton.offsets, (f, j, 3)).copy()
        trans[:, 0] = root
        return cls(skeleton, fps, trans, rotations, **kw)

    # ---- basic facts ----------------------------------------------------------------------------
    @property
    def num_frames(self) -> int:
        return self.translations.shape[0]

    @property
    def duration(self) -> float:
        """Seconds from the first to the last frame."""
        return max(self.num_frames - 1, 0) / self.fps

    @property
    def root_translation(self) -> np.ndarray:
        """[F,3] the root joint's translation, metres."""
        return self.translations[:, 0]

    def rotation(self) -> Rotation:
        """All local rotations as one flat scipy Rotation of F*J elements (frame-major)."""
        from scipy.spatial.transform import Rotation

        return Rotation.from_quat(self.rotations.reshape(-1, 4))

    def with_arrays(self, translations: np.ndarray, rotations: np.ndarray, **kw) -> Motion:
        return replace(self, translations=translations, rotations=rotations, **kw)

    # ---- slicing and resampling -------------------------------------------------------------------
    def __getitem__(self, frames: slice) -> Motion:
        """Frame range: motion[10:50] (step allowed, fps divided accordingly)."""
        if not isinstance(frames, slice):
            raise TypeError("index a Motion with a slice of frames")
        step = frames.step or 1
        if step <= 0:
            raise ValueError("frame step must be positive")
        return replace(
            self, fps=self.fps / step, translations=self.translations[frames], rotations=self.rotations[frames]
        )

    def sample(self, times: np.ndarray) -> Motion:
        """Values at arbitrary times (seconds from frame 0): slerp for rotations, cubic for translations."""
        times = np.asarray(times, dtype=np.float64)
        f = self.num_frames
        src = np.arange(f) / self.fps
        times = np.clip(times, src[0], src[-1])
        if f == 1:
            idx = np.zeros(len(times), dtype=int)
            return replace(self, translations=self.translations[idx], rotations=self.rotations[idx])
        if f >= 4:
            from scipy.interpolate import CubicSpline  # here, not at import: it costs 0.7 s of a 1 s command

            trans = CubicSpline(src, self.translations, axis=0)(times)
        else:
            trans = _lerp(src, self.translations, times)
        quats = slerp_frames(self.rotations, times * self.fps)
        return replace(self, translations=trans, rotations=quats)

    def resample(self, fps: float) -> Motion:
        """The same motion at another frame rate, covering the same duration."""
        n = int(np.floor(self.duration * fps + 1e-9)) + 1
        out = self.sample(np.arange(n) / fps)
        return replace(out, fps=float(fps))

    # ---- kinematics ------------------------------------------------------------------------------
    def world_transforms(self) -> tuple[np.ndarray, np.ndarray]:
        """Forward kinematics: world rotation matrices [F,J,3,3] and world positions [F,J,3], metres."""
        f, j = self.num_frames, self.skeleton.num_joints
        local = matrix_from_quat(self.rotations)
        rot = np.empty_like(local)
        pos = np.empty((f, j, 3))
        for k, p in enumerate(self.skeleton.parents):
            if p < 0:
                rot[:, k] = local[:, k]
                pos[:, k] = self.translations[:, k]
            else:
                rot[:, k] = rot[:, p] @ local[:, k]
                pos[:, k] = pos[:, p] + np.einsum("fab,fb->fa", rot[:, p], self.translations[:, k])
        return rot, pos

    def world_positions(self, block: int = 4096) -> np.ndarray:
        """[F,J,3] joint positions in the world, metres: the forward kinematics of world_transforms a
        block of frames at a time, so a long take's [F,J,3,3] rotation matrices are never all in memory
        (the same values: every frame is computed on its own)."""
        if self.num_frames <= block:
            return self.world_transforms()[1]
        out = np.empty((self.num_frames, self.skeleton.num_joints, 3))
        for s in range(0, self.num_frames, block):
            out[s:s + block] = self[s:s + block].world_transforms()[1]
        return out


def _lerp(src: np.ndarray, values: np.ndarray, times: np.ndarray) -> np.ndarray:
    flat = values.reshape(len(src), -1)
    out = np.stack([np.interp(times, src, flat[:, i]) for i in range(flat.shape[1])], axis=-1)
    return out.reshape((len(times),) + values.shape[1:])


def slerp_frames(quats: np.ndarray, at: np.ndarray) -> np.ndarray:
    """[F,J,4] quaternions sampled at fractional frame indices `at` [N] by slerp -> [N,J,4]."""
    f = quats.shape[0]
    at = np.clip(np.asarray(at, dtype=np.float64), 0, f - 1)
    i0 = np.minimum(np.floor(at).astype(np.int64), max(f - 2, 0))
    i1 = np.minimum(i0 + 1, f - 1)
    return qslerp(quats[i0], quats[i1], (at - i0)[:, None])


def unique_names(names: Sequence[str]) -> list[str]:
    """The names with repeats made unique by a suffix ('Hips', 'Hips' -> 'Hips', 'Hips_1'): joint names
    from files that repeat them, prim names made valid."""
    out: list[str] = []
    used: set[str] = set()
    for n in names:
        cand, k = n, 1
        while cand in used:
            cand, k = f"{n}_{k}", k + 1
        used.add(cand)
        out.append(cand)
    return out


def skeleton_subset(skeleton: Skeleton, names: Sequence[str]) -> np.ndarray:
    """Indices of `names` in skeleton, KeyError naming the first one missing."""
    return np.array([skeleton.index(n) for n in names], dtype=np.int64)

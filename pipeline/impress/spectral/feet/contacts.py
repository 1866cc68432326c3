"""Foot contacts: when each heel and toe is planted on the floor, detected from its height above the
floor and its speed.

A contact joint (a foot's heel, i.e. its ankle joint, and its toe) is planted while it is low and slow:
a plant starts where the joint is within PLANT_HEIGHT_M of its ground height and slower than
PLANT_SPEED_MPS, and lasts while it stays within RELEASE_HEIGHT_M and under RELEASE_SPEED_MPS
(hysteresis: a plant does not flicker on and off around one threshold); gaps shorter than MIN_GAP_S are
closed and plants shorter than MIN_PLANT_S dropped. Everything is whole-array numpy: the hysteresis is
run labelling (a run of "loose" frames is a plant when it holds a "strict" one), not a per-frame loop.

The floor comes from the data: each contact joint's ground height is the height it rests at (the median
height of its slow frames near its lowest), and `Contacts.floor` is the lowest of them, the height of the
toe joints when they are down. (A skeleton's joints sit above the sole: Bandai's toe joints stand 4 cm
above y = 0 when planted, its ankles 11.7 cm; heights "above the floor" are measured from there.)
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from impress.motion import Motion
from impress.rotations import matrix_from_quat
from impress.spectral.feet.joints import Feet, find_feet

PLANT_HEIGHT_M = 0.02  # a plant starts within this of the joint's ground height ...
PLANT_SPEED_MPS = 0.25  # ... and slower than this
RELEASE_HEIGHT_M = 0.035  # it lasts while the joint stays within this ...
RELEASE_SPEED_MPS = 0.5  # ... and slower than this
MIN_PLANT_S = 0.1  # shorter plants are dropped
MIN_GAP_S = 0.07  # shorter gaps between two plants of a joint are closed
GROUND_BAND_M = 0.03  # the ground height is taken from the slow frames within this of the joint's lowest


@dataclass(frozen=True, eq=False)
class Contacts:
    """Plants of a motion's contact joints.

    joints: the contact joints' names (heel_L, toe_L, heel_R, toe_R: a foot's heel, then its toe);
    planted: [F,K] bool, True where the joint is down; ground: [K] the height (world y, metres) each joint
    has when planted; timing: how the plants were found ('detected' on the motion itself, 'blended' from
    the inputs' plant timing, 'standard' for a blend that takes the standard's)."""

    joints: tuple[str, ...]
    planted: np.ndarray
    ground: np.ndarray
    timing: str = "detected"

    @property
    def floor(self) -> float:
        """The floor: the lowest ground height (the toes' when a foot has one)."""
        return float(np.min(self.ground)) if len(self.ground) else float("nan")

    @property
    def num_frames(self) -> int:
        return int(self.planted.shape[0])

    def plants(self, k: int, cyclic: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """Plants of contact joint k as (starts, ends) frame arrays, ends exclusive (with `cyclic`, a plant
        running over the loop's seam is one plant whose end exceeds F)."""
        return runs(self.planted[:, k], cyclic=cyclic)


def runs(mask: np.ndarray, cyclic: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Runs of True in a bool array: (starts, ends), ends exclusive. With `cyclic`, a run touching both
    ends is one run from its start near the end to an end past len(mask)."""
    m = np.asarray(mask, dtype=bool)
    n = m.size
    d = np.diff(np.concatenate([[0], m.view(np.int8), [0]]))
    starts, ends = np.flatnonzero(d == 1), np.flatnonzero(d == -1)
    if cyclic and starts.size > 1 and starts[0] == 0 and ends[-1] == n:
        ends = np.concatenate([ends[1:-1], [ends[0] + n]])
        starts = starts[1:]
    return starts, ends


def fill_runs(n: int, starts: np.ndarray, ends: np.ndarray) -> np.ndarray:
    """The bool mask of length n with True on [starts, ends) (ends past n wrap round)."""
    s, e = np.asarray(starts, dtype=np.intp), np.asarray(ends, dtype=np.intp)
    over = e > n
    d = np.bincount(s, minlength=n + 1)[: n + 1] - np.bincount(np.minimum(e, n), minlength=n + 1)[: n + 1]
    if over.any():
        d[0] += int(over.sum())
        d -= np.bincount(e[over] - n, minlength=n + 1)[: n + 1]
    return np.cumsum(d[:n]) > 0


def chain_positions(motion: Motion, joints: tuple[int, ...] | list[int], leaf_rotations: bool = True
                    ) -> tuple[np.ndarray, np.ndarray, list[int]]:
    """Forward kinematics of `joints` and their ancestors only (the legs, not the whole body): world
    rotation matrices [F,n,3,3] and positions [F,n,3] of the chain joints, and the chain's joint indices
    (parents first). The joints of one depth (the left and right leg's) are done together, as one
    batched product each (a handful of numpy calls a depth: what a few hundred frames cost most).
    Without `leaf_rotations` the deepest joints' rotations are left unset (positions only need theirs
    parents')."""
    chain, levels = _levels_of(motion.skeleton, tuple(joints), leaf_rotations)
    local = matrix_from_quat(motion.rotations[:, chain])
    offs = motion.translations[:, chain, :, None]
    f, n = local.shape[:2]
    rot = np.empty((f, n, 3, 3))
    pos = np.empty((f, n, 3, 1))
    prev = None
    for idx, par, inner, follows in levels:
        if par is None:  # roots
            rot[:, idx] = local[:, idx]
            pos[:, idx] = offs[:, idx]
            prev = (idx, rot[:, idx], pos[:, idx])
            continue
        if follows and prev is not None:  # the depth above, in order: no gather
            rp, pp = prev[1], prev[2]
        else:
            rp, pp = rot[:, par], pos[:, par]
        r = rp @ local[:, idx] if inner else None  # a leaf's own rotation is needed for no position
        p = pp + rp @ offs[:, idx]
        if r is not None:
            rot[:, idx] = r
        pos[:, idx] = p
        prev = (idx, r, p)
    return rot, pos[..., 0], list(chain)


@lru_cache(maxsize=64)
def _levels_of(skeleton, joints: tuple, leaf_rotations: bool):
    """_chain_levels of a skeleton (remembered by the skeleton object: a blend's skeleton is its
    standard's, the same object blend after blend)."""
    return _chain_levels(tuple(int(p) for p in skeleton.parents), tuple(int(j) for j in joints), leaf_rotations)


@lru_cache(maxsize=64)
def _chain_levels(parents: tuple[int, ...], joints: tuple[int, ...], rotations_of_leaves: bool = True):
    """The chain of `joints` and their ancestors (sorted, parents first) and, per depth, the chain
    positions of its joints and of their parents (None for the roots), and whether their world rotations
    are wanted (not for the deepest level's, unless `rotations_of_leaves`), and whether their parents
    are the depth above's joints in order (then read without a gather)."""
    need: set[int] = set()
    for j in joints:
        while j >= 0 and j not in need:
            need.add(j)
            j = parents[j]
    chain = sorted(need)
    at = {j: i for i, j in enumerate(chain)}
    depth = {}
    for j in chain:
        depth[j] = 0 if parents[j] < 0 else depth[parents[j]] + 1
    levels = []
    above = None
    for d in range(max(depth.values()) + 1):
        members = [j for j in chain if depth[j] == d]
        idx = np.array([at[j] for j in members])
        par = None if d == 0 else np.array([at[parents[j]] for j in members])
        follows = par is not None and above is not None and np.array_equal(par, above)
        levels.append((_as_slice(idx), par, d < max(depth.values()) or rotations_of_leaves, follows))
        above = idx
    return tuple(chain), tuple(levels)


def _as_slice(idx: np.ndarray) -> slice | np.ndarray:
    """Indices in even steps as a slice (a view, not a gather: the legs' joints of one depth usually
    are), others as they are."""
    if idx.size == 1:
        return slice(int(idx[0]), int(idx[0]) + 1)
    step = int(idx[1] - idx[0])
    if step > 0 and np.array_equal(np.diff(idx), np.full(idx.size - 1, step)):
        return slice(int(idx[0]), int(idx[-1]) + 1, step)
    return idx


def contact_positions(motion: Motion, feet: Feet) -> np.ndarray:
    """[F,K,3] world positions of the contact joints (heel_L, toe_L, heel_R, toe_R), metres."""
    joints = feet.contact_joints
    _, pos, chain = chain_positions(motion, joints, leaf_rotations=False)
    return pos[:, [chain.index(j) for j in joints]]


def ground_heights(pos: np.ndarray, fps: float, speed: np.ndarray | None = None) -> np.ndarray:
    """[K] the height each contact joint rests at: the median height of its slow frames within
    GROUND_BAND_M of its lowest (its lowest height when it is never slow)."""
    y = pos[..., 1]
    low = y.min(axis=0)
    speed = speeds(pos, fps) if speed is None else speed
    slow = (speed < PLANT_SPEED_MPS) & (y < low + GROUND_BAND_M)
    return np.array([np.median(y[slow[:, k], k]) if slow[:, k].any() else low[k] for k in range(y.shape[1])])


def speeds(pos: np.ndarray, fps: float, cyclic: bool = False) -> np.ndarray:
    """[F,K] speed of each point (central differences, one-sided at the ends unless `cyclic`), m/s."""
    if pos.shape[0] < 2:
        return np.zeros(pos.shape[:2])
    if cyclic:
        d = (np.roll(pos, -1, axis=0) - np.roll(pos, 1, axis=0)) * 0.5
    else:
        d = np.gradient(pos, axis=0)
    return np.linalg.norm(d, axis=-1) * fps


def detect_plants(height: np.ndarray, speed: np.ndarray, fps: float, cyclic: bool = False) -> np.ndarray:
    """[F,K] bool plants from heights above each joint's ground [F,K] (m) and speeds [F,K] (m/s), with
    hysteresis, the shortest gaps closed and the shortest plants dropped (see the module docstring).
    With `cyclic` the frames are a loop (a plant may run over its seam)."""
    strict = (height < PLANT_HEIGHT_M) & (speed < PLANT_SPEED_MPS)
    loose = (height < RELEASE_HEIGHT_M) & (speed < RELEASE_SPEED_MPS)
    if cyclic:  # a loop: three times round, the middle kept
        f = height.shape[0]
        return detect_plants(np.tile(height, (3, 1)), np.tile(speed, (3, 1)), fps)[f : 2 * f]
    flat_loose, shape = _columns(loose)
    s, e = _flat_runs(flat_loose)
    counts = np.concatenate([[0], np.cumsum(_columns(strict)[0])])
    keep = counts[e] - counts[s] > 0  # a run of loose frames holding a strict one
    return _tidy(_fill_flat(flat_loose.size, s[keep], e[keep]), shape, fps)


def tidy_plants(planted: np.ndarray, fps: float, cyclic: bool = False) -> np.ndarray:
    """[F,K] plants with the gaps shorter than MIN_GAP_S closed and the plants shorter than MIN_PLANT_S
    dropped (also for plants sampled from a blend's timing: a plant of a frame or two is no plant)."""
    if cyclic:
        f = planted.shape[0]
        return tidy_plants(np.tile(planted, (3, 1)), fps)[f : 2 * f]
    flat, shape = _columns(planted)
    return _tidy(flat, shape, fps)


def plant_runs(planted: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every plant of [F,K] masks at once: (first frames, end frames (exclusive), contact joint)."""
    flat, (f, _) = _columns(planted)
    s, e = _flat_runs(flat)
    k = s // (f + 1)
    return s - k * (f + 1), e - k * (f + 1), k


def _columns(mask: np.ndarray) -> tuple[np.ndarray, tuple[int, int]]:
    """[F,K] -> the K columns end to end, each followed by one False frame (so runs never join across
    columns), and (F, K) to undo it."""
    f, k = mask.shape
    out = np.zeros((k, f + 1), dtype=mask.dtype)
    out[:, :f] = mask.T
    return out.reshape(-1), (f, k)


def _flat_runs(flat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    d = np.diff(flat.view(np.int8), prepend=0)
    return (d == 1).nonzero()[0], (d == -1).nonzero()[0]


def _fill_flat(n: int, starts: np.ndarray, ends: np.ndarray) -> np.ndarray:
    d = np.bincount(starts, minlength=n + 1)[: n + 1] - np.bincount(ends, minlength=n + 1)[: n + 1]
    return np.cumsum(d[:n]) > 0


def _tidy(flat: np.ndarray, shape: tuple[int, int], fps: float) -> np.ndarray:
    """Close the short gaps and drop the short plants of column-laid masks (see _columns) -> [F,K]."""
    f, k = shape
    min_len = max(2, int(round(MIN_PLANT_S * fps)))
    min_gap = max(1, int(round(MIN_GAP_S * fps)))
    s, e = _flat_runs(flat)
    if s.size > 1:
        same = s[1:] // (f + 1) == (e[:-1] - 1) // (f + 1)
        close = same & (s[1:] - e[:-1] < min_gap)
        if close.any():  # the short gaps filled in, and the runs read again
            s, e = _flat_runs(_fill_flat(flat.size, np.concatenate([s, e[:-1][close]]),
                                         np.concatenate([e, s[1:][close]])))
    long = e - s >= min_len
    return _fill_flat(flat.size, s[long], e[long]).reshape(k, f + 1)[:, :f].T


def detect_contacts(
    motion: Motion,
    feet: Feet | None = None,
    ground: np.ndarray | None = None,
    cyclic: bool = False,
) -> Contacts | None:
    """Plants of the motion's feet (found by name unless given), detected from heights above the floor
    and speeds; `ground` ([K] heights, default found from the data). None when the skeleton has no feet."""
    feet = feet if feet is not None else find_feet(motion.skeleton)
    if feet is None:
        return None
    pos = contact_positions(motion, feet)
    return contacts_from_positions(motion.skeleton.names, feet, pos, motion.fps, ground=ground, cyclic=cyclic)


def contacts_from_positions(
    names, feet: Feet, pos: np.ndarray, fps: float, ground: np.ndarray | None = None, cyclic: bool = False
) -> Contacts:
    """detect_contacts on contact positions already computed ([F,K,3])."""
    speed = speeds(pos, fps, cyclic=cyclic)
    g = ground_heights(pos, fps, speed) if ground is None else np.asarray(ground, dtype=np.float64)
    planted = detect_plants(pos[..., 1] - g, speed, fps, cyclic=cyclic)
    return Contacts(joints=tuple(names[j] for j in feet.contact_joints), planted=planted, ground=g)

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
    d = np.zeros(n + 1, dtype=np.int64)
    s, e = np.asarray(starts, dtype=np.int64), np.asarray(ends, dtype=np.int64)
    over = e > n
    np.add.at(d, s, 1)
    np.add.at(d, np.minimum(e, n), -1)
    if over.any():
        np.add.at(d, np.zeros(int(over.sum()), dtype=np.int64), 1)
        np.add.at(d, e[over] - n, -1)
    return np.cumsum(d[:n]) > 0


def chain_positions(motion: Motion, joints: tuple[int, ...] | list[int]) -> tuple[np.ndarray, np.ndarray, list[int]]:
    """Forward kinematics of `joints` and their ancestors only (the legs, not the whole body): world
    rotation matrices [F,n,3,3] and positions [F,n,3] of the chain joints, and the chain's joint indices
    (parents first)."""
    parents = motion.skeleton.parents
    need: set[int] = set()
    for j in joints:
        while j >= 0 and j not in need:
            need.add(int(j))
            j = int(parents[j])
    chain = sorted(need)
    at = {j: i for i, j in enumerate(chain)}
    local = matrix_from_quat(motion.rotations[:, chain])
    f = motion.num_frames
    rot = np.empty((f, len(chain), 3, 3))
    pos = np.empty((f, len(chain), 3))
    t = motion.translations
    for i, j in enumerate(chain):
        p = int(parents[j])
        if p < 0:
            rot[:, i] = local[:, i]
            pos[:, i] = t[:, j]
        else:
            q = at[p]
            np.matmul(rot[:, q], local[:, i], out=rot[:, i])
            pos[:, i] = pos[:, q] + np.einsum("fab,fb->fa", rot[:, q], t[:, j])
    return rot, pos, chain


def contact_positions(motion: Motion, feet: Feet) -> np.ndarray:
    """[F,K,3] world positions of the contact joints (heel_L, toe_L, heel_R, toe_R), metres."""
    joints = feet.contact_joints
    _, pos, chain = chain_positions(motion, joints)
    return pos[:, [chain.index(j) for j in joints]]


def ground_heights(pos: np.ndarray, fps: float) -> np.ndarray:
    """[K] the height each contact joint rests at: the median height of its slow frames within
    GROUND_BAND_M of its lowest (its lowest height when it is never slow)."""
    y = pos[..., 1]
    low = y.min(axis=0)
    slow = (speeds(pos, fps) < PLANT_SPEED_MPS) & (y < low + GROUND_BAND_M)
    masked = np.where(slow, y, np.nan)
    with np.errstate(all="ignore"):
        g = np.nanmedian(masked, axis=0) if slow.any() else low
    return np.where(np.isfinite(g), g, low)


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
    f = height.shape[0]
    held = np.zeros_like(loose)
    for c in range(height.shape[1]):  # per contact joint (four), each a whole-array pass
        s, e = runs(loose[:, c], cyclic=cyclic)
        counts = np.concatenate([[0], np.cumsum(np.concatenate([strict[:, c], strict[:, c]]))])
        keep = counts[e] - counts[s] > 0
        held[:, c] = fill_runs(f, s[keep], e[keep])
    return tidy_plants(held, fps, cyclic)


def tidy_plants(planted: np.ndarray, fps: float, cyclic: bool = False) -> np.ndarray:
    """[F,K] plants with the gaps shorter than MIN_GAP_S closed and the plants shorter than MIN_PLANT_S
    dropped (also for plants sampled from a blend's timing: a plant of a frame or two is no plant)."""
    f = planted.shape[0]
    min_len = max(2, int(round(MIN_PLANT_S * fps)))
    min_gap = max(1, int(round(MIN_GAP_S * fps)))
    out = np.zeros_like(planted)
    for k in range(planted.shape[1]):
        s, e = runs(planted[:, k], cyclic=cyclic)
        if s.size:
            nxt = np.concatenate([s[1:], s[:1] + f]) if cyclic else s[1:]
            ends = e if cyclic else e[:-1]
            close = nxt - ends < min_gap
            if close.any():  # the short gaps filled in, and the runs read again
                s, e = runs(fill_runs(f, np.concatenate([s, ends[close]]), np.concatenate([e, nxt[close]])),
                            cyclic=cyclic)
        long = e - s >= min_len
        out[:, k] = fill_runs(f, s[long], e[long])
    return out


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
    g = ground_heights(pos, fps) if ground is None else np.asarray(ground, dtype=np.float64)
    planted = detect_plants(pos[..., 1] - g, speeds(pos, fps, cyclic=cyclic), fps, cyclic=cyclic)
    return Contacts(joints=tuple(names[j] for j in feet.contact_joints), planted=planted, ground=g)

"""Which joints are the feet: per side, the heel (the ankle joint), the toe (the ball of the foot), and
the knee and hip above them, found by name on Bandai (Foot_L, Toes_L), CMU (LeftAnkle, LeftToe),
Mixamo (mixamorig:LeftFoot, mixamorig:LeftToeBase), the solve stage's 15-joint model (ankle_l, no toe)
and similar skeletons, or given by name.

The heel is the ankle joint itself: its height when the heel is down stands in for the heel's, and a
foot without a toe joint is planted by its heel alone. The knee and the hip are the heel's parent and
grandparent: the two bones the leg's IK solves.
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from impress.errors import InputError
from impress.motion import Skeleton

HEEL_BASES = ("foot", "ankle")
TOE_BASES = ("toes", "toe", "toebase", "ball", "toesbase")
# Body words that may follow a bare l/r prefix (CMU's 'lhand', 'LHipJoint', 'RThumb').
_BODY_WORDS = {
    "hand", "foot", "hip", "hipjoint", "thumb", "fingers", "finger", "collar", "shoulder", "elbow", "wrist",
    "knee", "ankle", "toe", "toes", "toebase", "upleg", "leg", "arm", "forearm", "upperarm", "lowerarm",
    "upperleg", "lowerleg", "clavicle", "thigh", "shin", "calf", "eye", "index", "middle", "ring", "pinky",
}


def _strip_namespace(name: str) -> str:
    name = name.rsplit(":", 1)[-1]
    return re.sub(r"^mixamorig_?", "", name, flags=re.IGNORECASE)


def side_and_base(name: str) -> tuple[str | None, str]:
    """('L' | 'R' | None, base) for a joint name: 'Hand_L' -> ('L', 'hand'), 'RightFoot' -> ('R', 'foot'),
    'lhand' -> ('L', 'hand'), 'LHipJoint' -> ('L', 'hipjoint'), 'Head' -> (None, 'head')."""
    raw = _strip_namespace(name)
    low = raw.lower()
    m = re.fullmatch(r"(left|right)[_.\- ]?(.+)", low)
    if m:
        return m.group(1)[0].upper(), re.sub(r"[^a-z0-9]", "", m.group(2))
    m = re.fullmatch(r"(.+?)[_.\- ]?(left|right)", low)
    if m:
        return m.group(2)[0].upper(), re.sub(r"[^a-z0-9]", "", m.group(1))
    m = re.fullmatch(r"(.+?)[_.\- ](l|r)", low)
    if m:
        return m.group(2).upper(), re.sub(r"[^a-z0-9]", "", m.group(1))
    m = re.fullmatch(r"(l|r)[_.\- ](.+)", low)
    if m:
        return m.group(1).upper(), re.sub(r"[^a-z0-9]", "", m.group(2))
    if len(low) > 1 and low[0] in "lr" and re.sub(r"[^a-z0-9]", "", low[1:]) in _BODY_WORDS:
        return low[0].upper(), re.sub(r"[^a-z0-9]", "", low[1:])
    return None, re.sub(r"[^a-z0-9]", "", low)


@dataclass(frozen=True)
class Feet:
    """The feet of a skeleton, one entry per foot in the order of `sides` ('L', 'R').

    heel, toe, knee, hip: joint indices (toe -1 for a foot without a toe joint). The contact joints, the
    points a plant holds, are each foot's heel then its toe (`contact_joints`)."""

    sides: tuple[str, ...]
    heel: tuple[int, ...]
    toe: tuple[int, ...]
    knee: tuple[int, ...]
    hip: tuple[int, ...]

    @property
    def contact_joints(self) -> tuple[int, ...]:
        """Joint indices of the contact points: heel_L, toe_L, heel_R, toe_R (toes only where they exist)."""
        out: list[int] = []
        for h, t in zip(self.heel, self.toe, strict=True):
            out.append(h)
            if t >= 0:
                out.append(t)
        return tuple(out)

    @property
    def contact_foot(self) -> tuple[int, ...]:
        """The foot (index into sides) of each contact joint."""
        out: list[int] = []
        for i, t in enumerate(self.toe):
            out.extend([i, i] if t >= 0 else [i])
        return tuple(out)

    @property
    def contact_is_toe(self) -> tuple[bool, ...]:
        out: list[bool] = []
        for t in self.toe:
            out.extend([False, True] if t >= 0 else [False])
        return tuple(out)


def find_feet(skeleton: Skeleton, names: Mapping[str, Sequence[str]] | None = None) -> Feet | None:
    """The skeleton's feet by name (or `names`: {'L': [heel, toe], 'R': [heel, toe]}, toe optional); None
    when it has no two legs of heel, knee and hip (a hand, a prop, a quadruped's extra legs are left
    alone). InputError when `names` names a joint the skeleton lacks or one that is no leg."""
    if names:
        return _find_feet(skeleton, names)
    return _feet_by_name(skeleton.names, tuple(int(p) for p in skeleton.parents))


def feet_of_joints(skeleton: Skeleton, joints: Sequence[str]) -> Feet | None:
    """The feet whose contact joints are `joints` (a Contacts' names: each foot's heel, then its toe when
    the next name is a joint below that heel), sides by name where the names say ('Foot_L') or in order
    (L, R): the feet a layer's recorded plants were found on, given or found. None when they are not two
    feet of this skeleton."""
    groups: list[list[str]] = []
    for name in joints:
        if name not in skeleton.names:
            return None
        j = skeleton.names.index(name)
        if groups and len(groups[-1]) == 1 and _above(skeleton.parents, skeleton.names.index(groups[-1][0]), j):
            groups[-1].append(name)
        else:
            groups.append([name])
    if len(groups) != 2:
        return None
    sides = [side_and_base(g[0])[0] for g in groups]
    if sorted(s or "" for s in sides) != ["L", "R"]:
        sides = ["L", "R"]
    try:
        feet = _find_feet(skeleton, dict(zip(sides, groups, strict=True)))
    except InputError:
        return None
    if feet is None or tuple(skeleton.names[j] for j in feet.contact_joints) != tuple(joints):
        return None  # (recorded right foot first: not the order of these feet's plants)
    return feet


@lru_cache(maxsize=64)
def _feet_by_name(names: tuple[str, ...], parents: tuple[int, ...]) -> Feet | None:
    return _find_feet(Skeleton(names=names, parents=np.array(parents), offsets=np.zeros((len(names), 3))), None)


def _find_feet(skeleton: Skeleton, names: Mapping[str, Sequence[str]] | None) -> Feet | None:
    parents = skeleton.parents
    found: dict[str, tuple[int, int]] = {}
    if names:
        for side, joints in names.items():
            idx = []
            for n in joints:
                if n not in skeleton.names:
                    raise InputError(f"no joint named {n!r} for the {side} foot (have: {', '.join(skeleton.names)})")
                idx.append(skeleton.names.index(n))
            if not 1 <= len(idx) <= 2:
                raise InputError(f"the {side} foot needs its heel (ankle) joint and optionally its toe joint")
            found[side] = (idx[0], idx[1] if len(idx) == 2 else -1)
    else:
        parsed = [side_and_base(n) for n in skeleton.names]
        for side in ("L", "R"):
            heel = next((j for b in HEEL_BASES for j, key in enumerate(parsed) if key == (side, b)), None)
            if heel is None:
                continue
            below = [j for j in range(len(parents)) if _above(parents, heel, j)]
            toe = next((j for b in TOE_BASES for j in below if parsed[j] == (side, b)), None)
            if toe is None:
                children = [j for j in below if parents[j] == heel]
                toe = children[0] if len(children) == 1 else -1
            found[side] = (heel, toe)
    sides = tuple(s for s in ("L", "R") if s in found) + tuple(s for s in found if s not in ("L", "R"))
    heel, toe, knee, hip = [], [], [], []
    for s in sides:
        h, t = found[s]
        k = int(parents[h])
        p = int(parents[k]) if k >= 0 else -1
        if k < 0 or p < 0:
            if names:
                raise InputError(f"the {s} foot's joint {skeleton.names[h]!r} has no knee and hip above it")
            return None
        heel.append(h)
        toe.append(t)
        knee.append(k)
        hip.append(p)
    if len(sides) != 2:
        return None
    return Feet(sides=sides, heel=tuple(heel), toe=tuple(toe), knee=tuple(knee), hip=tuple(hip))


def _above(parents, a: int, j: int) -> bool:
    """True when joint a is a proper ancestor of joint j."""
    p = int(parents[j])
    while p >= 0:
        if p == a:
            return True
        p = int(parents[p])
    return False

"""Which joint is which, by name: the pelvis, the end effectors (hands, feet, head), the hips and the
left/right pairs, for Bandai (Hand_L, Foot_R, Toes_L, Head), CMU (LeftHand, lhand, RightAnkle, Head),
Mixamo (mixamorig:LeftHand) and similar skeletons.

End effectors get canonical labels (Hand_L, Hand_R, Foot_L, Foot_R, Head) so that their feature columns
line up across skeletons that spell them differently; per-joint columns keep the source's joint names.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

from impress.motion import Skeleton

# Canonical effector label -> (side, candidate base names, best first).
EFFECTORS: dict[str, tuple[str | None, tuple[str, ...]]] = {
    "Hand_L": ("L", ("hand", "wrist")),
    "Hand_R": ("R", ("hand", "wrist")),
    "Foot_L": ("L", ("foot", "ankle", "toes", "toe", "toebase")),
    "Foot_R": ("R", ("foot", "ankle", "toes", "toe", "toebase")),
    "Head": (None, ("head", "headtop", "neck")),
}
PELVIS_BASES = ("hips", "pelvis", "hip", "root")
HIP_BASES = ("upperleg", "upleg", "thigh", "hip", "leftupleg")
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
class BodyMap:
    """Joint indices of the body parts the features need; absent parts are missing from the dicts."""

    pelvis: int
    effectors: dict[str, int] = field(default_factory=dict)
    hips: tuple[int, int] | None = None  # (left, right)
    pairs: tuple[tuple[int, int], ...] = ()  # (left, right) joints with the same base name


def body_map(skeleton: Skeleton) -> BodyMap:
    """Find the pelvis, effectors, hips and left/right pairs of `skeleton` by name."""
    parsed = [side_and_base(n) for n in skeleton.names]
    by_key: dict[tuple[str | None, str], int] = {}
    for j, key in enumerate(parsed):
        by_key.setdefault(key, j)

    def find(side: str | None, bases: tuple[str, ...]) -> int | None:
        for b in bases:
            if (side, b) in by_key:
                return by_key[(side, b)]
        return None

    pelvis = find(None, PELVIS_BASES[:2])
    if pelvis is None:
        pelvis = 0
    effectors = {}
    for label, (side, bases) in EFFECTORS.items():
        j = find(side, bases)
        if j is not None:
            effectors[label] = j
    hl, hr = find("L", HIP_BASES), find("R", HIP_BASES)
    pairs = tuple(
        (j, by_key[("R", base)])
        for j, (side, base) in enumerate(parsed)
        if side == "L" and ("R", base) in by_key
    )
    return BodyMap(
        pelvis=pelvis,
        effectors=effectors,
        hips=(hl, hr) if hl is not None and hr is not None else None,
        pairs=pairs,
    )

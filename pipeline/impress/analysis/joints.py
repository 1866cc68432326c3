"""Which joint is which, by name: the pelvis, the end effectors (hands, feet, head), the hips and the
left/right pairs, for Bandai (Hand_L, Foot_R, Toes_L, Head), CMU (LeftHand, lhand, RightAnkle, Head),
Mixamo (mixamorig:LeftHand) and similar skeletons (names split into side and base by
impress.spectral.feet.joints.side_and_base, which the feet's contacts use as well).

End effectors get canonical labels (Hand_L, Hand_R, Foot_L, Foot_R, Head) so that their feature columns
line up across skeletons that spell them differently; per-joint columns keep the source's joint names.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from impress.motion import Skeleton
from impress.spectral.feet.joints import side_and_base  # the name parsing the feet need too (spectral stage)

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

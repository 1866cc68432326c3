"""Which joint of one skeleton is which joint of another: automatic joint matching for humanoid rigs.

Names alone do not carry over between naming schemes (CMU's `LeftShoulder` is the upper arm, Mixamo's
and Bandai's `Shoulder` the collar bone; CesiumMan's joints are numbered, `leg_joint_L_1` ...), so each
skeleton's body parts are found from its hierarchy, with names as hints:

* hips: the joint named hips/pelvis, else the first joint with three or more child chains; its largest
  child subtree is the spine, the two others the legs;
* chest: the first joint down the spine that branches (neck and two arms); spine joints in between,
  neck joints up to the head (the joint named head, else the chain's last joint);
* arms: the hand is the joint named wrist (else hand) down the arm; the elbow and the shoulder are the
  joints above it that have a length of their own, the collar bone the one above those, if the arm
  has one; unnamed arms of three joints are upper arm, forearm, hand;
* legs: the foot is the joint named foot/ankle (else the end of the two longest consecutive bones),
  the knee and the hip above it, the toes below;
* sides from the names (`Left`, `L_`, `_l`, `lhand`...), the subtree's majority;
* spine and neck joints, whose number differs between rigs, are paired by where they sit along the
  chain (the fraction of its length from the hips or the chest);
* fingers by their names (thumb, index, middle, ring, pinky) and order.

Joints both rigs name alike (after the namespace: `mixamorig:Hips` = `Hips`) are paired first; the roles
fill in the rest. The result is a {target joint: source joint} map, what MAP.toml holds.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

import numpy as np

from impress.motion import Skeleton

SIDES = ("L", "R")
FINGERS = ("thumb", "index", "middle", "ring", "pinky")
_FINGER_ALIAS = {"little": "pinky", "pinkie": "pinky", "small": "pinky", "mid": "middle", "fore": "index"}
_PART_WORDS = ("hand", "foot", "arm", "leg", "hip", "shoulder", "collar", "clavicle", "elbow", "knee", "wrist",
               "ankle", "toe", "thigh", "finger", "fingers", "thumb", "index", "middle", "ring", "pinky", "up",
               "fore", "calf", "shin", "eye", "ear")
_NAMESPACE = re.compile(r"^.*[:|]")


def tokens(name: str) -> list[str]:
    """Lowercase words of a joint name: 'mixamorig:LeftUpLeg' -> ['left', 'up', 'leg'], 'LHipJoint' ->
    ['l', 'hip', 'joint'], 'leg_joint_L_1' -> ['leg', 'joint', 'l', '1'], 'lhand' -> ['l', 'hand']."""
    n = _NAMESPACE.sub("", name)
    n = re.sub(r"([a-z0-9])([A-Z])", r"\1 \2", n)
    n = re.sub(r"([A-Z]+)([A-Z][a-z])", r"\1 \2", n)
    parts = [p.lower() for p in re.split(r"[^A-Za-z0-9]+|(?<=[A-Za-z])(?=[0-9])|(?<=[0-9])(?=[A-Za-z])", n) if p]
    out: list[str] = []
    for p in parts:
        if len(p) > 1 and p[0] in "lr" and p[1:] in _PART_WORDS:  # 'lhand', 'rfoot'
            out.extend([p[0], p[1:]])
        else:
            out.append(p)
    return out


def side_of(name: str) -> str | None:
    t = tokens(name)
    if "left" in t or "l" in t:
        return "L"
    if "right" in t or "r" in t:
        return "R"
    return None


def normalised(name: str) -> str:
    """A name without namespace, separators or case ('mixamorig:Left_Arm' -> 'leftarm')."""
    return "".join(tokens(name))


@dataclass
class Body:
    """The body parts of one skeleton: role -> joint index ('hips', 'chest', 'head', 'upper_arm_L', ...),
    and the spine and neck chains with each joint's fraction along its chain."""

    roles: dict[str, int] = field(default_factory=dict)
    spine: list[tuple[int, float]] = field(default_factory=list)
    neck: list[tuple[int, float]] = field(default_factory=list)

    def leg_length(self, pos: np.ndarray) -> float | None:
        """Mean hip-knee-ankle length of the legs found (metres at the given positions), None without legs."""
        out = []
        for s in SIDES:
            chain = [self.roles.get(f"{r}_{s}") for r in ("upper_leg", "lower_leg", "foot")]
            if None not in chain:
                out.append(sum(float(np.linalg.norm(pos[b] - pos[a])) for a, b in zip(chain, chain[1:], strict=False)))
        return float(np.mean(out)) if out else None


class _Tree:
    def __init__(self, skeleton: Skeleton, pos: np.ndarray) -> None:
        self.sk = skeleton
        self.pos = pos
        self.children = [list(skeleton.children(j)) for j in range(skeleton.num_joints)]
        size = np.ones(skeleton.num_joints, dtype=np.int64)
        for j in range(skeleton.num_joints - 1, -1, -1):
            p = skeleton.parents[j]
            if p >= 0:
                size[p] += size[j]
        self.size = size
        self.tok = [tokens(n) for n in skeleton.names]

    def subtree(self, j: int) -> list[int]:
        out, stack = [], [j]
        while stack:
            k = stack.pop()
            out.append(k)
            stack.extend(self.children[k])
        return out

    def main_chain(self, j: int) -> list[int]:
        """j, then down the child with the largest subtree, to a leaf."""
        chain = [j]
        while self.children[chain[-1]]:
            chain.append(max(self.children[chain[-1]], key=lambda c: self.size[c]))
        return chain

    def length(self, a: int, b: int) -> float:
        return float(np.linalg.norm(self.pos[b] - self.pos[a]))

    def side(self, j: int) -> str | None:
        votes = [side_of(self.sk.names[k]) for k in self.subtree(j)]
        left, right = votes.count("L"), votes.count("R")
        return "L" if left > right else "R" if right > left else None

    def named(self, chain: list[int], *words: str) -> int | None:
        for w in words:  # the first word wins over later ones ('wrist' before 'hand')
            for k in chain:
                if w in self.tok[k]:
                    return k
        return None

    def up(self, j: int, stop: int, eps: float) -> int | None:
        """The nearest ancestor of j (below `stop`) that is more than eps from j."""
        k = int(self.sk.parents[j])
        while k >= 0 and k != stop:
            if self.length(k, j) > eps:
                return k
            k = int(self.sk.parents[k])
        return None


def find_body(skeleton: Skeleton, positions: np.ndarray | None = None) -> Body:
    """The body parts of `skeleton` from its hierarchy and names; positions [J,3] of any pose (default the
    rest offsets' pose) give the lengths. Parts it cannot find are left out."""
    pos = skeleton.rest_world_positions() if positions is None else np.asarray(positions, dtype=np.float64)
    t = _Tree(skeleton, pos)
    body = Body()
    n = skeleton.num_joints
    scale = max(float(np.ptp(pos, axis=0).max()), 1e-6)
    eps = 1e-3 * scale
    named_hips = [j for j in range(n) if ({"hips", "pelvis"} & set(t.tok[j]) or t.tok[j] == ["hip"])
                  and len(t.children[j]) >= 2]
    branching = [j for j in range(n) if len([c for c in t.children[j] if t.size[c] >= 2]) >= 3]
    hips = named_hips[0] if named_hips else (branching[0] if branching else None)
    if hips is None:
        return body
    body.roles["hips"] = hips
    kids = sorted(t.children[hips], key=lambda c: -t.size[c])
    spine_root, legs = kids[0], [c for c in kids[1:] if t.size[c] >= 2][:2]
    parts = [_leg(t, leg, hips, eps) for leg in legs]
    left = _left(t, hips, spine_root, parts)
    for part, s in zip(parts, _sides(t, legs, left), strict=True):
        body.roles.update({f"{role}_{s}": j for role, j in part.items()})
    # spine: down the main chain to the first joint that branches into three (neck and arms)
    chain = t.main_chain(spine_root)
    chest = next((k for k in chain if len([c for c in t.children[k] if t.size[c] >= 2]) >= 3
                  or len(t.children[k]) >= 3), None)
    if chest is None:
        return body
    body.roles["chest"] = chest
    spine = chain[:chain.index(chest)]
    body.spine = _fractions(t, hips, spine, chest)
    arms = [c for c in t.children[chest] if t.side(c) is not None]
    rest = [c for c in t.children[chest] if c not in arms]
    if len(arms) != 2:
        arms = sorted(t.children[chest], key=lambda c: -t.size[c])[:2]
        rest = [c for c in t.children[chest] if c not in arms]
    for arm, s in zip(arms, _sides(t, arms, left), strict=True):
        _arm(t, body, arm, chest, s, eps)
    if rest:
        neck_root = max(rest, key=lambda c: t.size[c])
        chain = t.main_chain(neck_root)
        head = t.named(chain, "head")
        if head is None:
            head = chain[-1]
        body.roles["head"] = head
        body.neck = _fractions(t, chest, chain[:chain.index(head)], head)
    return body


def _left(t: _Tree, hips: int, spine_root: int, legs: list[dict[str, int]]) -> np.ndarray | None:
    """The figure's left in the positions given: up (hips to spine) x forward (heel to toes), or None
    without feet and toes to tell forward."""
    fwd = [t.pos[p["toes"]] - t.pos[p["foot"]] for p in legs if "toes" in p and "foot" in p]
    up = t.pos[t.subtree(spine_root)].mean(axis=0) - t.pos[hips]  # to the upper body's centre
    if not fwd or np.linalg.norm(up) < 1e-9:
        return None
    left = np.cross(up, np.mean(fwd, axis=0))
    norm = np.linalg.norm(left)
    return left / norm if norm > 1e-9 else None


def _sides(t: _Tree, roots: list[int], left: np.ndarray | None = None) -> list[str]:
    """Sides of two limbs: from their names; where names say nothing, from where they sit (on the left
    the feet tell, else +X, the figure's left in glTF, USD and most BVH exports)."""
    sides = [t.side(r) for r in roots]
    if len(roots) == 2 and sides[0] and sides[1] and sides[0] != sides[1]:
        return sides
    if len(roots) == 2 and (sides[0] or sides[1]):
        known = sides[0] or sides[1]
        other = "R" if known == "L" else "L"
        return [known, other] if sides[0] else [other, known]
    axis = left if left is not None else np.array([1.0, 0.0, 0.0])
    score = [float(np.dot(t.pos[r], axis)) for r in roots]
    order = sorted(range(len(roots)), key=lambda i: -score[i])
    return [SIDES[order.index(i)] if order.index(i) < 2 else "L" for i in range(len(roots))]


def _fractions(t: _Tree, start: int, chain: list[int], end: int) -> list[tuple[int, float]]:
    total, _out, k = 0.0, [], start
    steps = []
    for j in [*chain, end]:
        total += t.length(k, j)
        steps.append(total)
        k = j
    return [(j, steps[i] / total if total > 0 else 0.0) for i, j in enumerate(chain)]


def _arm(t: _Tree, body: Body, root: int, chest: int, s: str, eps: float) -> None:
    chain = t.main_chain(root)
    hand = t.named(chain, "wrist", "hand")
    if hand is None:
        hand = _after_longest_pair(t, chain)
    if hand is None:
        return
    lower = t.up(hand, chest, eps)
    upper = t.up(lower, chest, eps) if lower is not None else None
    if lower is None or upper is None:
        return
    body.roles.update({f"hand_{s}": hand, f"lower_arm_{s}": lower, f"upper_arm_{s}": upper})
    collar = int(t.sk.parents[upper])
    while collar >= 0 and collar != chest and t.length(collar, upper) <= eps:
        collar = int(t.sk.parents[collar])
    if collar >= 0 and collar != chest:
        body.roles[f"shoulder_{s}"] = collar
    _fingers(t, body, hand, s)


def _leg(t: _Tree, root: int, hips: int, eps: float) -> dict[str, int]:
    """upper_leg, lower_leg, foot (and toes) of the leg chain from `root`, {} when it is no leg."""
    chain = t.main_chain(root)
    foot = t.named(chain, "foot", "ankle")
    if foot is None:
        foot = _after_longest_pair(t, chain)
    if foot is None:
        return {}
    lower = t.up(foot, hips, eps)
    upper = t.up(lower, hips, eps) if lower is not None else None
    if lower is None or upper is None:
        return {}
    out = {"foot": foot, "lower_leg": lower, "upper_leg": upper}
    i = chain.index(foot) if foot in chain else -1
    toes = next((k for k in chain[i + 1:] if t.length(foot, k) > eps), None) if i >= 0 else None
    if toes is not None:
        out["toes"] = toes
    return out


def _after_longest_pair(t: _Tree, chain: list[int]) -> int | None:
    """The joint that ends the two longest consecutive bones of a chain (the upper and lower limb): the
    hand or the foot of a limb whose joints are not named for them."""
    seg = [t.length(a, b) for a, b in zip(chain, chain[1:], strict=False)]
    if len(seg) < 2:
        return None
    k = int(np.argmax([seg[i] + seg[i + 1] for i in range(len(seg) - 1)]))
    return chain[k + 2]


def _fingers(t: _Tree, body: Body, hand: int, s: str) -> None:
    for k in t.subtree(hand):
        if k == hand:
            continue
        words = {_FINGER_ALIAS.get(w, w) for w in t.tok[k]}
        finger = next((f for f in FINGERS if f in words), None)
        if finger is None:
            continue
        depth, p = 1, int(t.sk.parents[k])
        while p != hand and p >= 0:
            if finger in {_FINGER_ALIAS.get(w, w) for w in t.tok[p]}:
                depth += 1
            p = int(t.sk.parents[p])
        body.roles.setdefault(f"{finger}_{depth}_{s}", k)


def match_joints(target: Skeleton, source: Skeleton, target_positions: np.ndarray | None = None,
                 source_positions: np.ndarray | None = None) -> dict[str, str]:
    """{target joint name: source joint name} for the joints both skeletons have (by name first, then by
    body part); positions [J,3] of a natural pose of each (their rest offsets' pose by default)."""
    if target.names == source.names:
        return {n: n for n in target.names}
    out: dict[int, int] = {}
    used: set[int] = set()

    def pair(tj: int, sj: int) -> None:
        if tj not in out and sj not in used:
            out[tj] = sj
            used.add(sj)

    def by_names() -> None:
        by_name: dict[str, int] = {}
        for i, n in enumerate(source.names):
            by_name.setdefault(normalised(n), i)
        for i, n in enumerate(target.names):
            sj = by_name.get(normalised(n))
            if sj is not None and i not in out and sj not in used and _consistent(target, source, out, i, sj):
                pair(i, sj)

    def by_roles() -> None:
        tb, sb = find_body(target, target_positions), find_body(source, source_positions)
        for role, tj in tb.roles.items():
            if role in sb.roles and _consistent(target, source, out, tj, sb.roles[role]):
                pair(tj, sb.roles[role])
        for tchain, schain in ((tb.spine, sb.spine), (tb.neck, sb.neck)):
            for tj, sj in _pair_chains(tchain, schain):
                pair(tj, sj)

    # One naming scheme on both sides (Mixamo and Mixamo, a rig and a part of it): names first, the
    # body parts fill in; different schemes: the body parts first, names for what they leave out.
    common = len({normalised(n) for n in target.names} & {normalised(n) for n in source.names})
    first, then = (by_names, by_roles) if common >= 0.6 * min(target.num_joints, source.num_joints) else (
        by_roles, by_names)
    first()
    then()
    return {target.names[t]: source.names[s] for t, s in sorted(out.items())}


def _consistent(target: Skeleton, source: Skeleton, pairs: dict[int, int], tj: int, sj: int) -> bool:
    """A name match is kept only where the nearest mapped ancestors agree (no 'Hand' under a foot)."""
    def mapped_ancestor(sk: Skeleton, j: int, mapped) -> int:
        p = int(sk.parents[j])
        while p >= 0 and p not in mapped:
            p = int(sk.parents[p])
        return p

    ta = mapped_ancestor(target, tj, pairs)
    sa = mapped_ancestor(source, sj, set(pairs.values()))
    return (ta < 0 and sa < 0) or (ta >= 0 and pairs.get(ta) == sa)


def _pair_chains(tchain: list[tuple[int, float]], schain: list[tuple[int, float]],
                 tolerance: float = 0.3) -> list[tuple[int, int]]:
    """Joints of two chains paired in order by the nearest fraction along the chain (within tolerance);
    a joint at fraction 0 (sitting on the chain's start) pairs only with another such joint."""
    out, start = [], 0
    for tj, tf in tchain:
        best, best_d = None, tolerance
        for k in range(start, len(schain)):
            sj, sf = schain[k]
            if (tf == 0.0) != (sf == 0.0):
                continue
            d = abs(sf - tf)
            if d < best_d:
                best, best_d = k, d
        if best is not None:
            out.append((tj, schain[best][0]))
            start = best + 1
    return out


def unmatched(target: Skeleton, mapping: dict[str, str], moving: np.ndarray | None = None) -> list[str]:
    """Target joints a map leaves out that matter: those that move (`moving` [J] bool, e.g. joints whose
    rotation varies in the standard's performance), default every joint."""
    moving = np.ones(target.num_joints, dtype=bool) if moving is None else moving
    return [n for i, n in enumerate(target.names) if moving[i] and n not in mapping]


__all__ = ["Body", "find_body", "match_joints", "normalised", "side_of", "tokens", "unmatched"]

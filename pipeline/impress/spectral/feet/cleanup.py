"""Footskate cleanup (after Kovar, Schreiner and Gleicher, "Footskate cleanup for motion capture
editing", 2002): during each plant the foot stays where it landed, the legs are solved again by
analytic two-bone IK, the root is lowered only where a leg cannot reach, and every correction eases in
and out.

1. The free foot. The blend's foot path is first lifted smoothly out of the floor where it dips into it,
   and clear of it where it skims over it: a foot moving faster than SKIM_SPEED_MPS keeps its toe
   CLEARANCE_M above the floor (a toe that brushes the floor at speed reads as sliding, and is what the
   published skating measures count). The whole foot moves, so it keeps its shape.
2. Anchors. Per foot plant (the heel's and toe's plants of one foot, joined), the joint that lands first
   is held on the floor (its ground height) at the spot where the blend has it on average during its
   plant, the spot that needs the least correction; the other joint is held where the rigid foot puts it
   when it comes down (the blend's foot direction at that frame, the foot's length kept).
3. The held foot. While heel and toe are both down the foot lies flat along its anchors; around that,
   it turns between that and the blend's own direction with smootherstep weights over EASE_S (so it
   leaves and reaches its flat stance at rest, and otherwise pitches as the blend's foot does). The
   foot hangs from its planted heel, or its planted toe: exactly the heel while only the heel is down,
   exactly the toe while only the toe is, the other kept out of the floor.
4. Between holds. The correction leaves a hold and reaches the next along quintic Hermite curves, over
   EASE_S on the ground (LIFT_S for the height, so the foot lifts off and lands as the blend's does),
   with the slope and curvature that carry on the held foot's own velocity and acceleration: position,
   velocity and acceleration stay continuous, and the foot comes to rest gently.
5. Root. Where a hip is farther from its ankle target than the leg reaches (REACH of the straight leg,
   or as straight as the blend's own leg at that frame), the root is lowered enough and KNEE_MARGIN_M
   more (so no knee snaps straight at the limit and back), spread smoothly over EASE_S either side (a
   max filter, then a raised-cosine window: never less than needed).
6. Legs. Two-bone IK per leg and frame, analytic and vectorised: the knee angle from the law of
   cosines, the knee kept in its plane (the hip-knee-ankle plane of the blend, turned only as much as
   the new hip-ankle line needs, the knee bending forwards even where the blend overextends it), the
   foot given its corrected world orientation; joint limits clamped. Frames with nothing to correct keep
   the blend's rotations exactly.

Everything runs on whole arrays, both legs at once ([legs, frames, ...]); the only Python loops are over
the IK's three joints and the kinematic chain's depth. A seamless loop is cleaned as a loop: its
timeline is unrolled to three copies (the neighbours shifted by the loop's travel), so plants, eases and
the root's lowering run over the seam, and the middle copy is kept: the loop stays seamless.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from impress.motion import Motion
from impress.rotations import quat_from_matrix
from impress.spectral.feet.contacts import Contacts, chain_positions
from impress.spectral.feet.joints import Feet
from impress.spectral.limits import clamp_to_limits

EASE_S = 0.2  # corrections ease in and out over this (at most half the gap to the next plant)
LIFT_S = 0.1  # the height's correction lets go sooner: the foot lifts off and lands as the blend's does
CLEARANCE_M = 0.05  # a free foot moving faster than SKIM_SPEED_MPS keeps its toe this far above the floor
SKIM_SPEED_MPS = 0.5
REACH = 0.995  # a leg reaches at most this share of its straight length (or what the blend itself reaches)
KNEE_MARGIN_M = 0.005  # where the root must come down, 5 mm more: no knee snaps straight at the limit
FLOOR_SOFTNESS_M = 0.004  # a foot reaching the floor is eased onto it, at most half this into it
UP = np.array([0.0, 1.0, 0.0])
_BIG = np.iinfo(np.intp).max
_STRAIGHT = 0.05  # near |sin(knee angle)| this small the knee's plane leans on its hinge axis
_NEXT, _AFTER = np.array([1, 2, 0]), np.array([2, 0, 1])  # each component's next and the one after
_SKEW, _SKEW_SIGN = np.array([0, 2, 1, 2, 0, 0, 1, 0, 0]), np.array([0.0, -1, 1, 1, 0, -1, -1, 1, 0])


@dataclass(frozen=True)
class CleanupReport:
    """What a cleanup did: plants held, the largest foot correction (m), the most the root was lowered
    (m), frames where a leg could not reach its target even so, and joint-limit samples clamped."""

    plants: int
    max_correction_m: float
    root_lowered_m: float
    unreachable_frames: int
    clamped_samples: int

    def as_dict(self) -> dict:
        return {"plants": self.plants, "max_correction_m": self.max_correction_m,
                "root_lowered_m": self.root_lowered_m, "unreachable_frames": self.unreachable_frames,
                "clamped_samples": self.clamped_samples}


def smootherstep(x: np.ndarray) -> np.ndarray:
    """6x^5 - 15x^4 + 10x^3 on [0, 1] (0 below, 1 above): zero first and second derivatives at both ends."""
    x = _clip(x, 0.0, 1.0)
    return x * x * x * (x * (6.0 * x - 15.0) + 10.0)


def clean_feet(
    motion: Motion,
    contacts: Contacts,
    feet: Feet,
    root: int,
    *,
    loop_travel: np.ndarray | None = None,
    ease_s: float = EASE_S,
    clearance: float = CLEARANCE_M,
) -> tuple[Motion, CleanupReport]:
    """The motion with its feet held on their plants (see the module docstring). `contacts` gives the
    plants ([F,K], K = feet.contact_joints) and ground heights; `root` is the joint whose translation
    carries the body (it is lowered where a leg cannot reach); `loop_travel` ([x, z] metres per loop)
    marks a seamless loop, cleaned over its seam; `clearance` 0 leaves a skimming foot where it is."""
    f = motion.num_frames
    sk = motion.skeleton
    cyclic = loop_travel is not None and f >= 4
    fps = motion.fps
    ease = max(1.0, ease_s * fps)
    window = np.array([ease, max(1.0, LIFT_S * fps), ease])
    hip_j, knee_j, heel_j = (np.array(x) for x in (feet.hip, feet.knee, feet.heel))
    toes = all(t >= 0 for t in feet.toe)
    toe_j = np.array(feet.toe) if toes else heel_j
    rot, pos, chain = chain_positions(motion, (*feet.hip, *feet.knee, *feet.heel, *toe_j.tolist(), root),
                                      leaf_rotations=not toes)  # the toes' rotations are not needed
    at = np.full(sk.num_joints, -1)
    at[chain] = np.arange(len(chain))
    hips, knees, ankles = (_swap(pos[:, at[j]], 0, 1) for j in (hip_j, knee_j, heel_j))  # [L,F,3]
    tips = _swap(pos[:, at[toe_j]], 0, 1)
    heel_k, toe_k = _contact_columns(feet)
    mh = contacts.planted[:, heel_k].T  # [L,F]
    mt = contacts.planted[:, toe_k].T if toes else np.zeros_like(mh)
    gh = np.asarray(contacts.ground, dtype=np.float64)[heel_k]
    gt = np.asarray(contacts.ground, dtype=np.float64)[toe_k] if toes else gh

    shift = np.zeros(3)
    if cyclic:
        # the loop unrolled by as much of the loops either side as a foot's plant and the gap to the next
        # reach (what a frame's correction depends on), the neighbours shifted by the loop's travel
        shift[[0, 2]] = np.asarray(loop_travel, dtype=np.float64)
        m = min(f, _step_length(mh | mt) + 2 * int(np.ceil(ease)) + 4)
        ph = np.concatenate([ankles[:, f - m :] - shift, ankles, ankles[:, :m] + shift], axis=1)  # [L,F+2m,3]
        pt = np.concatenate([tips[:, f - m :] - shift, tips, tips[:, :m] + shift], axis=1)
        mh_u = np.concatenate([mh[:, f - m :], mh, mh[:, :m]], axis=1)
        mt_u = np.concatenate([mt[:, f - m :], mt, mt[:, :m]], axis=1)
        mid = slice(m, m + f)
    else:
        ph, pt, mh_u, mt_u, mid = ankles, tips, mh, mt, slice(0, f)

    # 1. the free foot: out of the floor, and clear of it where it skims over it
    lift = np.maximum(_lift(ph[..., 1], gh[:, None]), _lift(pt[..., 1], gt[:, None]))
    if clearance > 0:
        lift = np.maximum(lift, _clear(pt, gt, clearance, fps, int(round(window[1]))))
    ph = ph + lift[..., None] * UP
    pt = pt + lift[..., None] * UP
    # 2-4. anchors, the held foot, and the curves between holds
    a_h, a_t = _anchors(ph, pt if toes else None, mh_u, mt_u, gh, gt)
    if toes:  # heels and toes pulled in one pass: [2L,T]
        b, anchor = _pull(np.concatenate([mh_u, mt_u]), np.concatenate([a_h, a_t]), ease)
        legs = len(mh_u)
        bh, bt, ah, at_ = b[:legs], b[legs:], anchor[:legs], anchor[legs:]
        held = mh_u | mt_u
        inside, u = _foot(ph, pt, bh, bt, ah, at_, gh[:, None], gt[:, None])
        turn = _turn(_unit(pt[:, mid] - ph[:, mid]), u[:, mid])
    else:
        bh, ah = _pull(mh_u, a_h, ease)
        held, inside, turn = mh_u, ah, None
    target = ph[:, mid] + _bridge(held, inside - ph, ph, inside, window, mid)  # [L,F,3] ankle targets
    corr = _norm(target - ankles, axis=-1)
    moved = corr > 1e-12

    # 5. the root: lowered only where a leg cannot reach its target
    l1 = _norm(knees - hips, axis=-1)  # [L,F]
    l2 = _norm(ankles - knees, axis=-1)
    reach = np.minimum(np.maximum(REACH * (l1 + l2), _norm(ankles - hips, axis=-1)), (l1 + l2) * (1 - 1e-6))
    r_hip, r_knee, r_heel = (_swap(rot[:, at[j]], 0, 1) for j in (hip_j, knee_j, heel_j))  # [L,F,3,3]
    hinge = _hinge_axis(r_hip, knees - hips, ankles - knees)  # [L,3]
    need = _lowering_needed(hips, target, reach)
    need = np.where(need > 0, need + KNEE_MARGIN_M, 0.0)  # ... and a little more, so the knee stays bent
    drop = _spread(need, int(round(ease)), cyclic)  # [F]
    lowered = drop.max(initial=0.0) > 0
    if lowered:
        moved |= (drop > 0)[None]
    down = drop[None, :, None] * UP

    # 6. two-bone IK of both legs (every frame; the frames that move are kept)
    r1, r2, reached = _two_bone(hips - down, knees - down, ankles - down, target, r_hip, r_knee, reach, hinge)
    r3 = r_heel if turn is None else turn @ r_heel
    parents = sk.parents[hip_j]
    rp = np.where((parents >= 0)[:, None, None, None], _swap(rot[:, at[np.maximum(parents, 0)]], 0, 1),
                  np.eye(3))
    local = np.empty(r1.shape[:2] + (3, 3, 3))  # [L,F,3 joints,3,3]
    local[:, :, 0], local[:, :, 1] = _swap(rp, -1, -2) @ r1, _swap(r1, -1, -2) @ r2
    local[:, :, 2] = _swap(r2, -1, -2) @ r3
    q = quat_from_matrix(local)
    joints = np.stack([hip_j, knee_j, heel_j], axis=1)  # [L,3]
    quats = motion.rotations.copy()
    old = _swap(quats[:, joints], 0, 1)  # [L,F,3,4]
    q *= np.where(np.add.reduce(q * old, axis=-1, keepdims=True) < 0, -1.0, 1.0)  # the original's hemisphere
    q = np.where(moved[..., None, None], q, old)
    quats[:, joints] = _swap(q, 0, 1)
    trans = motion.translations
    if lowered:
        trans = trans.copy()
        parent = sk.parents[root]
        step = drop[:, None] * UP
        trans[:, root] -= step if parent < 0 else (step[:, None, :] @ rot[:, at[parent]])[:, 0]
    clamped = 0
    if sk.limits is not None:
        leg_joints = np.unique(joints)
        sub, clamped = clamp_to_limits(quats[:, leg_joints], sk.limits[leg_joints])
        quats[:, leg_joints] = sub
    plants = _count_plants(mh, cyclic) + (_count_plants(mt, cyclic) if toes else 0)
    report = CleanupReport(plants=plants, max_correction_m=float(corr.max(initial=0.0)),
                           root_lowered_m=float(drop.max(initial=0.0)),
                           unreachable_frames=int((~reached & moved).sum()), clamped_samples=int(clamped))
    return motion.with_arrays(trans, quats), report


def _contact_columns(feet: Feet) -> tuple[list[int], list[int]]:
    """Column of each foot's heel and toe in the contacts' [F,K] arrays (-1 for a foot without a toe)."""
    heel, toe, k = [], [], 0
    for t in feet.toe:
        heel.append(k)
        k += 1
        if t >= 0:
            toe.append(k)
            k += 1
        else:
            toe.append(-1)
    return heel, toe


def _step_length(mask: np.ndarray) -> int:
    """The longest plant plus the longest gap between plants of any row of a loop's [L,F] mask (frames)."""
    longest = [0, 0]  # gaps, plants
    for row in mask:
        edges = np.flatnonzero(row != np.concatenate((row[-1:], row[:-1])))  # where a run begins, round the loop
        if not edges.size:
            longest[int(row[0])] = max(longest[int(row[0])], row.size)
            continue
        lengths = np.empty(edges.size, dtype=np.intp)  # round the loop: the last run joins the first
        lengths[:-1] = edges[1:] - edges[:-1]
        lengths[-1] = edges[0] + row.size - edges[-1]
        first = int(row[edges[0]])  # the value of the run that begins at edges[0]; they alternate
        longest[first] = max(longest[first], int(lengths[0::2].max()))
        if lengths.size > 1:
            longest[1 - first] = max(longest[1 - first], int(lengths[1::2].max()))
    return longest[0] + longest[1]


def _count_plants(mask: np.ndarray, cyclic: bool) -> int:
    """Plants in [L,F] masks (a plant over a loop's seam counted once)."""
    starts = np.add.reduce(mask[:, 1:] & ~mask[:, :-1], axis=None)
    first = mask[:, 0] & ~mask[:, -1] if cyclic else mask[:, 0]
    full = cyclic & mask.all(axis=-1)
    return int(starts + np.add.reduce(first) + np.add.reduce(full))


def _runs_flat(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Runs of True in a 1-D bool array whose rows are separated by False: (starts, ends)."""
    m = mask.view(np.int8)
    d = np.empty(m.size + 1, dtype=np.int8)
    d[0], d[-1] = m[0], -m[-1]
    np.subtract(m[1:], m[:-1], out=d[1:-1])
    return (d == 1).nonzero()[0], (d == -1).nonzero()[0]


def _anchors(ph: np.ndarray, pt: np.ndarray | None, mh: np.ndarray, mt: np.ndarray, gh: np.ndarray,
             gt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Anchors [L,T,3] of each planted frame of each foot's heel and toe (NaN elsewhere): per plant of the
    foot (heel and toe plants joined), the joint that lands first is held at its mean position during its
    plant, on the floor; the other where the rigid foot puts it when it comes down. All plants of both
    feet at once: the legs' timelines are laid end to end with a free frame between them."""
    legs, n = mh.shape
    width = n + 1

    def flat(x):  # [L,T,...] -> [L*(T+1),...], a zero (False) row after each leg
        out = np.zeros((legs, width) + x.shape[2:], dtype=x.dtype)
        out[:, :n] = x
        return out.reshape((legs * width,) + x.shape[2:])

    fh, fth = flat(mh), flat(mt)
    xh = flat(ph)
    xt = flat(pt) if pt is not None else xh
    leg = np.arange(legs * width) // width
    hs, he = _runs_flat(fh)
    ts, te = _runs_flat(fth)
    us, _ = _runs_flat(fh | fth)
    label = np.cumsum(np.bincount(us, minlength=legs * width)[: legs * width]) - 1  # plant of the foot, per frame
    count = us.size
    big = _BIG
    first_h = np.full(count, big)
    first_t = np.full(count, big)
    for first, starts in ((first_h, hs), (first_t, ts)):  # index of each foot plant's first heel (toe) run
        if starts.size:
            lab = label[starts]  # non-decreasing: the runs are in order
            new = np.empty(lab.size, dtype=bool)
            new[0] = True
            np.not_equal(lab[1:], lab[:-1], out=new[1:])
            i = new.nonzero()[0]
            first[lab[i]] = i
    h_at = np.where(first_h < big, hs[np.minimum(first_h, max(hs.size - 1, 0))] if hs.size else big, big)
    t_at = np.where(first_t < big, ts[np.minimum(first_t, max(ts.size - 1, 0))] if ts.size else big, big)
    heel_first = h_at <= t_at  # [plants]
    csum_h = np.zeros((xh.shape[0] + 1, 3))
    np.cumsum(xh, axis=0, out=csum_h[1:])
    csum_t = np.zeros((xt.shape[0] + 1, 3))
    np.cumsum(xt, axis=0, out=csum_t[1:])
    base = np.empty((count, 3))
    if hs.size:
        sel = np.flatnonzero(heel_first)
        r = first_h[sel]
        base[sel] = (csum_h[he[r]] - csum_h[hs[r]]) / (he[r] - hs[r])[:, None]
        base[sel, 1] = gh[leg[hs[r]]]
    if ts.size:
        sel = np.flatnonzero(~heel_first)
        r = first_t[sel]
        base[sel] = (csum_t[te[r]] - csum_t[ts[r]]) / (te[r] - ts[r])[:, None]
        base[sel, 1] = gt[leg[ts[r]]]

    def run_anchors(starts: np.ndarray, first: bool) -> np.ndarray:
        """The anchor of each run of one joint (heel runs: first=True where the heel landed first)."""
        p = label[starts]
        out = base[p].copy()
        other = heel_first[p] != first
        if other.any() and pt is not None:
            k = starts[other]
            sign = 1.0 if first is False else -1.0  # toe runs derive heel->toe, heel runs toe->heel
            span = (xt[k] - xh[k]) * sign
            length = _norm(xt[k] - xh[k], axis=-1)
            g_other = (gt if first is False else gh)[leg[k]]
            dy = g_other - out[other, 1]
            horiz = np.hypot(span[:, 0], span[:, 2])
            scale = np.sqrt(np.maximum(length * length - dy * dy, 0.0)) / np.maximum(horiz, 1e-9)
            out[other, 0] += span[:, 0] * scale
            out[other, 2] += span[:, 2] * scale
            out[other, 1] += dy
        return out

    def fill(mask: np.ndarray, starts: np.ndarray, anchors: np.ndarray) -> np.ndarray:
        res = np.full((legs * width, 3), np.nan)
        if starts.size:
            idx = np.cumsum(np.bincount(starts, minlength=legs * width)[: legs * width]) - 1
            res[mask] = anchors[idx[mask]]
        return res.reshape(legs, width, 3)[:, :n]

    a_h = fill(fh, hs, run_anchors(hs, True))
    a_t = fill(fth, ts, run_anchors(ts, False)) if pt is not None else np.full_like(a_h, np.nan)
    return a_h, a_t


def _gather(x: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """x [L,T,...] at time indices idx [L,T] (per leg)."""
    rows = np.arange(x.shape[0])[:, None]
    return x[rows, idx]


def _pull(mask: np.ndarray, anchor: np.ndarray, ease: float) -> tuple[np.ndarray, np.ndarray]:
    """Weight [L,T] of the pull towards the anchors (1 in a plant, a smootherstep ramp over `ease` frames
    either side, reaching 0 by the middle of each gap) and the anchor [L,T,3] each frame is pulled to (the
    nearer plant's)."""
    n = mask.shape[-1]
    idx = np.arange(n)
    prev = np.maximum.accumulate(np.where(mask, idx, -(10 * n)), axis=-1)
    nxt = np.minimum.accumulate(np.where(mask, idx, 11 * n)[..., ::-1], axis=-1)[..., ::-1]
    d_prev, d_next = idx - prev, nxt - idx
    near_prev = d_prev <= d_next
    dist = np.where(near_prev, d_prev, d_next)
    open_side = (prev < 0) | (nxt >= n)
    ramp = np.where(open_side, ease, np.minimum(ease, (nxt - prev) / 2.0 - 1.0))
    weight = np.where(ramp + 1.0 <= dist, 0.0, smootherstep(1.0 - dist / np.maximum(ramp + 1.0, 1.0)))
    weight[dist == 0] = 1.0
    weight[~mask.any(axis=-1)] = 0.0
    src = _clip(np.where(near_prev, prev, nxt), 0, n - 1)
    anchor = _gather(anchor, src)
    return weight, np.where(anchor == anchor, anchor, 0.0)  # NaN (no plant) -> 0


def _bridge(held: np.ndarray, d_in: np.ndarray, p: np.ndarray, target: np.ndarray, window: np.ndarray,
            frames: slice) -> np.ndarray:
    """[L,F,3] the correction of the foot at p [L,T,3] over `frames` (of T): d_in where the foot is held
    (`held` [L,T]: a heel or toe planted), and after a hold ends (before the next begins) a quintic
    Hermite curve from the correction there to none `window` frames later (earlier), per axis ([3]
    frames: the height lets go sooner than the ground-plane position), whose slope and curvature carry
    on the held foot's own velocity and acceleration (those of `target`, the held position): position,
    velocity and acceleration stay continuous, and the foot comes to rest gently (the last frame before
    a plant covers an eighth of the blend's step, not a third as a cubic's would). Where a gap is
    shorter than two windows one curve joins the two holds' corrections. The holds are found over the
    whole T frames; the curves are evaluated over `frames` only."""
    legs, n = held.shape
    idx = np.arange(n)
    vel = _slope(p)  # per frame
    acc = _slope(vel)
    prev = np.maximum.accumulate(np.where(held, idx, -1), axis=-1)[:, frames]
    nxt = np.minimum.accumulate(np.where(held, idx, n)[..., ::-1], axis=-1)[..., ::-1][:, frames]
    idx = idx[frames]
    has_prev, has_next = (prev >= 0)[..., None], (nxt < n)[..., None]
    pe, ns = _clip(prev, 0, n - 1), _clip(nxt, 0, n - 1)
    pe1, ns1 = _clip(pe - 1, 0, n - 1), _clip(ns + 1, 0, n - 1)
    # everything read at the holds' ends, gathered together: the correction, the blend's velocity and
    # acceleration, the held position (for its own velocity, from inside the hold), whether held
    both = np.concatenate([d_in, vel, acc, target, held[..., None].astype(np.float64)], axis=-1)  # [L,T,13]
    at_end, before_end = _gather(both, pe), _gather(both, pe1)
    at_start, after_start = _gather(both, ns), _gather(both, ns1)
    back = np.where(before_end[..., 12:] > 0.5, at_end[..., 9:12] - before_end[..., 9:12], 0.0)
    fwd = np.where(after_start[..., 12:] > 0.5, after_start[..., 9:12] - at_start[..., 9:12], 0.0)
    d0 = np.where(has_prev, at_end[..., 0:3], 0.0)
    m0 = np.where(has_prev, back - at_end[..., 3:6], 0.0)
    c0 = np.where(has_prev, -at_end[..., 6:9], 0.0)
    d1 = np.where(has_next, at_start[..., 0:3], 0.0)
    m1 = np.where(has_next, fwd - at_start[..., 3:6], 0.0)
    c1 = np.where(has_next, -at_start[..., 6:9], 0.0)
    w = np.asarray(window, dtype=np.float64)
    joined = has_prev & has_next & ((nxt - prev)[..., None] <= 2 * w)
    use_prev = has_prev & (~has_next | ((idx - prev) <= (nxt - idx))[..., None])
    first = joined | use_prev
    second = joined | ~use_prev
    t0 = np.where(first, prev[..., None], nxt[..., None] - w)
    t1 = np.where(second, nxt[..., None], prev[..., None] + w)
    g = np.maximum(t1 - t0, 1e-9)
    s = _clip((idx[:, None] - t0) / g, 0.0, 1.0)
    s3 = s * s * s
    s4, s5 = s3 * s, s3 * s * s
    out = (np.where(first, (1 - 10 * s3 + 15 * s4 - 6 * s5) * d0 + (s - 6 * s3 + 8 * s4 - 3 * s5) * g * m0
                    + 0.5 * (s * s - 3 * s3 + 3 * s4 - s5) * g * g * c0, 0.0)
           + np.where(second, (10 * s3 - 15 * s4 + 6 * s5) * d1 + (-4 * s3 + 7 * s4 - 3 * s5) * g * m1
                      + 0.5 * (s3 - 2 * s4 + s5) * g * g * c1, 0.0))
    return np.where(held[:, frames, None], d_in[:, frames], out)


def _foot(ph, pt, bh, bt, heel_anchor, toe_anchor, gh, gt):
    """The corrected foot as one rigid piece: its heel (ankle) target [L,T,3] and direction u [L,T,3]
    (heel to toe). While heel and toe are both down the foot lies along its anchors; around that, the
    turn that flattens it there eases in and out with the smaller of the two pulls (so the foot keeps the
    blend's own pitch as it comes down heel first or peels off onto its toe). The foot hangs from its
    heel (pulled by bh) or from its toe (pulled by bt), whichever is held harder: exactly the heel while
    only the heel is planted, exactly the toe while only the toe is, and smoothly in between; hanging
    from one, it is pitched (smoothly) so that the other stays above its ground height gh / gt [L,1]."""
    length = _norm(pt - ph, keepdims=True)
    own = (pt - ph) / np.maximum(length, 1e-12)
    flat = (bh >= 1.0) & (bt >= 1.0)
    u = own
    if flat.any():
        # from the planted span of the nearest flat stance towards the blend's own direction, by the
        # smaller pull: at rest where the foot leaves (or reaches) its flat stance, whatever the blend does
        lay = _unit(_gather(toe_anchor - heel_anchor, _nearest(flat)))
        axis = _cross(lay, own)
        sin = _norm(axis, keepdims=True)
        angle = np.arctan2(sin, np.add.reduce(lay * own, axis=-1, keepdims=True))
        weight = np.where(flat.any(axis=-1, keepdims=True), np.minimum(bh, bt), 0.0)[..., None]
        u = _rotate(lay, axis / np.maximum(sin, 1e-12) * angle * (1.0 - weight))
    l = length[..., 0]
    # hung from the heel, the toe kept out of the floor; hung from the toe, the heel
    low_toe = heel_anchor[..., 1] + l * u[..., 1]
    u_h = _pitch(u, u[..., 1] + _lift(low_toe, gt) / np.maximum(l, 1e-12))
    low_heel = toe_anchor[..., 1] - l * u[..., 1]
    u_t = _pitch(u, u[..., 1] - _lift(low_heel, gh) / np.maximum(l, 1e-12))
    a = bh * (1.0 - bt)
    b = bt * (1.0 - bh)
    total = a + b
    sigma = np.where(total > 1e-12, a / np.maximum(total, 1e-12), 0.5)[..., None]
    target = sigma * heel_anchor + (1.0 - sigma) * (toe_anchor - length * u_t)
    return target, _unit(sigma * u_h + (1.0 - sigma) * u_t)


def _pitch(u: np.ndarray, rise: np.ndarray) -> np.ndarray:
    """Unit directions u [...,3] with their vertical component set to `rise` [...] (clipped to [-1, 1]),
    the horizontal direction kept."""
    rise = _clip(rise, -1.0, 1.0)
    horiz = np.hypot(u[..., 0], u[..., 2])
    scale = np.sqrt(1.0 - rise * rise) / np.maximum(horiz, 1e-12)
    out = np.empty(u.shape)
    out[..., 0], out[..., 1], out[..., 2] = u[..., 0] * scale, rise, u[..., 2] * scale
    return out


def _nearest(mask: np.ndarray) -> np.ndarray:
    """[L,T] index of the nearest True frame of each row of mask (ties to the earlier; 0 for none)."""
    n = mask.shape[-1]
    idx = np.arange(n)
    prev = np.maximum.accumulate(np.where(mask, idx, -(10 * n)), axis=-1)
    nxt = np.minimum.accumulate(np.where(mask, idx, 11 * n)[..., ::-1], axis=-1)[..., ::-1]
    return _clip(np.where(idx - prev <= nxt - idx, prev, nxt), 0, n - 1)


def _rotate(v: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Vectors v [...,3] turned by rotation vectors r [...,3] (Rodrigues)."""
    angle = _norm(r, axis=-1, keepdims=True)
    k = r / np.maximum(angle, 1e-12)
    c, s = np.cos(angle), np.sin(angle)
    return v * c + _cross(k, v) * s + k * np.add.reduce(k * v, axis=-1, keepdims=True) * (1.0 - c)


def _clear(tip: np.ndarray, ground: np.ndarray, clearance: float, fps: float, half: int) -> np.ndarray:
    """[L,T] how far a swinging foot is lifted so that its toe (tip [L,T,3]) keeps `clearance` above the
    floor while it moves faster than SKIM_SPEED_MPS over the ground: the shortfall, spread smoothly (never
    less than needed) over `half` frames either side."""
    step = _slope(tip)
    speed = np.hypot(step[..., 0], step[..., 2]) * fps
    need = np.where(speed > SKIM_SPEED_MPS, np.maximum(ground[:, None] + clearance - tip[..., 1], 0.0), 0.0)
    return _spread(need, half, False)


def _lift(y: np.ndarray, ground: np.ndarray) -> np.ndarray:
    """How far a foot point at height y is lifted to stay out of the floor: nothing at or above the
    ground, (g - y)^2 / 2m within FLOOR_SOFTNESS_M (m) below it, then all but m/2 of the depth: smooth
    (C1), so a foot that reaches the floor is eased onto it, never more than m/2 into it."""
    m = FLOOR_SOFTNESS_M
    depth = np.maximum(ground - y, 0.0)
    return np.where(depth < m, depth * depth / (2.0 * m), depth - 0.5 * m)


def _turn(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """[...,3,3] the smallest rotations taking unit vectors a [...,3] onto b (Rodrigues, vectorised; the
    identity where they agree)."""
    v = _cross(a, b)
    c = np.add.reduce(a * b, axis=-1)
    k = (v.take(_SKEW, axis=-1) * _SKEW_SIGN).reshape(a.shape + (3,))  # [v]x: [[0,-z,y],[z,0,-x],[-y,x,0]]
    scale = 1.0 / np.maximum(1.0 + c, 1e-9)
    return np.eye(3) + k + (k @ k) * scale[..., None, None]


def _lowering_needed(hips: np.ndarray, targets: np.ndarray, reach: np.ndarray) -> np.ndarray:
    """[F] how far the root must come down for every leg to reach its target: for a hip at height y over
    a target at horizontal distance r and height yt, y - yt - sqrt(reach^2 - r^2) when positive."""
    d = targets - hips
    horiz = np.hypot(d[..., 0], d[..., 2])
    room = np.sqrt(np.maximum(reach * reach - horiz * horiz, 0.0))
    need = np.where(_norm(d, axis=-1) > reach, np.maximum(-d[..., 1] - room, 0.0), 0.0)
    return need.max(axis=0)


def _spread(need: np.ndarray, half: int, cyclic: bool) -> np.ndarray:
    """A smooth curve at least `need` ([...,T]) everywhere: a max filter of half-width `half`, then a
    raised-cosine window of the same half-width (each value is then a mean of maxima that all cover its
    frame)."""
    if not need.any() or half < 1:
        return need.copy()
    n = need.shape[-1]
    width = 2 * half + 1

    def padded(x):
        if cyclic:
            return np.concatenate([x[..., n - half :], x, x[..., :half]], axis=-1)
        out = np.zeros(x.shape[:-1] + (n + 2 * half,))
        out[..., half : half + n] = x
        return out

    # the max filter by doubling spans (max over [i, i + span) from two of half the span): log2 steps
    peak, span = padded(need), 1
    while 2 * span <= width:
        peak = np.maximum(peak[..., :-span], peak[..., span:])
        span *= 2
    if span < width:
        peak = np.maximum(peak[..., : span - width], peak[..., width - span :])
    w = 0.5 - 0.5 * np.cos(2 * np.pi * (np.arange(width) + 1) / (width + 1))
    w /= w.sum()
    rows = padded(peak).reshape(-1, n + 2 * half)
    out = np.stack([np.convolve(row, w, mode="valid") for row in rows]).reshape(need.shape)  # w is symmetric
    return np.maximum(out, need)


def _hinge_axis(r_hip: np.ndarray, thigh: np.ndarray, shin: np.ndarray) -> np.ndarray:
    """[L,3] each knee's hinge axis in its thigh's frame: the mean of the hip-knee-ankle plane's normal
    seen from the thigh, weighted by how bent the knee is (for the frames where the leg is straight)."""
    local = np.add.reduce((_cross(thigh, shin)[..., None, :] @ r_hip)[..., 0, :], axis=1)  # sum over frames of R^T n
    norm = _norm(local, axis=-1, keepdims=True)
    return np.where(norm > 1e-12, local / np.maximum(norm, 1e-12), np.array([1.0, 0.0, 0.0]))


def _slope(x: np.ndarray) -> np.ndarray:
    """d/dframe of x [L,T,...] along its frames: central differences, one-sided at the ends (np.gradient's
    values, without its generality)."""
    out = np.empty_like(x)
    out[:, 1:-1] = (x[:, 2:] - x[:, :-2]) * 0.5
    out[:, 0] = x[:, 1] - x[:, 0]
    out[:, -1] = x[:, -1] - x[:, -2]
    return out


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b over the last axis: (a1 b2 - a2 b1, a2 b0 - a0 b2, a0 b1 - a1 b0) from the components taken
    in turn (np.cross's values, in a few numpy calls instead of its axis juggling)."""
    return a.take(_NEXT, axis=-1) * b.take(_AFTER, axis=-1) - a.take(_AFTER, axis=-1) * b.take(_NEXT, axis=-1)


def _norm(v: np.ndarray, axis: int = -1, keepdims: bool = False) -> np.ndarray:
    """Euclidean length over the last axis (np.linalg.norm's arithmetic, without its dispatch)."""
    return np.sqrt(np.add.reduce(v * v, axis=axis, keepdims=keepdims))


def _clip(x, lo, hi):
    """np.clip as two ufuncs (no Python-level wrapper: these run a few hundred times a cleanup)."""
    return np.minimum(np.maximum(x, lo), hi)


def _swap(x: np.ndarray, a: int, b: int) -> np.ndarray:
    return x.swapaxes(a, b)


def _frame(a: np.ndarray, n: np.ndarray) -> np.ndarray:
    """[...,3,3] orthonormal frames with columns a, n, a x n (a, n unit and square to each other)."""
    out = np.empty(a.shape + (3,))
    out[..., 0], out[..., 1], out[..., 2] = a, n, _cross(a, n)
    return out


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(_norm(v, axis=-1, keepdims=True), 1e-12)


def _two_bone(hip, knee, ankle, target, r_hip, r_knee, reach, hinge_local):
    """Analytic two-bone IK, vectorised over legs and frames ([L,F,...]): new world rotations of the thigh
    and the shin ([L,F,3,3] each) that put the ankle at `target` (as near as the leg reaches) with the
    knee kept in its plane, and whether each frame reached."""
    bones = np.empty((2,) + hip.shape)  # [2,L,F,3]: thigh and shin, done together below
    np.subtract(knee, hip, out=bones[0])
    np.subtract(ankle, knee, out=bones[1])
    lengths = _norm(bones, axis=-1, keepdims=True)
    l1, l2 = lengths
    a = bones / lengths  # a[0] the thigh's direction, a[1] the shin's
    cross = _cross(a[0], a[1])
    hinge = (r_hip @ hinge_local[:, None, :, None])[..., 0]
    # The plane's normal, taken the way the knee bends (a blend may overextend a knee: the solved knee
    # still bends forwards), leaning on the hinge axis as the leg straightens (where the plane has no
    # normal of its own), smoothly.
    side = np.where(np.add.reduce(cross * hinge, axis=-1, keepdims=True) < 0, -1.0, 1.0)
    n0 = _unit(side * cross + _STRAIGHT * hinge)
    n = _unit(n0 - np.add.reduce(n0 * a, axis=-1, keepdims=True) * a)  # the plane's normal square to each bone
    d_vec = target - hip
    d = _norm(d_vec, axis=-1, keepdims=True)
    u = d_vec / np.maximum(d, 1e-12)
    reached = d[..., 0] <= reach * (1 + 1e-9)
    d = _clip(d, np.abs(l1 - l2) + 1e-6, reach[..., None])
    n_new = _unit(n0 - np.add.reduce(n0 * u, axis=-1, keepdims=True) * u)
    v = _cross(u, n_new)
    cos_a = _clip((l1 * l1 + d * d - l2 * l2) / (2.0 * l1 * d), -1.0, 1.0)
    b = np.empty_like(a)
    b[0] = cos_a * u + np.sqrt(1.0 - cos_a * cos_a) * v  # the new thigh direction
    b[1] = _unit(d * u - l1 * b[0])  # the new shin direction
    q = _frame(b, n_new) @ _swap(_frame(a, n), -1, -2)  # [2,L,F,3,3] each bone's turn
    return q[0] @ r_hip, q[1] @ r_knee, reached

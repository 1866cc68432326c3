"""Footskate cleanup (after Kovar, Schreiner and Gleicher, "Footskate cleanup for motion capture
editing", 2002): during each plant the foot stays where it landed, the legs are solved again by
analytic two-bone IK, the root is lowered only where a leg cannot reach, and every correction eases in
and out.

1. Anchors. Per foot plant (the heel's and toe's plants of one foot, joined), the joint that lands first
   is held where it landed, on the floor (its ground height); the other is held where the foot puts it
   when it comes down (the blend's foot direction at that frame, the foot's length kept), so the two
   anchors are one rigid foot.
2. Targets. Each contact joint is pulled to its anchor with a weight that is 1 during its plant and
   eases to 0 over EASE_S before and after it (a quintic smoothstep: velocity and acceleration stay
   continuous), within half the gap to its next plant. A free heel follows its planted toe and a free
   toe its planted heel (the foot moves as one), the foot turns by the smallest rotation that points it
   from its heel target to its toe target, and a foot that dips below the floor between plants is lifted
   smoothly out of it.
3. Root. Where a hip is farther from its ankle target than the leg reaches (its length in the blend, or
   99.5% of the straight leg), the root is lowered just enough, with the lowering spread smoothly over
   EASE_S either side (a max filter then a raised-cosine window: never less than needed).
4. Legs. Two-bone IK per leg and frame, analytic and vectorised: the knee angle from the law of
   cosines, the knee kept in its plane (the hip-knee-ankle plane of the blend, turned only as much as
   the new hip-ankle line needs), the foot given its corrected world orientation; joint limits clamped.
   Frames with nothing to correct keep the blend's rotations exactly.

A seamless loop is cleaned as a loop: the timeline is unrolled to three copies (the neighbours shifted by
the loop's travel), so plants, eases and the root's lowering run over the seam, and the middle copy is
kept: the loop stays seamless in position and velocity.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from impress.motion import Motion
from impress.rotations import quat_from_matrix
from impress.spectral.feet.contacts import Contacts, chain_positions, runs
from impress.spectral.feet.joints import Feet
from impress.spectral.limits import clamp_to_limits

EASE_S = 0.2  # corrections ease in and out over this (at most half the gap to the next plant)
CLEARANCE_M = 0.05  # a free foot moving faster than SKIM_SPEED_MPS keeps its toe this far above the floor ...
SKIM_SPEED_MPS = 0.5  # ... (the published skating measures count a toe that skims the floor as sliding)
LIFT_S = 0.1  # the height's correction lets go sooner: the foot lifts off and lands as the blend's does
REACH = 0.995  # a leg reaches at most this share of its straight length (or what the blend itself reaches)
FLOOR_SOFTNESS_M = 0.005  # a free foot within this of the floor is lifted smoothly clear of it
UP = np.array([0.0, 1.0, 0.0])
_STRAIGHT = 0.05  # near |sin(knee angle)| this small the knee's plane leans on its hinge axis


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
    x = np.clip(x, 0.0, 1.0)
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
    marks a seamless loop, cleaned over its seam."""
    f = motion.num_frames
    sk = motion.skeleton
    cyclic = loop_travel is not None and f >= 4
    ease = max(1.0, ease_s * motion.fps)
    window = np.array([ease, max(1.0, LIFT_S * motion.fps), ease])
    legs = len(feet.sides)
    heel_k, toe_k = _contact_columns(feet)
    joints = [*feet.hip, *feet.knee, *feet.heel, *[t for t in feet.toe if t >= 0]]
    rot, pos, chain = chain_positions(motion, joints + [root])
    at = {j: i for i, j in enumerate(chain)}

    def P(j):  # world positions [F,3] of joint j
        return pos[:, at[j]]

    def R(j):
        return rot[:, at[j]]

    shift = np.zeros(3)
    if cyclic:
        shift[[0, 2]] = np.asarray(loop_travel, dtype=np.float64)

    def unroll(x):  # [F,...] positions -> [3F,...] with the neighbouring loops shifted by the travel
        return np.concatenate([x - shift, x, x + shift]) if cyclic else x

    def unroll_mask(m):
        return np.concatenate([m, m, m]) if cyclic else m

    mid = slice(f, 2 * f) if cyclic else slice(0, f)
    ankle_t = np.empty((legs, f, 3))
    foot_turn = np.empty((legs, f, 3, 3))
    moved = np.zeros((legs, f), dtype=bool)
    plants = 0
    max_corr = 0.0
    for i in range(legs):
        h, t = feet.heel[i], feet.toe[i]
        ph = P(h)
        pt = P(t) if t >= 0 else None
        gh = float(contacts.ground[heel_k[i]])
        gt = float(contacts.ground[toe_k[i]]) if t >= 0 else gh
        mh = contacts.planted[:, heel_k[i]]
        mt = contacts.planted[:, toe_k[i]] if t >= 0 else np.zeros(f, dtype=bool)
        plants += len(runs(mh, cyclic=cyclic)[0]) + (len(runs(mt, cyclic=cyclic)[0]) if t >= 0 else 0)
        uh = unroll(ph)
        ut = unroll(pt) if pt is not None else uh
        # The free foot's path first: lifted smoothly out of the floor, and clear of it where it skims
        # over it (the whole foot, so it keeps its shape); plants and their eases are taken from there.
        lift = np.maximum(_lift(uh[:, 1], gh), _lift(ut[:, 1], gt))
        if clearance > 0:
            lift = np.maximum(lift, _clear(ut, gt, clearance, motion.fps, int(round(window[1]))))
        uh = uh + lift[:, None] * UP
        ut = ut + lift[:, None] * UP
        mh_u, mt_u = unroll_mask(mh), unroll_mask(mt)
        a_h, a_t = _anchors(uh, ut if pt is not None else None, mh_u, mt_u, gh, gt)
        bh, ah = _pull(mh_u, a_h, ease)
        if pt is None:
            held = mh_u
            inside = np.nan_to_num(ah)
            turn = np.broadcast_to(np.eye(3), (len(uh), 3, 3))
        else:
            bt, at_ = _pull(mt_u, a_t, ease)
            held = mh_u | mt_u
            inside, u = _foot(uh, ut, bh, bt, np.nan_to_num(ah), np.nan_to_num(at_), at_ - ah)
            turn = _turn(_unit(ut - uh), u)
        target = uh + _bridge(held, inside - uh, uh, inside, window)
        target = target[mid]
        turn = turn[mid]
        corr = np.linalg.norm(target - ph, axis=-1)
        ankle_t[i] = target
        foot_turn[i] = turn
        moved[i] = corr > 1e-12
        max_corr = max(max_corr, float(corr.max(initial=0.0)))

    # ---- the root: lowered only where a leg cannot reach its target -------------------------------------
    up = UP
    hips = np.stack([P(j) for j in feet.hip])  # [legs,F,3]
    knees = np.stack([P(j) for j in feet.knee])
    ankles = np.stack([P(j) for j in feet.heel])
    l1 = np.linalg.norm(knees - hips, axis=-1)  # [legs,F]
    l2 = np.linalg.norm(ankles - knees, axis=-1)
    own = np.linalg.norm(ankles - hips, axis=-1)
    reach = np.maximum(REACH * (l1 + l2), own)  # never straighter than the blend itself, where it is
    reach = np.minimum(reach, (l1 + l2) * (1.0 - 1e-6))
    hinges = [_hinge_axis(R(feet.hip[i]), knees[i] - hips[i], ankles[i] - knees[i]) for i in range(legs)]
    need = _lowering_needed(hips, ankle_t, reach)  # [F]
    drop = _spread(need, int(round(ease)), cyclic)
    unreachable = 0
    if drop.max(initial=0.0) > 0:
        moved |= (drop > 0)[None]
        hips = hips - drop[None, :, None] * up
    # ---- two-bone IK on the legs that move ---------------------------------------------------------------
    quats = motion.rotations.copy()
    trans = motion.translations.copy()
    for i in range(legs):
        fr = np.flatnonzero(moved[i])
        if not fr.size:
            continue
        hip, knee, heel = feet.hip[i], feet.knee[i], feet.heel[i]
        low = drop[fr, None] * up
        r1n, r2n, reached = _two_bone(hips[i, fr], knees[i, fr] - low, ankles[i, fr] - low, ankle_t[i, fr],
                                      R(hip)[fr], R(knee)[fr], reach[i, fr], hinges[i])
        unreachable += int((~reached).sum())
        parent = sk.parents[hip]
        rp = R(parent)[fr] if parent >= 0 else np.broadcast_to(np.eye(3), (fr.size, 3, 3))
        r3n = foot_turn[i, fr] @ R(heel)[fr]
        local = np.stack([np.swapaxes(rp, -1, -2) @ r1n, np.swapaxes(r1n, -1, -2) @ r2n,
                          np.swapaxes(r2n, -1, -2) @ r3n], axis=1)  # [n,3,3,3]
        q = quat_from_matrix(local)
        old = quats[fr][:, [hip, knee, heel]]
        q *= np.where((q * old).sum(-1, keepdims=True) < 0, -1.0, 1.0)  # the original's hemisphere
        quats[fr[:, None], np.array([hip, knee, heel])[None]] = q
    if drop.max(initial=0.0) > 0:
        parent = sk.parents[root]
        down = drop[:, None] * up
        if parent >= 0:
            down = np.einsum("fba,fb->fa", R(parent), down)  # world -> the parent's frame
        trans[:, root] -= down
    clamped = 0
    if sk.limits is not None:
        legs_joints = np.array(sorted({*feet.hip, *feet.knee, *feet.heel}))
        sub, clamped = clamp_to_limits(quats[:, legs_joints], sk.limits[legs_joints])
        quats[:, legs_joints] = sub
    report = CleanupReport(plants=plants, max_correction_m=max_corr, root_lowered_m=float(drop.max(initial=0.0)),
                           unreachable_frames=unreachable, clamped_samples=int(clamped))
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


def _anchors(ph: np.ndarray, pt: np.ndarray | None, mh: np.ndarray, mt: np.ndarray, gh: float, gt: float
             ) -> tuple[np.ndarray, np.ndarray]:
    """Anchor of each planted frame ([T,3], NaN elsewhere) of a foot's heel and toe: per plant of the foot
    (heel and toe plants joined), the joint that lands first is held where the blend has it on average
    during its plant (the spot that needs the least correction), on the floor; the other where the rigid
    foot puts it when it comes down. One Python step per plant, not per frame."""
    n = len(ph)
    a_h = np.full((n, 3), np.nan)
    a_t = np.full((n, 3), np.nan)
    us, ue = runs(mh | mt)
    plants = []
    for s, e in zip(us.tolist(), ue.tolist(), strict=True):
        hs, he = runs(mh[s:e])
        ts, te = runs(mt[s:e]) if pt is not None else (np.zeros(0, int), np.zeros(0, int))
        heel_first = bool(hs.size) and (not ts.size or hs[0] <= ts[0])
        if heel_first:
            base = ph[s + hs[0] : s + he[0]].mean(axis=0)
            base[1] = gh
            plants.append((s, base, a_h, (hs, he), pt, a_t, (ts, te), 1.0, gt))
        else:
            base = pt[s + ts[0] : s + te[0]].mean(axis=0)
            base[1] = gt
            plants.append((s, base, a_t, (ts, te), ph, a_h, (hs, he), -1.0, gh))
    for s, base, base_mask, base_runs, other, other_mask, other_runs, sign, g_other in plants:
        for a, b in zip(*base_runs, strict=True):
            base_mask[s + a : s + b] = base
        if other is None:
            continue
        for a, b in zip(*other_runs, strict=True):
            k = s + int(a)
            span = (pt[k] - ph[k]) * sign  # from the first-landed joint to the other
            length = float(np.linalg.norm(pt[k] - ph[k]))
            dy = (g_other - base[1])
            flat = np.array([span[0], 0.0, span[2]])
            norm = float(np.linalg.norm(flat))
            horiz = np.sqrt(max(length * length - dy * dy, 0.0))
            flat = flat * (horiz / norm) if norm > 1e-9 else flat
            other_mask[s + a : s + b] = base + flat + np.array([0.0, dy, 0.0])
    return a_h, a_t


def _pull(mask: np.ndarray, anchor: np.ndarray, ease: float) -> tuple[np.ndarray, np.ndarray]:
    """Weight [T] of the pull towards the anchors (1 in a plant, a smootherstep ramp over `ease` frames
    either side, reaching 0 by the middle of each gap) and the anchor [T,3] each frame is pulled to (the
    nearer plant's)."""
    n = mask.size
    idx = np.arange(n)
    if not mask.any():
        return np.zeros(n), np.zeros((n, 3))
    prev = np.maximum.accumulate(np.where(mask, idx, -(10 * n)))
    nxt = np.minimum.accumulate(np.where(mask, idx, 11 * n)[::-1])[::-1]
    d_prev, d_next = idx - prev, nxt - idx
    gap = nxt - prev
    near_prev = d_prev <= d_next
    dist = np.where(near_prev, d_prev, d_next)
    open_side = (prev < 0) | (nxt >= n)
    ramp = np.where(open_side, ease, np.minimum(ease, gap / 2.0 - 1.0))
    weight = np.where(ramp + 1.0 <= dist, 0.0, smootherstep(1.0 - dist / np.maximum(ramp + 1.0, 1.0)))
    weight[dist == 0] = 1.0
    src = np.clip(np.where(near_prev, prev, nxt), 0, n - 1)
    return weight, anchor[src]


def _bridge(held: np.ndarray, d_in: np.ndarray, p: np.ndarray, target: np.ndarray, window: np.ndarray
            ) -> np.ndarray:
    """[T,3] the correction of the foot at p [T,3]: d_in where the foot is held (`held`: a heel or toe
    planted), and after a hold ends (before the next begins) a quintic Hermite curve from the correction
    there to none `window` frames later (earlier), per axis ([3] frames: the height lets go sooner than
    the ground-plane position), whose slope and curvature carry on the held foot's own velocity and
    acceleration (those of `target`, the held position): position, velocity and acceleration stay
    continuous, and the foot comes to rest gently (the last frame before a plant covers an eighth of
    the blend's step, not a third as a cubic would). Where a gap is shorter than two windows one curve
    joins the two holds' corrections."""
    n = held.size
    if not held.any():
        return np.zeros((n, 3))
    idx = np.arange(n)
    vel = np.gradient(p, axis=0)  # per frame
    acc = np.gradient(vel, axis=0)
    t_vel = np.gradient(target, axis=0)
    prev = np.maximum.accumulate(np.where(held, idx, -1))
    nxt = np.minimum.accumulate(np.where(held, idx, n)[::-1])[::-1]
    has_prev, has_next = (prev >= 0)[:, None], (nxt < n)[:, None]
    pe, ns = np.clip(prev, 0, n - 1), np.clip(nxt, 0, n - 1)
    # the held position's own velocity, from inside the hold (one frame back from its end, on from its
    # start); a hold of a single frame has none
    back = np.where(held[np.clip(pe - 1, 0, n - 1)][:, None], target[pe] - target[np.clip(pe - 1, 0, n - 1)], 0.0)
    fwd = np.where(held[np.clip(ns + 1, 0, n - 1)][:, None], target[np.clip(ns + 1, 0, n - 1)] - target[ns], 0.0)
    del t_vel
    d0 = np.where(has_prev, d_in[pe], 0.0)
    m0 = np.where(has_prev, back - vel[pe], 0.0)
    c0 = np.where(has_prev, -acc[pe], 0.0)
    d1 = np.where(has_next, d_in[ns], 0.0)
    m1 = np.where(has_next, fwd - vel[ns], 0.0)
    c1 = np.where(has_next, -acc[ns], 0.0)
    w = np.asarray(window, dtype=np.float64)[None, :]  # [1,3]
    gap = (nxt - prev)[:, None].astype(np.float64)
    joined = has_prev & has_next & (gap <= 2 * w)
    # one curve over a short gap; else a curve out of the hold ending at 0 and one into the next from 0
    near_prev = (idx - prev)[:, None] <= (nxt - idx)[:, None]
    use_prev = has_prev & (~has_next | near_prev)
    t0 = np.where(joined | use_prev, prev[:, None], nxt[:, None] - w)
    t1 = np.where(joined | ~use_prev, nxt[:, None], prev[:, None] + w)
    first = joined | use_prev
    second = joined | ~use_prev
    g = np.maximum(t1 - t0, 1e-9)
    s = np.clip((idx[:, None] - t0) / g, 0.0, 1.0)
    s3 = s * s * s
    s4, s5 = s3 * s, s3 * s * s
    h0 = 1 - 10 * s3 + 15 * s4 - 6 * s5
    h1 = s - 6 * s3 + 8 * s4 - 3 * s5
    h2 = 0.5 * (s * s - 3 * s3 + 3 * s4 - s5)
    h3 = 10 * s3 - 15 * s4 + 6 * s5
    h4 = -4 * s3 + 7 * s4 - 3 * s5
    h5 = 0.5 * (s3 - 2 * s4 + s5)
    curve = (np.where(first, h0 * d0 + h1 * g * m0 + h2 * g * g * c0, 0.0)
             + np.where(second, h3 * d1 + h4 * g * m1 + h5 * g * g * c1, 0.0))
    return np.where(held[:, None], d_in, curve)


def _foot(ph, pt, bh, bt, heel_pivot, toe_pivot, plant_span):
    """The corrected foot as one rigid piece: its heel (ankle) target [T,3] and direction u [T,3] (heel to
    toe). While heel and toe are both down the foot lies along its planted span; around that, the turn
    that flattens it there eases in and out with the smaller of the two pulls (so the foot keeps the
    blend's own pitch as it comes down heel first or peels off onto its toe). The foot hangs from its
    heel (pulled by bh) or from its toe (pulled by bt), whichever is held harder: exactly the heel while
    only the heel is planted, exactly the toe while only the toe is, and smoothly in between."""
    length = np.linalg.norm(pt - ph, axis=-1)[:, None]
    own = (pt - ph) / np.maximum(length, 1e-12)
    flat = (bh >= 1.0) & (bt >= 1.0)
    turn_vec = np.zeros_like(own)
    if flat.any():
        near = _nearest(flat)
        a, b = own[near], _unit(np.nan_to_num(plant_span[near]))
        axis = np.cross(a, b)
        sin = np.linalg.norm(axis, axis=-1, keepdims=True)
        angle = np.arctan2(sin, np.einsum("ti,ti->t", a, b)[:, None])
        turn_vec = axis / np.maximum(sin, 1e-12) * angle * np.minimum(bh, bt)[:, None]
    u = _rotate(own, turn_vec)
    from_toe = toe_pivot - length * u
    a = bh * (1.0 - bt)
    b = bt * (1.0 - bh)
    total = a + b
    sigma = np.where(total > 1e-12, a / np.maximum(total, 1e-12), 0.5)[:, None]
    return sigma * heel_pivot + (1.0 - sigma) * from_toe, u


def _nearest(mask: np.ndarray) -> np.ndarray:
    """[T] index of the nearest True frame of mask (which has one), ties to the earlier."""
    n = mask.size
    idx = np.arange(n)
    prev = np.maximum.accumulate(np.where(mask, idx, -(10 * n)))
    nxt = np.minimum.accumulate(np.where(mask, idx, 11 * n)[::-1])[::-1]
    return np.clip(np.where(idx - prev <= nxt - idx, prev, nxt), 0, n - 1)


def _rotate(v: np.ndarray, r: np.ndarray) -> np.ndarray:
    """[T,3] vectors v turned by rotation vectors r [T,3] (Rodrigues)."""
    angle = np.linalg.norm(r, axis=-1, keepdims=True)
    k = r / np.maximum(angle, 1e-12)
    c, s = np.cos(angle), np.sin(angle)
    return v * c + np.cross(k, v) * s + k * np.einsum("ti,ti->t", k, v)[:, None] * (1.0 - c)


def _clear(tip: np.ndarray, ground: float, clearance: float, fps: float, half: int) -> np.ndarray:
    """[T] how far a swinging foot is lifted so that its toe (tip [T,3]) keeps `clearance` above the floor
    while it moves faster than SKIM_SPEED_MPS over the ground: the shortfall, spread smoothly (never
    less than needed) over `half` frames either side."""
    speed = np.linalg.norm(np.gradient(tip[:, [0, 2]], axis=0), axis=-1) * fps
    need = np.where(speed > SKIM_SPEED_MPS, np.maximum(ground + clearance - tip[:, 1], 0.0), 0.0)
    return _spread(need, half, False)


def _lift(y: np.ndarray, ground: float) -> np.ndarray:
    """How far a free foot point at height y is lifted to stay clear of the floor: 0 from FLOOR_SOFTNESS_M
    above the ground up, and a smooth (C1) lift below, to at least the ground."""
    m = FLOOR_SOFTNESS_M
    z = (y - ground) / m
    safe = ground + m * np.exp(np.minimum(z, 1.0) - 1.0)
    return np.where(z < 1.0, safe - y, 0.0)


def _turn(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """[T,3,3] the smallest rotations taking unit vectors a [T,3] onto b [T,3] (Rodrigues, vectorised;
    the identity where they agree)."""
    v = np.cross(a, b)
    c = np.einsum("ti,ti->t", a, b)
    k = np.zeros((len(a), 3, 3))
    k[:, 0, 1], k[:, 0, 2], k[:, 1, 2] = -v[:, 2], v[:, 1], -v[:, 0]
    k[:, 1, 0], k[:, 2, 0], k[:, 2, 1] = v[:, 2], -v[:, 1], v[:, 0]
    scale = 1.0 / np.maximum(1.0 + c, 1e-9)
    return np.eye(3) + k + (k @ k) * scale[:, None, None]


def _lowering_needed(hips: np.ndarray, targets: np.ndarray, reach: np.ndarray) -> np.ndarray:
    """[F] how far the root must come down for every leg to reach its target: for a hip at height y over
    a target at horizontal distance r and height yt, y - yt - sqrt(reach^2 - r^2) when positive."""
    d = targets - hips
    horiz = np.hypot(d[..., 0], d[..., 2])
    below = -d[..., 1]  # how far the target is under the hip
    room = np.sqrt(np.maximum(reach * reach - horiz * horiz, 0.0))
    need = np.where(np.linalg.norm(d, axis=-1) > reach, np.maximum(below - room, 0.0), 0.0)
    return need.max(axis=0)


def _spread(need: np.ndarray, half: int, cyclic: bool) -> np.ndarray:
    """A smooth curve at least `need` everywhere: a max filter of half-width `half`, then a raised-cosine
    window of the same half-width (each value is then a mean of maxima that all cover its frame)."""
    if not need.any() or half < 1:
        return need.copy()
    from numpy.lib.stride_tricks import sliding_window_view

    n = need.size
    pad = (lambda x: np.concatenate([x[-half:], x, x[:half]])) if cyclic else (
        lambda x: np.concatenate([np.zeros(half), x, np.zeros(half)]))
    peak = sliding_window_view(pad(need), 2 * half + 1).max(axis=1)
    w = 0.5 - 0.5 * np.cos(2 * np.pi * (np.arange(2 * half + 1) + 1) / (2 * half + 2))
    w /= w.sum()
    out = sliding_window_view(pad(peak), 2 * half + 1) @ w
    return np.maximum(out[:n], need)


def _hinge_axis(r_hip: np.ndarray, thigh: np.ndarray, shin: np.ndarray) -> np.ndarray:
    """[3] the knee's hinge axis in the thigh's frame: the mean of the hip-knee-ankle plane's normal seen
    from the thigh, weighted by how bent the knee is (for the frames where the leg is straight)."""
    n = np.cross(thigh, shin)
    local = np.einsum("fba,fb->fa", r_hip, n)  # R^T n
    axis = local.sum(axis=0)
    norm = np.linalg.norm(axis)
    return axis / norm if norm > 1e-12 else np.array([1.0, 0.0, 0.0])


def _frame(a: np.ndarray, n: np.ndarray) -> np.ndarray:
    """[T,3,3] orthonormal frames with columns a, n, a x n (a, n unit and square to each other)."""
    return np.stack([a, n, np.cross(a, n)], axis=-1)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)


def _two_bone(hip, knee, ankle, target, r_hip, r_knee, reach, hinge_local):
    """Analytic two-bone IK, vectorised over frames: new world rotations of the thigh and the shin
    ([T,3,3] each) that put the ankle at `target` (as near as the leg reaches) with the knee kept in its
    plane, and whether each frame reached."""
    thigh0, shin0 = knee - hip, ankle - knee
    l1 = np.linalg.norm(thigh0, axis=-1)
    l2 = np.linalg.norm(shin0, axis=-1)
    a1, a2 = thigh0 / l1[:, None], shin0 / l2[:, None]
    cross = np.cross(a1, a2)
    hinge = np.einsum("fab,b->fa", r_hip, hinge_local)
    # The plane's normal, taken the way the knee bends (a blend may overextend a knee: the solved knee
    # still bends forwards), leaning on the hinge axis as the leg straightens (where the plane has no
    # normal of its own), smoothly.
    side = np.where(np.einsum("ti,ti->t", cross, hinge) < 0, -1.0, 1.0)[:, None]
    n0 = _unit(side * cross + _STRAIGHT * hinge)
    n1 = _unit(n0 - np.einsum("ti,ti->t", n0, a1)[:, None] * a1)
    n2 = _unit(n0 - np.einsum("ti,ti->t", n0, a2)[:, None] * a2)
    d_vec = target - hip
    d = np.linalg.norm(d_vec, axis=-1)
    u = d_vec / np.maximum(d, 1e-12)[:, None]
    reached = d <= reach * (1 + 1e-9)
    d = np.clip(d, np.abs(l1 - l2) + 1e-6, reach)
    n_new = _unit(n0 - np.einsum("ti,ti->t", n0, u)[:, None] * u)
    v = np.cross(u, n_new)
    cos_a = np.clip((l1 * l1 + d * d - l2 * l2) / (2.0 * l1 * d), -1.0, 1.0)
    sin_a = np.sqrt(1.0 - cos_a * cos_a)
    b1 = cos_a[:, None] * u + sin_a[:, None] * v  # the new thigh direction
    b2 = _unit(d[:, None] * u - l1[:, None] * b1)  # the new shin direction
    q1 = _frame(b1, n_new) @ np.swapaxes(_frame(a1, n1), -1, -2)
    q2 = _frame(b2, n_new) @ np.swapaxes(_frame(a2, n2), -1, -2)
    return q1 @ r_hip, q2 @ r_knee, reached

"""Retargeting: any motion onto any skeleton, through bone directions in a common world frame.

    out = retarget(source_motion, target_rest, {"Hips": "Hips", "UpperLeg_L": "LeftHip", ...})

Rest poses do not matter, local joint axes do not matter: nothing is copied joint angle for joint angle.
For a target joint j mapped to source joint s, a *bone* is j and its nearest mapped descendant c (its
source counterpart the segment from s to c's source joint, however many unmapped joints lie between).

1. Reference poses. Of the source's rest pose and a few of its frames, and the target's rest pose and
   a few of its frames (a BVH or capture target has a performance), the pair whose bone directions
   agree best once one rotation G aligns them is the pair of poses in which both figures stand alike
   (a Bandai figure, whose zero pose lies on its side with its legs along the spine, is compared in
   one of its walking frames). In it the target is aimed bone by bone onto the source (below), its
   joints top down, each keeping its reference rotation relative to its parent until aimed; that
   fixes, per mapped joint, the constant rotation A_j from the source joint's frame to the target's.
2. Every frame, every mapped joint, top down and vectorised over frames: its world rotation starts as
   the source joint's times A_j (so twist about the bone follows the source's own frame), then turns by
   the smallest rotation that lays its primary bone (the one that continues the chain, or at the hips
   the spine) along the source's world direction exactly; where it has more bones (hips: legs; chest:
   collar bones) it then twists about that bone to lay the others as close as the two rigs' shapes
   allow. Unmapped joints keep their reference rotation relative to their parent; a mapped joint with
   no bone keeps the source's frame times A_j.
3. Proportions: the target's bones keep their own lengths; the joint mapped to the source's travelling
   root (the first joint whose translation moves) is placed at the source's world position times the
   leg ratio (target hip-knee-ankle length / source's), so root travel and height scale with the legs.

Onto its own skeleton with the identity map the result is the input (to rounding). Cost: forward
kinematics of the source, then a few quaternion products per joint over all frames (no Python loop
over frames).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from impress.characters.matching import find_body
from impress.errors import InputError
from impress.motion import Motion, Skeleton
from impress.rotations import (
    matrix_from_quat,
    qbetween_planes,
    qconj_planes,
    qmul_planes,
    qrotate_planes,
    quat_from_matrix,
)

REFERENCE_FRAMES = 8  # frames of each performance tried as reference poses, besides the rest pose


@dataclass
class Plan:
    """What retargeting source -> target needs beyond the frames: which joints, which bones, the reference
    alignment. bones: (target joint, target child, source joint, source child) index tuples; primary:
    target joint -> index into bones of its primary bone; reference: which poses were paired."""

    mapping: dict[str, str]
    pairs: dict[int, int]
    bones: list[tuple[int, int, int, int]]
    primary: dict[int, int]
    secondary: dict[int, list[int]]
    local_vec: np.ndarray  # [B,3] target bone vectors in their joint's frame (reference pose, metres)
    carried: dict[int, int]  # target joint -> source joint whose translation animation it carries
    align: dict[int, np.ndarray]  # target joint -> A_j [3,3]
    ref_local: np.ndarray  # [J,3,3] target reference pose local rotations
    root: int  # the target joint placed by the source's travelling root
    root_source: int
    leg_ratio: float
    reference: dict = field(default_factory=dict)


def _fk(skeleton: Skeleton, rot: np.ndarray, trans: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World rotations [...,J,3,3] and positions [...,J,3] from local rotation matrices and translations."""
    wr, wp = np.empty_like(rot), np.empty_like(trans)
    for j, p in enumerate(skeleton.parents):
        if p < 0:
            wr[..., j, :, :], wp[..., j, :] = rot[..., j, :, :], trans[..., j, :]
        else:
            wr[..., j, :, :] = wr[..., p, :, :] @ rot[..., j, :, :]
            wp[..., j, :] = wp[..., p, :] + np.einsum("...ab,...b->...a", wr[..., p, :, :], trans[..., j, :])
    return wr, wp


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-300)


def _turn(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """[...,3,3] smallest rotations taking unit vectors a onto unit vectors b (a half turn about an axis
    square to a where b = -a)."""
    c = np.sum(a * b, axis=-1)
    axis = np.cross(a, b)
    q = np.concatenate([axis, (1.0 + c)[..., None]], axis=-1)
    flip = c < -1.0 + 1e-10
    if np.any(flip):
        helper = np.where(np.abs(a[..., :1]) < 0.9, [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
        perp = _unit(np.cross(a, helper))
        q = np.where(flip[..., None], np.concatenate([perp, np.zeros(c.shape + (1,))], axis=-1), q)
    return matrix_from_quat(q)


def _about(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """[...,3,3] rotations by angle [...] about unit axis [...,3]."""
    half = 0.5 * angle
    return matrix_from_quat(np.concatenate([axis * np.sin(half)[..., None], np.cos(half)[..., None]], axis=-1))


def aim(start: np.ndarray, primary: np.ndarray, target: np.ndarray, others: np.ndarray | None = None,
        other_targets: np.ndarray | None = None) -> np.ndarray:
    """Rotations [...,3,3]: `start` [...,3,3] turned the least so that start @ primary [3] points along
    target [...,3], then twisted about it to lay start @ others [n,3] nearest to other_targets [...,n,3]
    (least squares in the plane square to the primary bone)."""
    r = _turn(_unit(start @ primary), _unit(target)) @ start
    if others is None or len(others) == 0:
        return r
    u = _unit(target)[..., None, :]  # [...,1,3]
    x = np.einsum("...ab,nb->...na", r, others)
    y = other_targets
    x = x - np.sum(x * u, axis=-1, keepdims=True) * u
    y = y - np.sum(y * u, axis=-1, keepdims=True) * u
    sin = np.sum(np.cross(x, y) * u, axis=(-1, -2))
    cos = np.sum(x * y, axis=(-1, -2))
    return _about(u[..., 0, :], np.arctan2(sin, cos)) @ r


def _kabsch(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The rotation R minimising sum |R a_i - b_i|^2 (a, b [n,3])."""
    h = a.T @ b
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(vt.T @ u.T)) or 1.0
    return vt.T @ np.diag([1.0, 1.0, d]) @ u.T


def _angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.arccos(np.clip(np.sum(_unit(a) * _unit(b), axis=-1), -1.0, 1.0))


def travelling_root(motion: Motion) -> int:
    """The first joint whose local translation moves (Bandai: Hips, not joint_Root), else joint 0."""
    moving = np.flatnonzero(np.ptp(motion.translations, axis=0).max(axis=-1) > 1e-6)
    return int(moving[0]) if moving.size else 0


def _candidates(motion: Motion, rest: Motion | None, count: int) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """(label, local rotation matrices [J,3,3], translations [J,3]) of the poses tried as references."""
    out = []
    if rest is not None:
        out.append(("rest", matrix_from_quat(rest.rotations[0]), rest.translations[0]))
    if motion is not None and motion.num_frames:
        frames = np.unique(np.linspace(0, motion.num_frames - 1, min(count, motion.num_frames)).astype(int))
        for f in frames:
            out.append((f"frame {int(f)}", matrix_from_quat(motion.rotations[f]), motion.translations[f]))
    return out


def plan(source: Motion, target_rest: Motion, mapping: dict[str, str], *, source_rest: Motion | None = None,
         target_motion: Motion | None = None) -> Plan:
    """Prepare retargeting `source`'s skeleton onto `target_rest`'s (a one-frame rest pose) through
    `mapping` {target joint: source joint}; `source_rest` (default the zero pose) and `target_motion`
    (frames of a target that has a performance) add reference pose candidates."""
    tsk, ssk = target_rest.skeleton, source.skeleton
    pairs: dict[int, int] = {}
    for tname, sname in mapping.items():
        try:
            pairs[tsk.index(tname)] = ssk.index(sname)
        except KeyError as exc:
            raise InputError(f"joint map: {exc.args[0]}") from None
    if not pairs:
        raise InputError("the joint map pairs no joints")
    # Bones: each mapped target joint and its nearest mapped descendants.
    bones: list[tuple[int, int, int, int]] = []
    stack = [(c, j) for j in pairs for c in tsk.children(j)]
    while stack:
        c, j = stack.pop()
        if c in pairs:
            bones.append((j, int(c), pairs[j], pairs[c]))
        else:
            stack.extend((int(g), j) for g in tsk.children(c))
    # A bone needs a length on both sides and, in the source, a constant one (not a translation channel).
    sub = np.unique(np.linspace(0, source.num_frames - 1, min(source.num_frames, 600)).astype(int))
    _, spos_all = _fk(ssk, matrix_from_quat(source.rotations[sub]), source.translations[sub])
    seg = np.stack([np.linalg.norm(spos_all[:, sc] - spos_all[:, sj], axis=-1) for _, _, sj, sc in bones], axis=1) \
        if bones else np.zeros((len(sub), 0))
    _, rest_tp = _fk(tsk, matrix_from_quat(target_rest.rotations[0]), target_rest.translations[0])
    scale_t = max(float(np.ptp(rest_tp, axis=0).max()), 1e-6)
    scale_s = max(float(np.ptp(spos_all[0], axis=0).max()), 1e-6)
    keep = []
    for b, (tj, tc, _sj, _sc) in enumerate(bones):
        mean = float(seg[:, b].mean())
        ok_s = mean > 1e-3 * scale_s and float(np.ptp(seg[:, b])) <= 0.25 * mean  # not a travelling translation
        ok_t = np.linalg.norm(rest_tp[tc] - rest_tp[tj]) > 1e-3 * scale_t
        if ok_s and ok_t:
            keep.append(bones[b])
    bones = sorted(keep)

    # Reference poses: the candidate pair whose bone directions agree best after one rotation. A source
    # on the target's own skeleton has the target's rest pose.
    if source_rest is None and ssk.same_topology(tsk) and np.allclose(ssk.offsets, tsk.offsets, atol=1e-9):
        source_rest = target_rest
    s_cands = _candidates(source, source_rest if source_rest is not None else _zero(ssk), REFERENCE_FRAMES)
    t_cands = _candidates(target_motion, target_rest, REFERENCE_FRAMES)
    s_world = [_fk(ssk, r, t) for _, r, t in s_cands]
    t_world = [_fk(tsk, r, tsk.offsets) for _, r, _ in t_cands]  # the target keeps its own bone lengths
    best = None
    for si, (_, sp) in enumerate(s_world):
        sd = _unit(np.array([sp[sc] - sp[sj] for _, _, sj, sc in bones]).reshape(-1, 3))
        for ti, (_, tp) in enumerate(t_world):
            td = _unit(np.array([tp[tc] - tp[tj] for tj, tc, _, _ in bones]).reshape(-1, 3))
            g = _kabsch(td, sd) if len(bones) >= 2 else np.eye(3)
            score = float(_angle(td @ g.T, sd).mean()) if len(bones) else 0.0
            if best is None or score < best[0] - 1e-9:
                best = (score, si, ti, g)
    score, si, ti, g = best
    s_ref_rot, s_ref_pos = s_world[si]
    ref_local = t_cands[ti][1]
    t_ref_rot, t_ref_pos = t_world[ti]

    # Bone vectors in their target joint's frame, in the reference pose (unmapped joints between keep it).
    local_vec = np.array([t_ref_rot[tj].T @ (t_ref_pos[tc] - t_ref_pos[tj]) for tj, tc, _, _ in bones]).reshape(-1, 3)
    by_joint: dict[int, list[int]] = {}
    for b, (tj, _, _, _) in enumerate(bones):
        by_joint.setdefault(tj, []).append(b)
    primary, secondary = {}, {}
    size = _subtree_sizes(tsk)
    for tj, bs in by_joint.items():
        p = int(tsk.parents[tj])
        incoming = None
        while p >= 0 and incoming is None:
            if p in pairs:
                incoming = t_ref_pos[tj] - t_ref_pos[p]
            p = int(tsk.parents[p])
        if incoming is not None and np.linalg.norm(incoming) > 1e-9 and len(bs) > 1:
            dirs = [t_ref_pos[bones[b][1]] - t_ref_pos[tj] for b in bs]
            first = max(bs, key=lambda b: float(np.dot(_unit(dirs[bs.index(b)]), _unit(incoming))))
        else:
            first = max(bs, key=lambda b: (size[bones[b][1]], -b))
        primary[tj] = first
        secondary[tj] = [b for b in bs if b != first]

    # Aim the target's reference pose onto the source's, top down: A_j = R_s^T W_j.
    align: dict[int, np.ndarray] = {}
    world = np.empty((tsk.num_joints, 3, 3))
    for j, p in enumerate(tsk.parents):
        carried = g @ t_ref_rot[j] if p < 0 else world[p] @ ref_local[j]
        if j in primary:
            bp = bones[primary[j]]
            sec = secondary[j]
            world[j] = aim(carried, local_vec[primary[j]], s_ref_pos[bp[3]] - s_ref_pos[bp[2]],
                           local_vec[sec] if sec else None,
                           np.array([s_ref_pos[bones[b][3]] - s_ref_pos[bones[b][2]] for b in sec]) if sec else None)
        else:
            world[j] = carried
        if j in pairs:
            align[j] = s_ref_rot[pairs[j]].T @ world[j]

    # The joint that travels, and the leg ratio.
    src_root = travelling_root(source)
    inverse = {s: t for t, s in pairs.items()}
    root = inverse.get(src_root)
    if root is None:  # the source's travelling root is not mapped: its nearest mapped descendant
        tops = [t for t in pairs if not _has_mapped_ancestor(tsk, t, pairs)]
        root = min(tops)
    ratio = leg_ratio(tsk, t_ref_pos, ssk, s_ref_pos, pairs)
    reference = {"source": s_cands[si][0], "target": t_cands[ti][0], "mean_angle_deg": round(np.degrees(score), 3)}
    # Translation animation of joints whose parent maps to the source joint's parent (a shrug, a stretch):
    # carried over, turned into the target parent's frame and scaled with the legs.
    carry = {tc: sc for tc, sc in pairs.items() if tc != root and tsk.parents[tc] in pairs
             and pairs[int(tsk.parents[tc])] == int(ssk.parents[sc])}
    return Plan(dict(mapping), pairs, bones, primary, secondary, local_vec, carry, align, ref_local, root,
                pairs[root], ratio, reference)


def _zero(skeleton: Skeleton) -> Motion:
    from impress.characters.model import rest_pose

    return rest_pose(skeleton)


def _subtree_sizes(sk: Skeleton) -> np.ndarray:
    size = np.ones(sk.num_joints, dtype=np.int64)
    for j in range(sk.num_joints - 1, -1, -1):
        if sk.parents[j] >= 0:
            size[sk.parents[j]] += size[j]
    return size


def _has_mapped_ancestor(sk: Skeleton, j: int, pairs: dict[int, int]) -> bool:
    p = int(sk.parents[j])
    while p >= 0:
        if p in pairs:
            return True
        p = int(sk.parents[p])
    return False


def leg_ratio(target: Skeleton, target_pos: np.ndarray, source: Skeleton, source_pos: np.ndarray,
              pairs: dict[int, int]) -> float:
    """Target leg length / source leg length (hip-knee-ankle, both sides' mean); where either rig has
    no legs to find, the ratio of the mapped bones' total lengths."""
    lt, ls = find_body(target, target_pos).leg_length(target_pos), find_body(source, source_pos).leg_length(
        source_pos)
    if lt and ls:
        return lt / ls
    tot_t = tot_s = 0.0
    for t, s in pairs.items():
        p = int(target.parents[t])
        while p >= 0 and p not in pairs:
            p = int(target.parents[p])
        if p >= 0:
            tot_t += float(np.linalg.norm(target_pos[t] - target_pos[p]))
            tot_s += float(np.linalg.norm(source_pos[s] - source_pos[pairs[p]]))
    return tot_t / tot_s if tot_t > 0 and tot_s > 0 else 1.0


def retarget(source: Motion, target_rest: Motion, mapping: dict[str, str], *, source_rest: Motion | None = None,
             target_motion: Motion | None = None, prepared: Plan | None = None) -> Motion:
    """`source` played by the skeleton of `target_rest` (see the module docstring); the result has the
    source's frame rate and frames, the target's skeleton and bone lengths."""
    pl = prepared or plan(source, target_rest, mapping, source_rest=source_rest, target_motion=target_motion)
    tsk, ssk = target_rest.skeleton, source.skeleton
    f, jt = source.num_frames, tsk.num_joints
    # Source forward kinematics on component planes: quaternions [J,4,F], positions [J,3,F].
    sq = np.ascontiguousarray(source.rotations.transpose(1, 2, 0))  # unit quaternions, as every reader gives
    st = np.ascontiguousarray(source.translations.transpose(1, 2, 0))
    swq, swp = np.empty_like(sq), np.empty_like(st)
    for j, p in enumerate(ssk.parents):
        if p < 0:
            swq[j], swp[j] = sq[j], st[j]
        else:
            swq[j] = qmul_planes(swq[p], sq[j])
            swp[j] = swp[p] + qrotate_planes(swq[p], st[j])
    ref_q = quat_from_matrix(pl.ref_local)[:, :, None]  # [J,4,1]
    align = {j: quat_from_matrix(a)[:, None] for j, a in pl.align.items()}
    # Carried translation animation: (source translation - source offset), in the target parent's frame.
    delta = {}
    for tc, sc in pl.carried.items():
        d = st[sc] - ssk.offsets[sc][:, None]
        if np.abs(d).max() > 0.0:
            delta[tc] = pl.leg_ratio * (pl.align[int(tsk.parents[tc])].T @ d)
    vec = [pl.local_vec[b][:, None] + delta[tc] if tc in delta and tsk.parents[tc] == tj else pl.local_vec[b][:, None]
           for b, (tj, tc, _, _) in enumerate(pl.bones)]  # [3,F] or [3,1] per bone
    wq = np.empty((jt, 4, f))
    for j, p in enumerate(tsk.parents):
        if j in pl.pairs:
            r = qmul_planes(swq[pl.pairs[j]], align[j])
            if j in pl.primary:
                bone = pl.bones[pl.primary[j]]
                u = _unit_planes(swp[bone[3]] - swp[bone[2]])
                r = qmul_planes(qbetween_planes(_unit_planes(qrotate_planes(r, vec[pl.primary[j]])), u), r)
                if pl.secondary[j]:
                    sin, cos = np.zeros(f), np.zeros(f)
                    for k in pl.secondary[j]:  # twist about u laying the other bones nearest the source's
                        x = qrotate_planes(r, vec[k])
                        y = swp[pl.bones[k][3]] - swp[pl.bones[k][2]]
                        x = x - (x * u).sum(axis=0) * u
                        y = y - (y * u).sum(axis=0) * u
                        cx = x[1] * y[2] - x[2] * y[1], x[2] * y[0] - x[0] * y[2], x[0] * y[1] - x[1] * y[0]
                        sin += cx[0] * u[0] + cx[1] * u[1] + cx[2] * u[2]
                        cos += (x * y).sum(axis=0)
                    half = 0.5 * np.arctan2(sin, cos)
                    r = qmul_planes(np.concatenate([u * np.sin(half), np.cos(half)[None]]), r)
            wq[j] = r
        elif p < 0:
            wq[j] = np.broadcast_to(ref_q[j], (4, f))
        else:
            wq[j] = qmul_planes(wq[p], ref_q[j])
    lq = np.empty_like(wq)
    for j, p in enumerate(tsk.parents):
        lq[j] = wq[j] if p < 0 else qmul_planes(qconj_planes(wq[p]), wq[j])
    lq *= np.where(lq[:, 3:4] < 0, -1.0, 1.0)  # w >= 0, as capture layers store them
    rotations = np.ascontiguousarray(lq.transpose(2, 0, 1))
    translations = np.broadcast_to(tsk.offsets, (f, jt, 3)).copy()
    for tc, d in delta.items():
        translations[:, tc] += d.T
    # Place the travelling joint: the source's world position times the leg ratio, in its parent's frame.
    target_pos = pl.leg_ratio * swp[pl.root_source]
    p = int(tsk.parents[pl.root])
    if p < 0:
        translations[:, pl.root] = target_pos.T
    else:
        chain = []
        k = p
        while k >= 0:
            chain.append(k)
            k = int(tsk.parents[k])
        pos = translations[:, chain[-1]].T
        for a, b in zip(reversed(chain[1:]), reversed(chain[:-1]), strict=True):
            pos = pos + qrotate_planes(wq[a], translations[:, b].T)
        translations[:, pl.root] = qrotate_planes(qconj_planes(wq[p]), target_pos - pos).T
    meta = {k: v for k, v in source.metadata.items() if k in ("source", "units", "impression", "animation")}
    meta.update({"retargeted_from": str(source.metadata.get("source", "")), "leg_ratio": round(pl.leg_ratio, 6),
                 "reference_poses": f"source {pl.reference['source']}, target {pl.reference['target']}"})
    return Motion(tsk, source.fps, translations, rotations, metadata=meta)


def _unit_planes(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.sqrt((v * v).sum(axis=0)), 1e-300)


def bone_directions(motion: Motion, bones: list[tuple[int, int]]) -> np.ndarray:
    """[F,B,3] world unit directions of (joint, child) bones in every frame."""
    _, pos = _fk(motion.skeleton, matrix_from_quat(motion.rotations), motion.translations)
    return _unit(np.stack([pos[:, c] - pos[:, j] for j, c in bones], axis=1))


__all__ = ["Plan", "aim", "bone_directions", "leg_ratio", "plan", "retarget", "travelling_root"]


def moving_joints(motion: Motion, degrees: float = 1.0) -> np.ndarray:
    """[J] bool: joints whose local rotation turns by more than `degrees` over the motion, and the
    travelling root: the joints a retargeted stand-in must drive."""
    q = motion.rotations
    ref = q[:1]
    dots = np.abs(np.sum(q * ref, axis=-1))
    turned = np.degrees(2 * np.arccos(np.clip(dots, -1.0, 1.0))).max(axis=0) > degrees
    turned[travelling_root(motion)] = True
    return turned


def conform(source: Motion, standard: Motion, mapping: dict[str, str] | None = None,
            standard_rest: Motion | None = None,
            source_rest: Motion | None = None) -> tuple[Motion | None, dict[str, str], list[str]]:
    """`source` retargeted onto `standard`'s skeleton (for blending the two): through `mapping`, or the
    automatic match. Returns (motion, the map used, the standard's moving joints the map leaves out);
    the motion is None when any are left out (a blend with them standing still would be wrong)."""
    from impress.characters.matching import match_joints

    if mapping is None:
        mapping = match_joints(standard.skeleton, source.skeleton, standard.world_positions()[0],
                               source.world_positions()[0])
    moving = moving_joints(standard)
    missing = [n for i, n in enumerate(standard.skeleton.names) if moving[i] and n not in mapping]
    if missing:
        return None, mapping, missing
    rest = standard_rest if standard_rest is not None else _zero(standard.skeleton)
    out = retarget(source, rest, mapping, source_rest=source_rest, target_motion=standard)
    return out, mapping, []

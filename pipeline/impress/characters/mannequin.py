"""A mannequin for any skeleton: a smooth-skinned body of capsules, so every library can render as
bodies even without an artist's mesh.

Each bone (a joint to its child, or to its end site) is dressed in a capsule sized to the body part it
is (find_body: a thick torso, tapered thighs and upper arms, a round head, flat feet), or, on a rig
with no body parts to find, sized to the bone as the review's capsule figure is. Weights are smooth
across joints: a capsule follows its bone, and within a quarter of its length of the next joint it
blends towards that joint's bone, half and half at the joint itself, where the neighbouring capsule
blends back the same way, so elbows and knees bend without cracks. Branch joints (hips, chest) get a
ball as wide as the capsules that meet there.

The mesh is built in the skeleton's rest pose, whatever it is (a Bandai figure's lies on its side):
capsules follow the bones, nothing assumes a standing figure.
"""

from __future__ import annotations

import numpy as np

from impress.characters.matching import find_body
from impress.characters.model import Character, CharacterMesh, Material
from impress.motion import Motion

MANNEQUIN_RGB = (0.72, 0.64, 0.56, 1.0)
RINGS, SIDES = 10, 16

# Capsule radii by body part, in metres for a 1.7 m figure: (at the joint, at the child).
_RADII = {
    "hips": (0.11, 0.10), "spine": (0.10, 0.105), "chest": (0.11, 0.07), "neck": (0.045, 0.045),
    "head": (0.095, 0.095), "shoulder": (0.045, 0.05), "upper_arm": (0.048, 0.038),
    "lower_arm": (0.037, 0.028), "hand": (0.03, 0.022), "upper_leg": (0.075, 0.052),
    "lower_leg": (0.05, 0.035), "foot": (0.04, 0.03), "toes": (0.028, 0.022), "pelvis": (0.07, 0.065),
}


def _role_of(body_roles: dict[str, int], spine: set[int], neck: set[int]) -> dict[int, str]:
    out = {}
    for role, j in body_roles.items():
        base = role[:-2] if role[-2:] in ("_L", "_R") else role
        out.setdefault(j, base.split("_")[0] if base.split("_")[0] in ("thumb", "index", "middle", "ring", "pinky")
                       else base)
    for j in spine:
        out.setdefault(j, "spine")
    for j in neck:
        out.setdefault(j, "neck")
    return out


def _capsule(a: np.ndarray, b: np.ndarray, ra: float, rb: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A capsule from a to b (radii ra, rb) as (points [P,3], triangles [T,3], t [P]: 0 at a .. 1 at b,
    below 0 / above 1 on the caps)."""
    axis = b - a
    length = float(np.linalg.norm(axis))
    z = axis / length
    helper = np.array([0.0, 1.0, 0.0]) if abs(z[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    # Profile: a hemisphere at a, the tapered tube, a hemisphere at b (latitudes from -pi/2 to pi/2).
    cap = 5
    lat_a = np.linspace(-np.pi / 2, 0, cap, endpoint=False)
    lat_b = np.linspace(0, np.pi / 2, cap)
    along = np.linspace(0, 1, RINGS)
    prof_t, prof_r, prof_z = [], [], []
    for lat in lat_a[1:]:
        prof_t.append(np.sin(lat) * ra / length)
        prof_r.append(np.cos(lat) * ra)
        prof_z.append(np.sin(lat) * ra)
    for t in along:
        prof_t.append(t)
        prof_r.append(ra + (rb - ra) * t)
        prof_z.append(t * length)
    for lat in lat_b[1:-1]:
        prof_t.append(1 + np.sin(lat) * rb / length)
        prof_r.append(np.cos(lat) * rb)
        prof_z.append(length + np.sin(lat) * rb)
    prof_t, prof_r, prof_z = np.array(prof_t), np.array(prof_r), np.array(prof_z)
    ang = np.linspace(0, 2 * np.pi, SIDES, endpoint=False)
    ring = np.cos(ang)[:, None] * x + np.sin(ang)[:, None] * y  # [S,3]
    pts = a + prof_z[:, None, None] * z + prof_r[:, None, None] * ring[None]  # [R,S,3]
    pts = pts.reshape(-1, 3)
    n_r = len(prof_t)
    tips = np.array([a - ra * z, b + rb * z])
    points = np.concatenate([pts, tips])
    t = np.concatenate([np.repeat(prof_t, SIDES), [-ra / length, 1 + rb / length]])
    idx = np.arange(n_r * SIDES).reshape(n_r, SIDES)
    nxt = np.roll(idx, -1, axis=1)
    quads = np.stack([idx[:-1], idx[1:], nxt[1:], nxt[:-1]], axis=-1).reshape(-1, 4)
    tris = np.concatenate([quads[:, [0, 2, 1]], quads[:, [0, 3, 2]]])
    bottom, top = n_r * SIDES, n_r * SIDES + 1
    fan_a = np.stack([np.full(SIDES, bottom), nxt[0], idx[0]], axis=1)
    fan_b = np.stack([np.full(SIDES, top), idx[-1], nxt[-1]], axis=1)
    return points, np.concatenate([tris, fan_a, fan_b]), t


def _ball(c: np.ndarray, r: float) -> tuple[np.ndarray, np.ndarray]:
    lat = np.linspace(-np.pi / 2, np.pi / 2, 9)[1:-1]
    ang = np.linspace(0, 2 * np.pi, SIDES, endpoint=False)
    pts = np.stack([np.cos(lat)[:, None] * np.cos(ang), np.sin(lat)[:, None] + 0 * ang,
                    np.cos(lat)[:, None] * np.sin(ang)], axis=-1).reshape(-1, 3)
    points = np.concatenate([pts, [[0, -1, 0], [0, 1, 0]]]) * r + c
    n = len(lat)
    idx = np.arange(n * SIDES).reshape(n, SIDES)
    nxt = np.roll(idx, -1, axis=1)
    quads = np.stack([idx[:-1], idx[1:], nxt[1:], nxt[:-1]], axis=-1).reshape(-1, 4)
    tris = np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]])
    fan_a = np.stack([np.full(SIDES, n * SIDES), idx[0], nxt[0]], axis=1)
    fan_b = np.stack([np.full(SIDES, n * SIDES + 1), nxt[-1], idx[-1]], axis=1)
    return points, np.concatenate([tris, fan_a, fan_b])


def _smooth(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3 - 2 * x)


def mannequin(motion: Motion, rest_rotations: np.ndarray | None = None, name: str = "Mannequin") -> Character:
    """A Character for `motion`'s skeleton: capsules on its bones in the rest pose (`rest_rotations`
    [J,4], default the zero pose), smooth-skinned; the motion's frames tell bones (constant length)
    from translation channels (a root travelling away from a fixed parent)."""
    from impress.characters.model import rest_pose

    sk = motion.skeleton
    rest = rest_pose(sk, rest_rotations, motion.fps)
    rot, pos = rest.world_transforms()
    rot, pos = rot[0], pos[0]
    frames = motion[:: max(1, motion.num_frames // 200)]
    fpos = frames.world_positions()
    natural = fpos[0]
    body = find_body(sk, natural)
    roles = _role_of(body.roles, {j for j, _ in body.spine}, {j for j, _ in body.neck})
    height = float(np.ptp(natural[:, 1])) if np.ptp(natural[:, 1]) > 0.2 * np.ptp(natural, axis=0).max() else float(
        np.ptp(natural, axis=0).max())
    s = max(height, 1e-3) / 1.7
    segments: list[tuple[int, int | None, np.ndarray, np.ndarray]] = []  # (joint, child or None, a, b)
    for c, p in enumerate(sk.parents):
        if p < 0:
            continue
        length = np.linalg.norm(fpos[:, c] - fpos[:, p], axis=-1)
        mean = float(length.mean())
        if mean < 0.01 * s or float(np.ptp(length)) > 0.02 * mean:
            continue
        segments.append((int(p), c, pos[p], pos[c]))
    dressed = {seg[1] for seg in segments}
    ends = {"hand": 0.09, "toes": 0.05, "foot": 0.14, "head": 0.0}
    for j in range(sk.num_joints):  # leaves: to the end site, else on along their bone, sized to the part
        if len(sk.children(j)) or j not in dressed:
            continue
        off = sk.end_sites.get(j)
        if off is not None and np.linalg.norm(off) > 0.01 * s:
            segments.append((j, None, pos[j], pos[j] + rot[j] @ off))
            continue
        p = int(sk.parents[j])
        along = pos[j] - pos[p]
        length = ends.get(roles.get(j, ""), None)
        length = length * s if length is not None else float(np.clip(0.35 * np.linalg.norm(along), 0.03 * s,
                                                                           0.1 * s))
        if length > 0:
            segments.append((j, None, pos[j], pos[j] + length * along / max(np.linalg.norm(along), 1e-9)))
    if not segments:
        raise ValueError("the skeleton has no bones to dress")
    # Bones leaving a joint: for the blend towards the next bone at a joint.
    out_of: dict[int, list[int]] = {}
    for i, (j, _, _, _) in enumerate(segments):
        out_of.setdefault(j, []).append(i)
    head = body.roles.get("head")
    pts_all, tri_all, joint_all, weight_all = [], [], [], []
    offset = 0
    radius_at: dict[int, float] = {}
    for j, c, a, b in segments:
        role = roles.get(j)
        if role == "hips" and c is not None and roles.get(c) in ("upper_leg",):
            role = "pelvis"
        length = float(np.linalg.norm(b - a))
        if role in _RADII:
            ra, rb = (r * s for r in _RADII[role])
        else:
            ra = rb = float(np.clip(0.11 * length, 0.018 * s, 0.042 * s))
        ra, rb = min(ra, 0.6 * length + 0.02 * s), min(rb, 0.6 * length + 0.02 * s)
        if j == head and c is None and role == "head":
            continue  # the head gets a ball below
        pts, tris, t = _capsule(a, b, ra, rb)
        radius_at[j] = max(radius_at.get(j, 0.0), ra)
        # Weights: the bone's joint, blending to the child's bone near the child, and to the parent's
        # bone near its own start (the parent's capsule blends back symmetrically).
        w_next = 0.5 * _smooth((t - 0.75) / 0.25) if c is not None and c in out_of else np.zeros_like(t)
        p = int(sk.parents[j])
        w_prev = 0.5 * _smooth((0.25 - t) / 0.25) if p >= 0 and any(
            seg[1] == j for seg in segments) else np.zeros_like(t)
        w_self = 1.0 - w_next - w_prev
        jj = np.stack([np.full(len(t), j), np.full(len(t), c if c is not None else j), np.full(len(t), max(p, 0))], 1)
        ww = np.stack([w_self, w_next, w_prev], axis=1)
        pts_all.append(pts)
        tri_all.append(tris + offset)
        joint_all.append(jj)
        weight_all.append(ww)
        offset += len(pts)
    balls = [(j, radius_at[j] * 1.05, pos[j]) for j in out_of if len(out_of[j]) >= 2 and j in radius_at]
    if head is not None:
        up = pos[head] - pos[int(sk.parents[head])] if sk.parents[head] >= 0 else rot[head][:, 1]
        up = up / max(np.linalg.norm(up), 1e-9)
        balls.append((head, 0.105 * s, pos[head] + 0.06 * s * up))
    for j, r, centre in balls:
        pts, tris = _ball(centre, r)
        pts_all.append(pts)
        tri_all.append(tris + offset)
        joint_all.append(np.full((len(pts), 3), j))
        weight_all.append(np.tile([1.0, 0.0, 0.0], (len(pts), 1)))
        offset += len(pts)
    points = np.concatenate(pts_all)
    faces = np.concatenate(tri_all)
    joints = np.concatenate(joint_all).astype(np.int64)
    weights = np.concatenate(weight_all)
    weights /= weights.sum(axis=1, keepdims=True)
    from impress.characters.model import vertex_normals

    bind = np.zeros((sk.num_joints, 4, 4))
    bind[:, :3, :3], bind[:, :3, 3], bind[:, 3, 3] = rot, pos, 1.0
    mesh = CharacterMesh("Body", points, vertex_normals(points, faces), faces, joints, weights, None, 0)
    rest_q = rest.rotations[0]
    meta = {"source": str(motion.metadata.get("source", "")), "format": "mannequin"}
    return Character(name, sk, rest_q, bind, [mesh], [Material("Mannequin", MANNEQUIN_RGB, 0.0, 0.55)], [], meta)


__all__ = ["mannequin"]

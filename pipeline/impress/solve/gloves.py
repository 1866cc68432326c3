"""Data gloves onto finger joints under each wrist (the paper's two 18-sensor CyberGloves).

The 18 sensors of a CyberGlove record follow the 18-sensor mask of device-protocols.md section 3.3:
thumb MCP (roll), thumb PIP, thumb DIP, thumb abduction, index MCP, index PIP, middle MCP, middle PIP,
middle-index abduction, ring MCP, ring PIP, ring-middle abduction, pinky MCP, pinky PIP, pinky-ring
abduction, palm arch, wrist pitch, wrist yaw. Each finger joint below a rig's wrist turns by its flexion
sensor's angle about the hand's flexion axis (and an MCP by its abduction sensor about the palm
normal). The wrist itself comes from the body sensors, so the glove's wrist pitch/yaw and palm arch are
kept in the take but not applied (listed in the metadata as unused).

The hand frame is built from the calibration's reference pose (arms hanging, palms facing the thighs):
the long axis runs along the forearm (elbow -> wrist), the thumb points forward (+Z), the palm faces the
body's midline. Finger bone lengths are a typical adult hand's, scaled by the fitted forearm length.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from impress.formats.rig import Rig
from impress.formats.take import GLOVE_SENSORS, Take
from impress.motion import Motion, Skeleton
from impress.rotations import qexp, qmul

# name, parent (None = the wrist), offset (along, thumb side, palmar) m, flexion sensor, abduction sensor, sign
FINGERS: tuple[tuple[str, str | None, tuple[float, float, float], int, int | None, float], ...] = (
    ("thumb_cmc", None, (0.025, 0.020, 0.010), 0, 3, 1.0),
    ("thumb_mcp", "thumb_cmc", (0.030, 0.025, 0.0), 1, None, 0.0),
    ("thumb_ip", "thumb_mcp", (0.022, 0.015, 0.0), 2, None, 0.0),
    ("index_mcp", None, (0.090, 0.025, 0.0), 4, 8, 1.0),
    ("index_pip", "index_mcp", (0.045, 0.0, 0.0), 5, None, 0.0),
    ("middle_mcp", None, (0.092, 0.005, 0.0), 6, None, 0.0),
    ("middle_pip", "middle_mcp", (0.050, 0.0, 0.0), 7, None, 0.0),
    ("ring_mcp", None, (0.088, -0.015, 0.0), 9, 11, -1.0),
    ("ring_pip", "ring_mcp", (0.045, 0.0, 0.0), 10, None, 0.0),
    ("pinky_mcp", None, (0.080, -0.033, 0.0), 12, 14, -1.0),
    ("pinky_pip", "pinky_mcp", (0.035, 0.0, 0.0), 13, None, 0.0),
)
UNUSED_SENSORS = (15, 16, 17)  # palm arch, wrist pitch, wrist yaw
TYPICAL_FOREARM = 0.25  # metres, the hand dimensions above are for this forearm length


def hand_axes(forearm: np.ndarray, side: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(along, thumb side, palmar) unit vectors of a hand in the reference pose, from the forearm's bone
    vector (elbow -> wrist) in the hand's segment frame."""
    u = forearm / max(np.linalg.norm(forearm), 1e-9)
    f = np.array([0.0, 0.0, 1.0]) - u * u[2]
    if np.linalg.norm(f) < 1e-6:
        f = np.array([0.0, 1.0, 0.0]) - u * u[1]
    f /= np.linalg.norm(f)
    p = np.cross(f, u) if side == "right" else np.cross(u, f)
    return u, f, p


def _nearest_axis(v: np.ndarray) -> str:
    return "XYZ"[int(np.argmax(np.abs(v)))]


def glove_on_frames(take: Take, side: str) -> np.ndarray:
    """[F,18] glove angles (radians) at the body frames' times (linear interpolation, held at the ends)."""
    glove = take.gloves[side]
    if glove.angles.shape[1] != GLOVE_SENSORS:
        raise ValueError(f"glove {side} has {glove.angles.shape[1]} sensors, expected {GLOVE_SENSORS}")
    if len(glove.time) == len(take.time) and np.allclose(glove.time, take.time):
        return glove.angles
    return np.stack([np.interp(take.time, glove.time, glove.angles[:, k]) for k in range(GLOVE_SENSORS)], axis=1)


def add_gloves(motion: Motion, take: Take, rig: Rig, cal: Mapping) -> tuple[Motion, dict]:
    """`motion` with finger joints under each gloved wrist (for the gloves present in the take)."""
    sk = motion.skeleton
    names, parents = list(sk.names), list(sk.parents)
    offsets, channels = [*sk.offsets], list(sk.channels)
    limits = None if sk.limits is None else list(sk.limits)
    trans, quats = [motion.translations], [motion.rotations]
    f = motion.num_frames
    added: dict[str, list[str]] = {}
    for side, spec in rig.gloves.items():
        if side not in take.gloves:
            continue
        wrist = sk.index(spec["wrist"])
        forearm = sk.offsets[wrist]  # elbow -> wrist, in the forearm's frame = the reference world frame
        u, fw, p = hand_axes(forearm, side)
        scale = float(spec.get("scale", np.linalg.norm(forearm) / TYPICAL_FOREARM))
        flex_axis, abd_axis = np.cross(u, p), np.cross(u, fw)
        angles = glove_on_frames(take, side)
        suffix = "_l" if side == "left" else "_r"
        added[side] = []
        for name, parent, (a, b, c), flex, abd, sign in FINGERS:
            jname = name + suffix
            names.append(jname)
            parents.append(wrist if parent is None else names.index(parent + suffix))
            offsets.append(scale * (a * u + b * fw + c * p))
            rot = qexp(angles[:, flex, None] * flex_axis)
            ch = (f"{_nearest_axis(flex_axis)}rotation",)
            if abd is not None:
                rot = qmul(rot, qexp(sign * angles[:, abd, None] * abd_axis))
                ch = ch + (f"{_nearest_axis(abd_axis)}rotation",)
            channels.append(ch)
            if limits is not None:
                limits.append(np.full((3, 2), np.nan))
            trans.append(np.broadcast_to(offsets[-1], (f, 1, 3)))
            quats.append(rot[:, None])
            added[side].append(jname)
    if not added:
        return motion, {}
    # Depth-first (BVH declaration) order: each hand's fingers right after its wrist.
    order = _depth_first(parents)
    where = {old: new for new, old in enumerate(order)}
    new_parents = np.array([-1 if parents[k] < 0 else where[parents[k]] for k in order])
    skeleton = Skeleton([names[k] for k in order], new_parents, np.array(offsets)[order],
                        tuple(channels[k] for k in order),
                        None if limits is None else np.array(limits)[order])
    out = Motion(skeleton, motion.fps, np.concatenate(trans, axis=1)[:, order], np.concatenate(quats, axis=1)[:, order],
                 motion.metadata)
    return out, {"glove_joints": added, "glove_unused_sensors": list(UNUSED_SENSORS)}


def _depth_first(parents: list[int]) -> list[int]:
    """Joint indices depth first from the roots, children in index order."""
    kids: dict[int, list[int]] = {}
    for k, p in enumerate(parents):
        kids.setdefault(int(p), []).append(k)
    order: list[int] = []
    stack = list(reversed(kids.get(-1, [])))
    while stack:
        k = stack.pop()
        order.append(k)
        stack.extend(reversed(kids.get(k, [])))
    return order

"""Simulated magnetic capture: virtual sensors strapped onto a Motion, with a MotionStar-like noise model.

This is what the tests, the device emulators and the demo use in place of a person in a suit. A sensor
is rigidly attached to one joint's segment at a skin offset (metres, in that joint's frame) with an
optional fixed rotation (sensor frame -> joint frame). `sensor_poses` gives every sensor's pose per
frame in the transmitter frame, with the convention of the take folder: R maps sensor-frame vectors
to transmitter-frame vectors, `p_tx = position + R @ p_sensor`. `add_tracker_noise` adds white noise
whose standard deviation grows in proportion to the distance from the transmitter (the paper, section
2: "the variation changes in proportion to the distance from a magnet transmitter").
`simulate_take` does both and returns a `impress.formats.take.Take` ready for `write_take`.

Helpers to build a realistic body: `rigid_model` folds a real BVH skeleton (e.g. Bandai's 22 joints)
into a rigid model with one joint per joint centre (the 15-joint model of the paper with
`BANDAI_15`), `neutral_pose` stands it up (spine up, limbs hanging: the reference pose),
`range_of_motion` drives it through every joint's range from that pose (a calibration take), and
`strap_sensors` straps a rig's sensors on the skin where the rig TOML places them (its segments'
`on`, `toward`, `at` and radius; default: the default rig, impress.formats.rig); `simulate_body_take`
adds the rig's room sensors. Glove bytes follow the default rig's glove calibration. `multilink` is
the paper's Figure 7 test rig, and `write_demo_takes` writes a calibration take and a main take of a
BVH's performer as take folders. Everything is vectorised over frames.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.ndimage import gaussian_filter1d

from impress.capture.cyberglove import Calibration
from impress.formats.rig import Rig, default_rig
from impress.formats.take import GLOVE_SENSORS, Glove, Take
from impress.motion import Motion, Skeleton
from impress.rotations import matrix_from_euler, matrix_from_quat, qexp, quat_from_matrix, turn_matrix

# MotionStar-like noise at the reference distance: a few millimetres, a few tenths of a degree.
POSITION_SD = 0.003  # metres, at REFERENCE_DISTANCE
ROTATION_SD_DEG = 0.3  # degrees, at REFERENCE_DISTANCE
REFERENCE_DISTANCE = 1.5  # metres from the transmitter ("working range")


@dataclass(frozen=True)
class Attachment:
    """A sensor strapped to the segment moved by `joint`: `offset` [3] metres in the joint's frame, and
    `rotation` [3,3] mapping sensor-frame vectors to joint-frame vectors (None: identity)."""

    joint: str
    offset: tuple[float, float, float] | np.ndarray
    rotation: np.ndarray | None = None

    @classmethod
    def coerce(cls, value: Attachment | tuple) -> Attachment:
        if isinstance(value, Attachment):
            return value
        joint, offset, *rest = value
        return cls(joint, np.asarray(offset, dtype=np.float64), None if not rest or rest[0] is None
                   else np.asarray(rest[0], dtype=np.float64))


Attachments = Mapping[str, "Attachment | tuple"]


def _pose(transmitter: tuple[np.ndarray, np.ndarray] | None) -> tuple[np.ndarray, np.ndarray]:
    if transmitter is None:
        return np.zeros(3), np.eye(3)
    pos, rot = transmitter
    return np.asarray(pos, dtype=np.float64).reshape(3), np.asarray(rot, dtype=np.float64).reshape(3, 3)


def sensor_poses(
    motion: Motion, attachments: Attachments, transmitter: tuple[np.ndarray, np.ndarray] | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Every sensor's pose per frame in the transmitter frame: position [F,S,3] metres and rotation
    [F,S,3,3] (sensor -> transmitter). `transmitter` is its (position [3], rotation [3,3]) in the world
    (rotation maps transmitter-frame vectors to world vectors); default: at the world origin, aligned."""
    att = {name: Attachment.coerce(a) for name, a in attachments.items()}
    rot_w, pos_w = motion.world_transforms()
    idx = np.array([motion.skeleton.index(a.joint) for a in att.values()], dtype=np.int64)
    offsets = np.stack([np.asarray(a.offset, dtype=np.float64).reshape(3) for a in att.values()])
    fixed = np.stack([np.eye(3) if a.rotation is None else np.asarray(a.rotation).reshape(3, 3)
                      for a in att.values()])
    rj = rot_w[:, idx]  # [F,S,3,3]
    p_world = pos_w[:, idx] + np.einsum("fsab,sb->fsa", rj, offsets)
    r_world = np.einsum("fsab,sbc->fsac", rj, fixed)
    t_pos, t_rot = _pose(transmitter)
    position = np.einsum("ba,fsb->fsa", t_rot, p_world - t_pos)  # t_rot^T (p - t)
    rotation = np.einsum("ba,fsbc->fsac", t_rot, r_world)
    return position, rotation


def noise_scale(position: np.ndarray, reference_distance: float = REFERENCE_DISTANCE,
                min_distance: float = 0.3) -> np.ndarray:
    """[...] factor by which the noise S.D. exceeds its value at the reference distance: proportional to
    the distance from the transmitter (positions in the transmitter frame), floored at min_distance."""
    d = np.linalg.norm(position, axis=-1)
    return np.maximum(d, min_distance) / reference_distance


def add_tracker_noise(
    position: np.ndarray,
    rotation: np.ndarray,
    rng: np.random.Generator,
    *,
    position_sd: float = POSITION_SD,
    rotation_sd_deg: float = ROTATION_SD_DEG,
    reference_distance: float = REFERENCE_DISTANCE,
) -> tuple[np.ndarray, np.ndarray]:
    """Zero-mean white noise on positions [...,3] and rotations [...,3,3] (transmitter frame), S.D.
    growing in proportion to the distance from the transmitter: `position_sd` metres and
    `rotation_sd_deg` per axis at `reference_distance`. Returns new arrays."""
    scale = noise_scale(position, reference_distance)[..., None]
    noisy_pos = position + rng.standard_normal(position.shape) * position_sd * scale
    rotvec = rng.standard_normal(position.shape) * np.deg2rad(rotation_sd_deg) * scale
    delta = matrix_from_quat(qexp(rotvec))
    noisy_rot = np.einsum("...ab,...bc->...ac", delta, rotation)
    return noisy_pos, noisy_rot


def synthetic_glove_angles(num_frames: int, fps: float, seed: int = 0) -> np.ndarray:
    """[F,18] smooth, plausible finger motion in radians (flexion 0..70 deg, small abduction), for a
    simulated glove when no real glove data exists."""
    rng = np.random.default_rng(seed)
    sigma = max(fps * 0.3, 1.0)
    u = gaussian_filter1d(rng.standard_normal((num_frames, GLOVE_SENSORS)), sigma, axis=0, mode="wrap")
    u /= np.maximum(u.std(axis=0, keepdims=True), 1e-12)
    deg = 35.0 + 20.0 * np.tanh(u)  # flexion-like sensors
    abduct = np.array([3, 8, 11, 14])  # thumb abduction, middle-index, ring-middle, pinky-ring
    deg[:, abduct] = 5.0 + 5.0 * np.tanh(u[:, abduct])
    return np.deg2rad(deg)


def simulate_take(
    motion: Motion,
    attachments: Attachments,
    *,
    noise: bool = True,
    seed: int = 0,
    gloves: Mapping[str, np.ndarray | bool] | None = None,
    transmitter: tuple[np.ndarray, np.ndarray] | None = None,
    dropout: Mapping[str, tuple[int, int]] | None = None,
    device: str = "simulated MotionStar",
    **noise_kw: float,
) -> Take:
    """A take of `motion` as the virtual sensors see it (one record per motion frame, same fps).

    gloves: side ("left"/"right") -> angles [F,18] radians on the body clock, or True for synthetic
        finger motion; stored as raw bytes (the default glove calibration) and the angles they decode to.
    dropout: sensor -> (first, last) frame range (inclusive-exclusive) where the sensor is invalid; its
        samples there are NaN, as a real recorder would leave them.
    noise_kw: passed to add_tracker_noise (position_sd, rotation_sd_deg, reference_distance).
    """
    names = list(attachments)
    position, rotation = sensor_poses(motion, attachments, transmitter)
    rng = np.random.default_rng(seed)
    if noise:
        position, rotation = add_tracker_noise(position, rotation, rng, **noise_kw)
    f = motion.num_frames
    time = np.arange(f) / motion.fps
    valid = np.ones((f, len(names)), dtype=bool)
    for sensor, (a, b) in (dropout or {}).items():
        s = names.index(sensor)
        valid[a:b, s] = False
        position[a:b, s] = np.nan
        rotation[a:b, s] = np.nan
    out_gloves: dict[str, Glove] = {}
    calibration = Calibration()
    for k, (side, value) in enumerate((gloves or {}).items()):
        angles = synthetic_glove_angles(f, motion.fps, seed + 101 + k) if value is True else np.asarray(value)
        if angles.shape != (f, GLOVE_SENSORS):
            raise ValueError(f"glove {side}: angles must be [{f},{GLOVE_SENSORS}], got {angles.shape}")
        raw = calibration.raw(angles)
        out_gloves[side] = Glove(time.copy(), raw, calibration.angles(raw))
    t_pos, t_rot = _pose(transmitter)
    info = {
        "devices": {"body": {"kind": device, "sensors": len(names), "noise": bool(noise),
                             "transmitter": {"position": t_pos.tolist(), "rotation": t_rot.tolist()}},
                    **{f"glove_{side}": {"kind": "simulated CyberGlove", "sensors": GLOVE_SENSORS}
                       for side in out_gloves}},
        "dropped": {},
        "simulated": {"seed": int(seed), "source": str(motion.metadata.get("source", ""))},
    }
    return Take(fps=motion.fps, sensors=names, time=time, position=position, rotation=rotation,
                valid=valid, gloves=out_gloves, info=info)


# ---- building a body to simulate ------------------------------------------------------------------

# The paper's 15-joint model on a Bandai (22-joint) skeleton: model joint -> (its parent model joint,
# the source joint at the joint centre, the source joint whose orientation the model segment takes).
BANDAI_15: dict[str, tuple[str | None, str, str]] = {
    "pelvis": (None, "Hips", "Hips"),
    "backbone": ("pelvis", "Spine", "Chest"),
    "neck": ("backbone", "Neck", "Head"),
    "shoulder_l": ("backbone", "UpperArm_L", "UpperArm_L"),
    "elbow_l": ("shoulder_l", "LowerArm_L", "LowerArm_L"),
    "wrist_l": ("elbow_l", "Hand_L", "Hand_L"),
    "shoulder_r": ("backbone", "UpperArm_R", "UpperArm_R"),
    "elbow_r": ("shoulder_r", "LowerArm_R", "LowerArm_R"),
    "wrist_r": ("elbow_r", "Hand_R", "Hand_R"),
    "hip_l": ("pelvis", "UpperLeg_L", "UpperLeg_L"),
    "knee_l": ("hip_l", "LowerLeg_L", "LowerLeg_L"),
    "ankle_l": ("knee_l", "Foot_L", "Foot_L"),
    "hip_r": ("pelvis", "UpperLeg_R", "UpperLeg_R"),
    "knee_r": ("hip_r", "LowerLeg_R", "LowerLeg_R"),
    "ankle_r": ("knee_r", "Foot_R", "Foot_R"),
}

def rigid_model(motion: Motion, model: Mapping[str, tuple[str | None, str, str]] = BANDAI_15,
                reference_frame: int = 0) -> Motion:
    """Fold a source Motion into a rigid model with one joint per joint centre.

    Each model joint sits at its source joint's position and its segment takes the world orientation
    of another source joint (so a spine of several joints becomes one backbone joint, a clavicle is
    folded into the chest). Bone offsets are fixed: the source's vectors between joint centres at
    `reference_frame`, in the parent segment's frame. The result is a real articulated Motion whose
    segment orientations equal the source's; it is the ground truth a rigid-body solver can recover.
    """
    names = list(model)
    parents = np.array([-1 if model[n][0] is None else names.index(model[n][0]) for n in names])
    sk = motion.skeleton
    at = np.array([sk.index(model[n][1]) for n in names])
    ori = np.array([sk.index(model[n][2]) for n in names])
    rot_w, pos_w = motion.world_transforms()
    seg = rot_w[:, ori]  # [F,J,3,3] model segment orientations
    pos = pos_w[:, at]
    r0, p0 = seg[reference_frame], pos[reference_frame]
    offsets = np.zeros((len(names), 3))
    local = np.empty_like(seg)
    for j, p in enumerate(parents):
        if p < 0:
            offsets[j] = p0[j]
            local[:, j] = seg[:, j]
        else:
            offsets[j] = r0[p].T @ (p0[j] - p0[p])
            local[:, j] = np.swapaxes(seg[:, p], -1, -2) @ seg[:, j]
    skeleton = Skeleton(names, parents, offsets)
    quats = quat_from_matrix(local)
    meta = {**motion.metadata, "rigid_model_of": motion.metadata.get("source", motion.metadata.get("file"))}
    return Motion.from_rotations(skeleton, motion.fps, pos[:, 0], quats, metadata=meta)


# The reference pose of the 15-joint model: joint -> (the joint its bone points to, world direction).
# Segments not listed (head, hands, feet) keep their pose relative to their parent from the source.
NEUTRAL_15: dict[str, tuple[str, tuple[float, float, float]]] = {
    "pelvis": ("backbone", (0.0, 1.0, 0.0)),
    "backbone": ("neck", (0.0, 1.0, 0.0)),
    "shoulder_l": ("elbow_l", (0.0, -1.0, 0.0)),
    "elbow_l": ("wrist_l", (0.0, -1.0, 0.0)),
    "shoulder_r": ("elbow_r", (0.0, -1.0, 0.0)),
    "elbow_r": ("wrist_r", (0.0, -1.0, 0.0)),
    "hip_l": ("knee_l", (0.0, -1.0, 0.0)),
    "knee_l": ("ankle_l", (0.0, -1.0, 0.0)),
    "hip_r": ("knee_r", (0.0, -1.0, 0.0)),
    "knee_r": ("ankle_r", (0.0, -1.0, 0.0)),
}


def neutral_pose(model: Motion, targets: Mapping[str, tuple[str, tuple[float, float, float]]] = NEUTRAL_15,
                 frame: int = 0) -> Motion:
    """A one-frame Motion of `model` standing in the reference pose a calibration take starts in: spine
    up, arms and legs hanging straight down, each segment turned from its pose at `frame` by the
    smallest rotation that points its bone that way (so twist and heading are the performer's own)."""
    sk = model.skeleton
    rot_w = model.world_transforms()[0][frame]
    local0 = matrix_from_quat(model.rotations[frame])
    new_w = np.empty_like(rot_w)
    for j, p in enumerate(sk.parents):
        name = sk.names[j]
        current = rot_w[j] if p < 0 else new_w[p] @ local0[j]
        if name in targets:
            child, direction = targets[name]
            bone = current @ sk.offsets[sk.index(child)]
            target = np.asarray(direction, dtype=np.float64)
            current = turn_matrix(bone / np.linalg.norm(bone), target / np.linalg.norm(target)) @ current
        new_w[j] = current
    local = np.empty_like(new_w)
    for j, p in enumerate(sk.parents):
        local[j] = new_w[j] if p < 0 else new_w[p].T @ new_w[j]
    quats = quat_from_matrix(local)[None]
    return Motion.from_rotations(sk, model.fps, model.translations[frame:frame + 1, 0], quats,
                                 metadata={**model.metadata, "pose": "neutral"})


def range_of_motion(skeleton: Skeleton, seconds: float, fps: float = 100.0, *, seed: int = 0,
                    amplitude_deg: float | Mapping[str, tuple[float, float, float]] = 40.0,
                    period: float = 2.0, rest: Motion | None = None, hold: float = 1.0,
                    at: tuple[float, float, float] | None = None) -> Motion:
    """A calibration take: the subject stands still in the reference pose for `hold` seconds, then swings
    every joint smoothly about all its axes (band-limited random motion, correlation time about
    `period` / 4 s) while the root turns and wanders a little.

    Amplitudes are about the axes of the reference pose's world frame as the rig sees them (X lateral:
    flexion; Y up: twist of a hanging limb; Z forward): one value for every axis, or joint name ->
    (x, y, z) degrees (missing joints get 40). rest: a Motion whose first frame is the reference pose
    (else the skeleton's rest pose); at: the root position (default the reference pose's)."""
    rng = np.random.default_rng(seed)
    f, j = int(round(seconds * fps)), skeleton.num_joints
    sigma = max(fps * period / 4.0, 1.0)
    u = gaussian_filter1d(rng.standard_normal((f, j, 3)), sigma, axis=0, mode="wrap")
    u /= np.maximum(u.std(axis=0, keepdims=True), 1e-12)
    amp = np.full((j, 3), 40.0)
    if isinstance(amplitude_deg, Mapping):
        for name, a in amplitude_deg.items():
            amp[skeleton.index(name)] = a
    else:
        amp[:] = float(amplitude_deg)
    t = np.arange(f) / fps
    envelope = np.clip(t - hold, 0.0, 1.0)
    envelope = envelope * envelope * (3 - 2 * envelope)  # smoothstep from still to full swing
    rv = np.deg2rad(amp) * np.tanh(u) * envelope[:, None, None]  # bounded rotation vectors, world axes
    if rest is None:
        rest = Motion.from_rotations(skeleton, fps, skeleton.offsets[:1], np.tile([0.0, 0, 0, 1], (1, j, 1)))
    first = rest[0:1]
    w0 = first.world_transforms()[0][0]  # [J,3,3] reference segment orientations
    d = matrix_from_quat(qexp(rv))
    # A world-axis rotation D of segment k relative to its parent is W_k^T D W_k in the joint's own frame.
    local_delta = np.einsum("jba,fjbc,jcd->fjad", w0, d, w0)
    base = matrix_from_quat(first.rotations[0])
    local = np.einsum("jab,fjbc->fjac", base, local_delta)
    quats = quat_from_matrix(local)
    root0 = np.asarray(at, dtype=np.float64) if at is not None else first.translations[0, 0]
    drift = gaussian_filter1d(rng.standard_normal((f, 3)), sigma * 4, axis=0, mode="wrap")
    drift /= np.maximum(drift.std(axis=0, keepdims=True), 1e-12)
    drift -= drift[:1]
    root = root0 + 0.1 * np.tanh(drift) * np.array([1.0, 0.3, 1.0]) * envelope[:, None]
    meta = {"source": "range_of_motion", "seed": seed}
    return Motion.from_rotations(skeleton, fps, root, quats, metadata=meta)


def _body_axes(pos0: np.ndarray, skeleton: Skeleton) -> dict[str, np.ndarray]:
    """World directions of the body at one frame: left (right hip -> left hip), up (+Y), front."""
    up = np.array([0.0, 1.0, 0.0])
    try:
        left = pos0[skeleton.index("hip_l")] - pos0[skeleton.index("hip_r")]
    except KeyError:
        left = np.array([1.0, 0.0, 0.0])
    left = left - up * (left @ up)
    left /= np.linalg.norm(left)
    front = np.cross(left, up)
    return {"left": left, "right": -left, "up": up, "front": front, "back": -front}


def strap_sensors(motion: Motion, rig: Rig | None = None, frame: int = 0,
                  seed: int | None = None) -> dict[str, Attachment]:
    """Attachments for a rig's sensors strapped on the skin of `motion`'s body (a rigid model whose
    joints are the rig's, e.g. `rigid_model`), in the rig's address order.

    Each segment's sensor sits on the joint that moves the segment, `radius` metres from the bone on
    the side `on` faces at `frame` (projected square to the bone), `at` of the way to the joint
    `toward`, or `at` metres from the joint in the direction `toward` (the rig's placement). The
    sensor's z axis points out of the skin and its x axis along the bone (the rig's inward and along:
    -z and x). seed: a random twist of each sensor about its outward axis (None: none). Room sensors
    are not on the body: `simulate_body_take` adds them.
    """
    rig = default_rig() if rig is None else rig
    rng = np.random.default_rng(seed) if seed is not None else None
    rot_w, pos_w = motion.world_transforms()
    sk = motion.skeleton
    axes = {**_body_axes(pos_w[frame], sk)}
    axes["down"] = -axes["up"]
    out: dict[str, Attachment] = {}
    for seg in rig.segments.values():
        if seg.placement is None or seg.radius is None:
            raise ValueError(f"rig {rig.name!r}: segment {seg.name!r} needs on, toward, at and a radius (or strap) "
                             "for a simulated sensor")
        joint = rig.joint_moving(seg.name).name
        toward, along, outward, radius = seg.placement.toward, seg.placement.at, seg.placement.on, seg.radius
        j = sk.index(joint)
        r = rot_w[frame, j]
        if toward in sk.names:
            bone_w = pos_w[frame, sk.index(toward)] - pos_w[frame, j]
            step = along * bone_w
        else:
            p = sk.parents[j]
            bone_w = (pos_w[frame, j] - pos_w[frame, p]) if toward == "bone" and p >= 0 else axes[toward]
            step = along * bone_w / max(np.linalg.norm(bone_w), 1e-12)
        length = np.linalg.norm(bone_w)
        b = bone_w / length if length > 1e-9 else axes["up"]
        n = axes[outward] - b * (axes[outward] @ b)
        if np.linalg.norm(n) < 1e-6:
            n = axes["front"] - b * (axes["front"] @ b)
        n /= np.linalg.norm(n)
        centre_w = step + radius * n  # from the joint, world
        x = b - n * (n @ b)
        x /= np.linalg.norm(x)
        y = np.cross(n, x)
        sensor_w = np.stack([x, y, n], axis=1)  # columns: sensor axes in world
        if rng is not None:
            sensor_w = sensor_w @ matrix_from_euler([rng.uniform(-np.pi, np.pi)], "Z", degrees=False)
        out[seg.sensor] = Attachment(joint, r.T @ centre_w, r.T @ sensor_w)
    return out


def simulate_body_take(
    motion: Motion,
    attachments: Mapping[str, Attachment] | None = None,
    *,
    rig: Rig | None = None,
    room: bool = True,
    room_position: tuple[float, float, float] = (0.0, 1.0, 1.0),
    **kw,
) -> Take:
    """simulate_take for a rigid body model (see `rigid_model`) with a rig's sensors (default: the
    default rig's; `strap_sensors(motion, rig)` unless attachments are given), plus, with `room`, the
    rig's room sensors fixed on a stand at `room_position` (world, metres; each further one 10 cm along
    +X), which see only the tracker's noise."""
    rig = default_rig() if rig is None else rig
    attachments = strap_sensors(motion, rig) if attachments is None else attachments
    take = simulate_take(motion, attachments, **kw)
    rng = np.random.default_rng(kw.get("seed", 0) + 7)
    f = take.num_frames
    t_pos, t_rot = _pose(kw.get("transmitter"))
    for i, name in enumerate(rig.room_sensors if room else ()):
        at = np.asarray(room_position, dtype=np.float64) + [0.1 * i, 0.0, 0.0]
        p = np.broadcast_to(t_rot.T @ (at - t_pos), (f, 3)).copy()
        r = np.broadcast_to(t_rot.T, (f, 3, 3)).copy()
        if kw.get("noise", True):
            noise_kw = {k: kw[k] for k in ("position_sd", "rotation_sd_deg", "reference_distance") if k in kw}
            p, r = add_tracker_noise(p, r, rng, **noise_kw)
        take.sensors.append(name)
        take.position = np.concatenate([take.position, p[:, None]], axis=1)
        take.rotation = np.concatenate([take.rotation, r[:, None]], axis=1)
        take.valid = np.concatenate([take.valid, np.ones((f, 1), dtype=bool)], axis=1)
    take.info["devices"]["body"]["sensors"] = len(take.sensors)
    return take


def multilink(
    period: float,
    seconds: float = 30.0,
    fps: float = 100.0,
    *,
    seed: int = 0,
    amplitude_deg: float = 60.0,
    wander: float = 0.003,
    sensor_range: float = 0.211,
    base: tuple[float, float, float] = (0.0, 1.0, 1.0),
) -> tuple[Motion, dict[str, Attachment]]:
    """The paper's Figure 7 test rig: a two-link "Multilink" whose two ball joints both swing in every
    direction (band-limited random motion, correlation time about `period` / 4 s: "quick" or "slow"),
    sensor A on the first link and sensor B on the second, each `sensor_range` metres from the middle
    joint's centre. As in a real linkage, that centre wanders by up to `wander` metres with the pose.
    Returns the Motion (joints base, link1, link2) and the attachments of sensors "A" and "B"."""
    rng = np.random.default_rng(seed)
    f = int(round(seconds * fps))
    length = 0.30
    sk = Skeleton(["base", "link1", "link2"], [-1, 0, 1], [list(base), [0.0, 0.0, 0.0], [0.0, length, 0.0]])
    sigma = max(fps * period / 4.0, 1.0)
    u = gaussian_filter1d(rng.standard_normal((f, 3, 3)), sigma, axis=0, mode="wrap")
    u /= np.maximum(u.std(axis=0, keepdims=True), 1e-12)
    rv = np.deg2rad(amplitude_deg) * np.tanh(u)
    rv[:, 0] = 0.0  # the base is fixed
    quats = qexp(rv)
    trans = np.broadcast_to(sk.offsets, (f, 3, 3)).copy()
    trans[:, 2] += wander * np.tanh(2.0 * rv[:, 2])  # the centre moves with the middle joint's pose
    motion = Motion(sk, fps, trans, quats, metadata={"source": f"multilink(period={period})"})
    side = 0.02  # sensors sit on the link's surface, 2 cm off its axis
    axial = np.sqrt(sensor_range**2 - side**2)
    att = {"A": Attachment("link1", np.array([side, length - axial, 0.0])),
           "B": Attachment("link2", np.array([0.0, axial, side]))}
    return motion, att


def write_demo_takes(
    folder: str | os.PathLike,
    bvh: str | os.PathLike,
    *,
    calibration_seconds: float = 60.0,
    fps: float = 100.0,
    gloves: bool = True,
    seed: int = 0,
) -> tuple[Path, Path]:
    """A calibration take and a main take of the person in `bvh`, as take folders under `folder`
    (`calib/` and `take/`): the BVH folded into the rigid 15-joint model (BANDAI_15, so a Bandai file),
    the default rig's sensors strapped on, a range-of-motion calibration take (starting still in the
    neutral reference pose, near the transmitter) and the BVH's own motion as the main take, with
    MotionStar-like noise and (optionally) two synthetic CyberGlove streams. Returns both folders.
    Then: `impress calibrate calib -o cal.json` and `impress ingest take --calibration cal.json -o out.usdc`."""
    from impress.formats.bvh import read_bvh
    from impress.formats.take import write_take

    folder = Path(folder)
    body = rigid_model(read_bvh(bvh).resample(fps))
    rom = range_of_motion(body.skeleton, calibration_seconds, fps, seed=seed + 1, rest=neutral_pose(body),
                          at=(0.0, 0.95, 1.0),
                          amplitude_deg={"elbow_l": (70, 40, 3), "elbow_r": (70, 40, 3), "knee_l": (70, 3, 3),
                                         "knee_r": (70, 3, 3)})
    att = strap_sensors(body)
    calib = write_take(simulate_body_take(rom, att, seed=seed + 2), folder / "calib")
    glove_spec = {"left": True, "right": True} if gloves else None
    take = write_take(simulate_body_take(body, att, seed=seed + 3, gloves=glove_spec), folder / "take")
    return calib, take

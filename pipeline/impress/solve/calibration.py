"""Calibration: a pre-trial take (the subject moves every joint through its range) -> CAL.json.

CAL.json (metres; `center_in_parent` in the parent segment's sensor frame):

    {"format": "impress-calibration/1", "rig": {...the rig, so ingest needs no rig file...},
     "joints": {NAME: {"parent": SEG, "child": SEG, "center_in_parent": [x, y, z],
                       "center_in_child": [x, y, z], "rms_residual": r, "condition": k, ...}},
     "bones": {"<parent joint>-<joint>": length},
     "root": {"joint", "segment", "center_in_segment"},
     "world": {"rotation": 3x3, ...},                          # world_from_transmitter
     "segments": {SEG: {"sensor": name, "alignment": 3x3}},   # R_segment = world @ R_sensor @ alignment
     "skeleton": {"names", "parents", "offsets", "channels", "limits_deg"},
     "room_sensors": {name: {"drift_mm", "sd_mm"}}, "take", "device", "sensor_count", "fps", "frames"}

The calibration take starts in the reference pose (standing still, arms down): its first
`reference_frames` frames define the world (with the rig's [world] table: +Y from the pelvis to the
neck, +X from the right hip to the left, +Z forward) and the segment frames, which are aligned with the
world in that pose (see impress.solve.fit).
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from impress.atomic import write_text_atomic
from impress.errors import InputError, read_json
from impress.formats.rig import Rig, Segment, default_rig, load_rig, parse_rig, rig_to_dict
from impress.formats.take import Take, read_take
from impress.rotations import matrix_angle, matrix_from_quat, qmean, quat_from_matrix
from impress.solve.centres import SidePrior, distance_scale2, solve_centre
from impress.solve.fit import fit_skeleton, root_point

FORMAT = "impress-calibration/1"
LOW_RANGE_DEG = 10.0  # a joint that moved less than this (RMS) gets a warning in CAL.json
STILL_DEG = 3.0  # a segment that turned more than this during the reference frames gets a warning
BENT_DEG = 30.0  # a limb joint bent more than this in the reference pose gets a warning


def _as_take(take: Take | str | os.PathLike) -> tuple[Take, str | None]:
    if isinstance(take, Take):
        return take, None
    return read_take(take), str(take)


def _as_rig(rig: Rig | str | os.PathLike | None) -> Rig:
    if rig is None:
        return default_rig()
    if isinstance(rig, Rig):
        return rig
    return load_rig(rig)


def sensor_arrays(take: Take, rig: Rig, source: str | None = None) -> dict[str, tuple[np.ndarray, ...]]:
    """segment -> (rotation [F,3,3], position [F,3], valid [F]) of its sensor; InputError naming the
    segment when the take lacks the sensor."""
    out = {}
    finite = np.isfinite(take.position).all(-1) & np.isfinite(take.rotation).all((-1, -2)) & take.valid
    for seg in rig.segments.values():
        if seg.sensor not in take.sensors:
            raise InputError(f"segment {seg.name!r}: the take has no sensor {seg.sensor!r} "
                             f"(it has {', '.join(take.sensors)})", source)
        s = take.sensor_index(seg.sensor)
        # Contiguous copies: every joint reads them several times (a strided view is 2-3x slower).
        out[seg.name] = (np.ascontiguousarray(take.rotation[:, s]), np.ascontiguousarray(take.position[:, s]),
                         finite[:, s].copy())
    return out


def _prior(seg: Segment) -> SidePrior | None:
    return None if seg.radius is None else SidePrior(seg.radius, seg.inward, seg.along)


def _reference_pose(rot: np.ndarray, pos: np.ndarray, valid: np.ndarray, frames: int,
                    name: str) -> tuple[np.ndarray, np.ndarray]:
    """The sensor's mean rotation and position over the first `frames` valid frames (the reference pose)."""
    idx = np.flatnonzero(valid)[:frames]
    if idx.size == 0:
        raise InputError(f"segment {name!r}: its sensor has no valid sample to define the reference pose")
    return matrix_from_quat(qmean(quat_from_matrix(rot[idx]))), pos[idx].mean(axis=0)


def _reference_motion_deg(rot: np.ndarray, valid: np.ndarray, frames: int, mean: np.ndarray) -> float:
    """The largest angle (deg) between the sensor's rotation and its mean over the reference frames."""
    idx = np.flatnonzero(valid)[:frames]
    return float(np.rad2deg(matrix_angle(rot[idx], mean).max()))


def _reference_positions(rig: Rig, joints: Mapping[str, Mapping], root: np.ndarray,
                         reference: Mapping[str, tuple[np.ndarray, np.ndarray]]) -> dict[str, np.ndarray]:
    """Every joint centre in the reference pose, transmitter frame (from its parent segment's sensor)."""
    r, p = reference[rig.root.child]
    out = {rig.root.name: p + r @ root}
    for j in rig.joints[1:]:
        r, p = reference[j.parent]
        out[j.name] = p + r @ np.asarray(joints[j.name]["center_in_parent"], dtype=np.float64)
    return out


def _posture_warnings(rig: Rig, positions: Mapping[str, np.ndarray], limit_deg: float = BENT_DEG) -> list[str]:
    """Mid-limb joints (elbow, knee: one joint on either side) bent in the reference pose: the joint
    angles and limits are relative to that pose, so it should be the neutral one."""
    out = []
    for j in rig.joints[1:]:
        distal = [k for k in rig.joints if k.parent == j.child]
        siblings = [k for k in rig.joints if k.parent == j.parent]
        if len(distal) != 1 or len(siblings) != 1:  # a joint in the middle of a limb (elbow, knee)
            continue
        before = positions[j.name] - positions[rig.joint_moving(j.parent).name]
        after = positions[distal[0].name] - positions[j.name]
        cos = before @ after / max(np.linalg.norm(before) * np.linalg.norm(after), 1e-12)
        bend = float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))
        if bend > limit_deg:
            out.append(f"joint {j.name!r} is bent {bend:.0f} deg in the reference pose; angles and limits are "
                       "relative to that pose, which should be the neutral one (standing, limbs straight)")
    return out


def _world_rotation(rig: Rig, joints: Mapping[str, Mapping], root: np.ndarray,
                    reference: Mapping[str, tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
    """world_from_transmitter [3,3]: the body's axes in the reference pose (rig [world]: +Y along `up`, +X
    along `left`, +Z forward), so the output is Y-up and faces +Z however the transmitter is mounted;
    identity when the rig has no [world] table (the transmitter frame is the world)."""
    if not rig.world:
        return np.eye(3)
    pos = _reference_positions(rig, joints, root, reference)
    up = pos[rig.world["up"][1]] - pos[rig.world["up"][0]]
    left = pos[rig.world["left"][1]] - pos[rig.world["left"][0]]
    y = up / np.linalg.norm(up)
    x = left - y * (y @ left)
    if np.linalg.norm(x) < 1e-6:
        raise InputError(f"rig [world]: 'up' and 'left' are parallel in the reference pose ({rig.source})")
    x /= np.linalg.norm(x)
    q = np.stack([x, y, np.cross(x, y)], axis=1)  # body axes in transmitter coordinates
    return q.T


def calibrate(
    take: Take | str | os.PathLike,
    rig: Rig | str | os.PathLike | None = None,
    *,
    reference_frames: int = 50,
    robust: bool = True,
    prior_sd: float = 0.01,
) -> dict:
    """Solve every joint centre of `rig` over the calibration `take`, fit the skeleton, and return the
    CAL.json content (see the module docstring). InputError names the joint for degenerate input."""
    if reference_frames < 1:
        raise InputError(f"reference frames must be at least 1, not {reference_frames}")
    rig = _as_rig(rig)
    take, take_path = _as_take(take)
    arrays = sensor_arrays(take, rig, take_path)
    for seg, (_, _, valid) in arrays.items():
        if not valid.any():
            j = rig.joint_moving(seg).name
            raise InputError(f"joint {j!r}: sensor {rig.segments[seg].sensor!r} (segment {seg!r}) has no valid "
                             "samples in the calibration take (it dropped out)", take_path)
    joints: dict[str, dict] = {}
    scale2 = {seg: distance_scale2(np.where(valid[:, None], pos, 0.0)) for seg, (_, pos, valid) in arrays.items()}
    for j in rig.joints[1:]:
        rp, tp, vp = arrays[j.parent]
        rc, tc, vc = arrays[j.child]
        sp, sc = rig.segments[j.parent], rig.segments[j.child]
        sides = rig.prior_sides(j)
        priors = (_prior(sp) if "parent" in sides else None, _prior(sc) if "child" in sides else None)
        try:
            fit = solve_centre(rp, tp, rc, tc, valid=vp & vc, name=j.name, sensors=(sp.sensor, sc.sensor),
                               priors=priors, prior_sd=prior_sd, robust=robust,
                               variance=scale2[j.parent] + scale2[j.child])
        except InputError as exc:
            raise InputError(exc.detail, take_path) from None
        except np.linalg.LinAlgError as exc:  # (samples no joint centre explains: degenerate or damaged)
            raise InputError(f"joint {j.name!r}: the samples of sensors {sp.sensor!r} and {sc.sensor!r} determine "
                             f"no centre ({exc})", take_path) from None
        joints[j.name] = {"parent": j.parent, "child": j.child, **fit.as_dict(), "dof": j.dof,
                          "prior_sides": list(sides)}
    warnings = [f"joint {name!r} moved only {j['rotation_range_deg']:.1f} deg RMS in the calibration take "
                f"(uncertainty {j['uncertainty'] * 1000:.1f} mm along its weakest direction); move it through its "
                "range for a reliable centre" for name, j in joints.items() if j["rotation_range_deg"] < LOW_RANGE_DEG]
    root = root_point(rig, joints)
    # The reference pose: the first frames where every body sensor is valid (one moment for all of them).
    all_valid = np.logical_and.reduce([arrays[name][2] for name in rig.segments])
    if not all_valid.any():
        raise InputError("no frame where every body sensor is valid, so no reference pose", take_path)
    reference = {name: _reference_pose(arrays[name][0], arrays[name][1], all_valid, reference_frames, name)
                 for name in rig.segments}
    for name in rig.segments:
        turn = _reference_motion_deg(arrays[name][0], all_valid, reference_frames, reference[name][0])
        if turn > STILL_DEG:
            warnings.append(f"segment {name!r} turned {turn:.1f} deg during the {reference_frames} reference frames; "
                            "the calibration take should start standing still in the reference pose")
    world = _world_rotation(rig, joints, root, reference)
    warnings.extend(_posture_warnings(rig, _reference_positions(rig, joints, root, reference)))
    alignments = {name: reference[name][0].T @ world.T for name in rig.segments}
    skeleton, bones = fit_skeleton(rig, joints, alignments, root)
    room = {}
    for s in rig.room_sensors:
        if s in take.sensors:
            k = take.sensor_index(s)
            p = take.position[take.valid[:, k], k]
            if len(p):
                room[s] = {"drift_mm": float(np.linalg.norm(p[-min(len(p), 100):].mean(0) - p[:100].mean(0)) * 1000),
                           "sd_mm": float(np.linalg.norm(p.std(axis=0)) * 1000)}
    limits = None if skeleton.limits is None else np.where(np.isnan(skeleton.limits), None,
                                                           np.rad2deg(skeleton.limits)).tolist()
    return {
        "format": FORMAT,
        "take": take_path,
        "device": (take.info.get("devices", {}).get("body", {}) or {}).get("kind") or rig.device,
        "sensor_count": len(take.sensors),
        "fps": take.fps,
        "frames": take.num_frames,
        "reference_frames": int(reference_frames),
        "rig": rig_to_dict(rig),
        "joints": joints,
        "bones": bones,
        "root": {"joint": rig.root.name, "segment": rig.root.child, "center_in_segment": root.tolist()},
        "world": {"rotation": world.tolist(), "from": "body" if rig.world else "transmitter",
                  **({k: list(v) for k, v in rig.world.items()} if rig.world else {})},
        "segments": {name: {"sensor": seg.sensor, "alignment": alignments[name].tolist()}
                     for name, seg in rig.segments.items()},
        "skeleton": {"names": list(skeleton.names), "parents": skeleton.parents.tolist(),
                     "offsets": skeleton.offsets.tolist(), "channels": [list(c) for c in skeleton.channels],
                     "limits_deg": limits},
        "room_sensors": room,
        "warnings": warnings,
    }


def _finite_number(v: object) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and bool(np.isfinite(v))


def _numbers(v: object, shape: tuple[int, ...], source: str, key: str) -> np.ndarray:
    """v as a finite float array of `shape`, or InputError naming the key."""
    try:
        a = np.array(v, dtype=np.float64)
    except (TypeError, ValueError):
        a = None
    if a is None or a.shape != shape or not np.isfinite(a).all() or isinstance(v, bool):
        raise InputError(f"must be {' x '.join(map(str, shape))} numbers", source, key)
    return a


def write_calibration(cal: Mapping, path: str | os.PathLike) -> Path:
    """Write CAL.json atomically."""
    path = Path(path)
    write_text_atomic(path, json.dumps(cal, indent=2) + "\n")
    return path


def load_calibration(cal: Mapping | str | os.PathLike) -> tuple[dict, Rig]:
    """CAL.json (a path or its parsed dict) and the rig it embeds; InputError naming the file and key."""
    source = "<calibration>"
    if not isinstance(cal, Mapping):
        source = str(cal)
        path = Path(cal)
        if not path.is_file():
            raise InputError("no such calibration file", path)
        cal = read_json(path)
    if not isinstance(cal, Mapping) or cal.get("format") != FORMAT:
        raise InputError(f"not a calibration (format must be {FORMAT!r})", source, "format")
    for key in ("rig", "joints", "segments", "root", "skeleton"):
        if not isinstance(cal.get(key), Mapping):
            raise InputError(f"missing key {key!r} (a table)" if key not in cal else f"{key} must be a table",
                             source, key)
    rig = parse_rig(dict(cal["rig"]), source)
    for name, c in cal["joints"].items():
        if not isinstance(c, Mapping) or not _finite_number(c.get("rms_residual")):
            raise InputError("each joint needs its rms_residual (a number)", source, f"joints.{name}")
    for j in rig.joints[1:]:
        c = cal["joints"].get(j.name)
        if c is None:
            raise InputError(f"no centre for joint {j.name!r}", source, f"joints.{j.name}")
        for key in ("center_in_parent", "center_in_child"):
            _numbers(c.get(key), (3,), source, f"joints.{j.name}.{key}")
    for name, seg in cal["segments"].items():
        if not isinstance(seg, Mapping) or not isinstance(seg.get("sensor"), str):
            raise InputError("each segment needs its sensor's name", source, f"segments.{name}")
    for name in rig.segments:
        a = _numbers(cal["segments"].get(name, {}).get("alignment"), (3, 3), source, f"segments.{name}.alignment")
        if not np.allclose(a @ a.T, np.eye(3), atol=1e-6):
            raise InputError("alignment must be a 3x3 rotation", source, f"segments.{name}.alignment")
    _numbers(cal["root"].get("center_in_segment"), (3,), source, "root.center_in_segment")
    world = cal.get("world", {})
    if not isinstance(world, Mapping):
        raise InputError("must be a table", source, "world")
    if "rotation" in world:
        w = _numbers(world["rotation"], (3, 3), source, "world.rotation")
        if not np.allclose(w @ w.T, np.eye(3), atol=1e-6):
            raise InputError("must be a 3x3 rotation", source, "world.rotation")
    sk = cal["skeleton"]
    names = sk.get("names")
    if names != [j.name for j in rig.joints]:
        raise InputError("the skeleton's joints must be the rig's, in its order", source, "skeleton.names")
    j = len(names)
    parents = _numbers(sk.get("parents"), (j,), source, "skeleton.parents")
    if not (np.all(parents == np.round(parents)) and all(-1 <= p < k for k, p in enumerate(parents))):
        raise InputError("parents must be whole joint indices, each before its joint", source, "skeleton.parents")
    _numbers(sk.get("offsets"), (j, 3), source, "skeleton.offsets")
    from impress.motion import POSITION_CHANNELS, ROTATION_CHANNELS

    chans = sk.get("channels")
    if not (isinstance(chans, list) and len(chans) == j and all(
            isinstance(c, list) and all(x in ROTATION_CHANNELS + POSITION_CHANNELS for x in c) for c in chans)):
        raise InputError("channels must list each joint's BVH channels", source, "skeleton.channels")
    limits = sk.get("limits_deg")
    if limits is not None:
        try:
            lim = np.array(limits, dtype=np.float64)  # (null: no limit -> NaN)
        except (TypeError, ValueError):
            lim = None
        if lim is None or lim.shape != (j, 3, 2) or np.isinf(lim).any():
            raise InputError(f"limits_deg must be [{j}][3][2] degrees (or null)", source, "skeleton.limits_deg")
    return dict(cal), rig


def summary(cal: Mapping, path: str | os.PathLike | None = None) -> str:
    """A human table of a calibration: per joint its residual, condition and whether the prior decided."""
    lines = [f"{path or 'calibration'}: {len(cal['joints'])} joint centres from {cal['frames']} frames "
             f"at {cal['fps']:g} Hz, {cal['sensor_count']} sensors ({cal.get('device') or 'unknown device'})",
             f"  {'joint':<12} {'rms mm':>7} {'cond':>7} {'prior mm':>8} {'frames':>7} {'outliers':>8}"]
    for name, j in cal["joints"].items():
        lines.append(f"  {name:<12} {j['rms_residual'] * 1000:7.2f} {j['condition']:7.1f} "
                     f"{j.get('prior_shift', 0.0) * 1000:8.2f} {j['frames']:7d} {j['outliers']:8d}")
    bones = ", ".join(f"{k} {v * 100:.1f}" for k, v in cal["bones"].items())
    lines.append(f"  bones (cm): {bones}")
    for name, r in cal.get("room_sensors", {}).items():
        lines.append(f"  room sensor {name}: drift {r['drift_mm']:.2f} mm, S.D. {r['sd_mm']:.2f} mm")
    lines.extend(f"  warning: {w}" for w in cal.get("warnings", ()))
    return "\n".join(lines)

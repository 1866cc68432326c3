"""solve: from sensors to skeleton (the paper, section 2).

A calibration take (the subject moves every joint through its range) gives each joint's centre by
least squares (`centres`), the fitted skeleton's bone lengths follow (`fit`), and the main take's joint
angles come from each segment's sensor frame restricted to the joint's DOF (`angles`). The rig TOML
(`impress.formats.rig`, default `rigs/body16.toml`) says which sensor is on which segment.

    cal = calibrate("calib_take/", "rig.toml")          # CAL.json content; write_calibration(cal, path)
    motion = take_to_motion("main_take/", "CAL.json")  # a Motion of the fitted 15-joint skeleton
"""

from __future__ import annotations

import os
from collections.abc import Mapping

import numpy as np

from impress.formats.rig import Rig, default_rig, default_rig_path, load_rig
from impress.formats.take import Take, read_take
from impress.motion import Motion, Skeleton
from impress.solve.calibration import calibrate, load_calibration, write_calibration

__all__ = ["calibrate", "write_calibration", "load_calibration", "take_to_motion", "skeleton_from_calibration",
           "Rig", "load_rig", "default_rig", "default_rig_path"]


def skeleton_from_calibration(cal: Mapping) -> Skeleton:
    """The fitted Skeleton stored in CAL.json."""
    s = cal["skeleton"]
    limits = s.get("limits_deg")
    if limits is not None:
        limits = np.deg2rad(np.array(limits, dtype=np.float64))
    return Skeleton(s["names"], np.array(s["parents"]), np.array(s["offsets"]), tuple(tuple(c) for c in s["channels"]),
                    limits)


def take_to_motion(take: Take | str | os.PathLike, calibration: Mapping | str | os.PathLike) -> Motion:
    """The main take as a Motion of the calibration's fitted skeleton (metres, in the calibration's world:
    Y up and facing +Z in the reference pose, origin at the transmitter). Metadata: device, sensor_count,
    residuals (joint -> calibration RMS residual, m), take,
    calibration, gaps (sensor -> filled frame ranges [first, end)), filled_samples and gap_ranges (the same
    as plain values, kept in the USD layer), limit_violations (joint -> frames outside the rig's limits)."""
    from impress.solve.angles import solve_angles
    from impress.solve.gloves import add_gloves

    take_path = None
    if not isinstance(take, Take):
        take_path = str(take)
        take = read_take(take)
    cal, rig = load_calibration(calibration)
    skeleton = skeleton_from_calibration(cal)
    joints = [(j.name, j.parent, j.child, j.dof) for j in rig.joints]
    motion, facts = solve_angles(take, cal["segments"], skeleton, joints,
                                 np.asarray(cal["root"]["center_in_segment"], dtype=np.float64), take_path,
                                 world=np.asarray(cal.get("world", {}).get("rotation", np.eye(3)), dtype=np.float64))
    if rig.gloves and take.gloves:
        motion, glove_facts = add_gloves(motion, take, rig, cal)
        facts.update(glove_facts)
    device = (take.info.get("devices", {}).get("body", {}) or {}).get("kind") or cal.get("device") or rig.device
    meta = {
        "source": take_path,
        "format": "impress-take",
        "units": "m",
        "device": device,
        "sensor_count": len(take.sensors),
        "residuals": {name: float(j["rms_residual"]) for name, j in cal["joints"].items()},
        "take": take_path,
        "calibration": None if isinstance(calibration, Mapping) else str(calibration),
        "rig": rig.name,
        **facts,
    }
    # Plain-value summaries of the filled gaps, which the capture layer keeps in its customData.
    gaps = facts.get("gaps", {})
    meta["filled_samples"] = int(sum(b - a for ranges in gaps.values() for a, b in ranges))
    meta["gap_ranges"] = "; ".join(f"{s}:{a}-{b}" for s, ranges in gaps.items() for a, b in ranges)
    return motion.with_arrays(motion.translations, motion.rotations, metadata=meta)

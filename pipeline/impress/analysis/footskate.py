"""Feet on the ground: how much a motion's feet skate, slide in their plants and sink into the floor,
and how it steps (plants per cycle, duty factor), from its foot contacts (impress.spectral.feet).

Two published skating measures, as motion-synthesis work reports them, both on the toe joints (the
lowest points of a foot the skeleton has; the heels where a foot has no toe), their heights measured from
the floor at the motion's lowest toe height (the convention of those measures: a motion is put on the
floor by its lowest joint; `floor_height_m` reports it):

* skate_gmd (GMD-style): of the frames where a toe is within 4 cm of the floor in two consecutive
  frames, the share whose horizontal toe speed between them is over 0.5 m/s;
* skate_humos (HUMOS-style): the share of frames (steps between consecutive frames) in which a toe
  slides more than 2.5 cm horizontally while below 5 cm (at both ends of the step).

The plants come from the motion's contacts: a blend's own (the blended plant timing its layer
records), or those detected on a capture. plant_slide_cm is the horizontal path of a contact joint
(heel or toe) over each of its plants, averaged (and plant_slide_max_cm the largest); floor_penetration_cm
the deepest any contact joint goes below the height it stands at when planted (the contacts' ground
heights). Per foot: plants_per_cycle (the foot's plants, heel and toe joined, per cycle of the
fundamental) and duty_factor (the share of the time it is down: over 0.5 walking, under 0.5 running).
"""

from __future__ import annotations

import math

import numpy as np

from impress.spectral.feet import Contacts, Feet

GMD_HEIGHT_M = 0.04
GMD_SPEED_MPS = 0.5
HUMOS_HEIGHT_M = 0.05
HUMOS_SLIDE_M = 0.025

GLOBAL_FEET_FEATURES: dict[str, str] = {
    "skate_gmd": "GMD-style skating: of the toe frames within 4 cm of the floor (two consecutive frames), "
                 "the share moving over 0.5 m/s horizontally",
    "skate_humos": "HUMOS-style skating: share of frames a toe slides over 2.5 cm while below 5 cm",
    "plant_slide_cm": "mean horizontal slide of a heel or toe during one of its plants, cm",
    "plant_slide_max_cm": "largest horizontal slide of a heel or toe in one plant, cm",
    "floor_penetration_cm": "deepest a heel or toe goes below the height it stands at when planted, cm",
    "floor_height_m": "the floor the skating shares are measured from: the lowest toe height, m",
}
FOOT_FEATURES: dict[str, str] = {
    "plants_per_cycle": "plants of the foot (heel and toe joined) per cycle of the fundamental",
    "duty_factor": "share of the time the foot is down",
}
FOOT_LABELS = {"L": "Foot_L", "R": "Foot_R"}


def skating_shares(toes: np.ndarray, fps: float) -> tuple[float, float, float]:
    """(GMD-style share, HUMOS-style share, floor height) of toe positions [F,T,3] (metres) at fps; NaN
    where a share has nothing to count (no frame near the floor, fewer than two frames)."""
    if toes.shape[0] < 2 or toes.shape[1] == 0:
        return math.nan, math.nan, math.nan
    floor = float(toes[..., 1].min())
    h = toes[..., 1] - floor
    step = np.hypot(*np.diff(toes[..., [0, 2]], axis=0).transpose(2, 0, 1))  # [F-1,T] horizontal
    low = (h[:-1] < GMD_HEIGHT_M) & (h[1:] < GMD_HEIGHT_M)
    near = int(low.sum())
    gmd = float((low & (step * fps > GMD_SPEED_MPS)).sum() / near) if near else math.nan
    below = (h[:-1] < HUMOS_HEIGHT_M) & (h[1:] < HUMOS_HEIGHT_M)
    humos = float((below & (step > HUMOS_SLIDE_M)).any(axis=1).mean())
    return gmd, humos, floor


def plant_slides(points: np.ndarray, planted: np.ndarray) -> np.ndarray:
    """Horizontal path length (metres) of each contact joint over each of its plants: points [F,K,3],
    planted [F,K] -> [P] (every plant of every joint)."""
    step = np.hypot(*np.diff(points[..., [0, 2]], axis=0).transpose(2, 0, 1))  # [F-1,K]
    inside = planted[:-1] & planted[1:]  # steps within a plant
    k = planted.shape[1]
    f = planted.shape[0]
    flat = np.zeros((k, f + 1), dtype=bool)
    flat[:, :f] = planted.T
    d = np.diff(flat.reshape(-1).view(np.int8), prepend=0)
    starts, ends = np.flatnonzero(d == 1), np.flatnonzero(d == -1)
    csum = np.zeros((k, f + 1))
    csum[:, 1:f] = np.cumsum(np.where(inside, step, 0.0).T, axis=1)
    csum = csum.reshape(-1)
    return csum[ends - 1] - csum[starts]


def feet_features(
    pos: np.ndarray, fps: float, feet: Feet, contacts: Contacts, cycle_hz: float
) -> dict[str, float]:
    """The feet columns of one motion: world joint positions [F,J,3], its feet and contacts (over its
    frames), and its fundamental (Hz, for plants per cycle)."""
    out: dict[str, float] = dict.fromkeys(GLOBAL_FEET_FEATURES, math.nan)
    joints = list(feet.contact_joints)
    points = pos[:, joints]  # [F,K,3]
    toe_cols = [i for i, t in enumerate(feet.contact_is_toe) if t] or list(range(len(joints)))
    out["skate_gmd"], out["skate_humos"], out["floor_height_m"] = skating_shares(points[:, toe_cols], fps)
    planted = np.asarray(contacts.planted, dtype=bool)
    if planted.shape != points.shape[:2]:
        planted = np.zeros(points.shape[:2], dtype=bool)
    slides = plant_slides(points, planted)
    if slides.size:
        out["plant_slide_cm"] = float(slides.mean() * 100.0)
        out["plant_slide_max_cm"] = float(slides.max() * 100.0)
    ground = np.asarray(contacts.ground, dtype=np.float64)
    if ground.shape == (len(joints),):
        out["floor_penetration_cm"] = float(max(0.0, (ground - points[..., 1].min(axis=0)).max()) * 100.0)
    f = planted.shape[0]
    cycles = f / fps * cycle_hz if math.isfinite(cycle_hz) and cycle_hz > 0 else math.nan
    foot_of = np.array(feet.contact_foot)
    for i, side in enumerate(feet.sides):
        label = FOOT_LABELS.get(side, f"Foot_{side}")
        down = planted[:, foot_of == i].any(axis=1)
        out[f"duty_factor:{label}"] = float(down.mean()) if f else math.nan
        starts = int((down[1:] & ~down[:-1]).sum()) + int(bool(f) and down[0] and not down[-1])
        out[f"plants_per_cycle:{label}"] = starts / cycles if math.isfinite(cycles) and cycles > 0 else math.nan
    return out


def empty_feet_features() -> dict[str, float]:
    """The feet columns of a motion without feet: all NaN (a feature that does not apply)."""
    out = dict.fromkeys(GLOBAL_FEET_FEATURES, math.nan)
    for label in FOOT_LABELS.values():
        for feat in FOOT_FEATURES:
            out[f"{feat}:{label}"] = math.nan
    return out

"""Kinematic features of one Motion: the numbers a researcher compares between a standard performance,
its impression originals and the interpolated / extrapolated variants.

`features_of(motion)` returns an ordered dict of floats, NaN where a feature does not apply (no period
found, no hands in the skeleton, not a walk). Names carry their units, `feature` or `feature:joint`:

* periodicity: fundamental_hz, period_s, periodicity (normalised autocorrelation at the period, 1 = the
  motion repeats exactly), cycles, harmonic_energy_frac:h1..h6 (share of the joint-angle variance in
  each harmonic of the fundamental), harmonic_centroid_hz;
* travel: travel_speed_mps (pelvis, horizontal, smoothed over a cycle), and for walks stride_length_m
  (travel per gait cycle) and cadence_steps_per_min (two steps per cycle); root_speed_mps (pelvis 3D
  speed), root_height_m, root_bob_m (peak-to-peak vertical pelvis motion);
* body extent, in the body's heading frame (lateral axis from the hips): bbox_width_m, bbox_depth_m,
  bbox_height_m, bbox_volume_m3 (time means of the joints' bounding box), hand_spread_m and
  hand_spread_peak_m (distance between the hands);
* left/right symmetry: lr_rom_asym_pct and lr_speed_asym_pct (mean symmetry index 200|L-R|/(L+R) over
  the paired joints' range of motion and the hands' and feet's speeds), lr_speed_corr (correlation of
  the left and right effector speeds) and lr_speed_corr_halfcycle (the same with the right side half a
  cycle later: about 1 for a symmetric gait);
* per end effector (canonical labels Hand_L, Hand_R, Foot_L, Foot_R, Head): speed_mps, speed_peak_mps
  (world), body_path_m_per_cycle (path length relative to the pelvis in the heading frame, per cycle),
  jerk_rms_mps3 (world, after a 6 Hz zero-phase low-pass, the usual cut-off for human movement) and
  jerk_dimless (RMS jerk x period^3 / world path per cycle, after Hogan and Sternad 2009: the same for
  a movement of any size or tempo, so it compares smoothness alone);
* per joint (the skeleton's own names): rom_deg (peak-to-peak angle: the largest angle between two
  poses of the joint's local rotation), ang_speed_dps and ang_speed_peak_dps (local angular speed);
* feet on the ground (impress.analysis.footskate, from the motion's foot contacts): skate_gmd and
  skate_humos (the published skating shares), plant_slide_cm and plant_slide_max_cm, floor_penetration_cm,
  floor_height_m, and per foot (Foot_L, Foot_R) plants_per_cycle and duty_factor.

Means are trapezoidal time averages and peaks are refined below a frame, so a sinusoid sampled 30 times
a cycle gives its analytic values to about 0.2%. Everything is vectorised over frames and joints.
"""

from __future__ import annotations

import functools
import math

import numpy as np
from scipy.signal import butter, sosfiltfilt

from impress.analysis.footskate import FOOT_FEATURES, GLOBAL_FEET_FEATURES, empty_feet_features, feet_features
from impress.analysis.joints import EFFECTORS, BodyMap, body_map
from impress.analysis.kinematics import angular_speed, derivative, peak, time_mean
from impress.analysis.periodicity import measure_periodicity
from impress.motion import Motion
from impress.rotations import qangle
from impress.spectral.feet import Contacts, contacts_from_positions, feet_of_joints, find_feet

HARMONICS = 6
JERK_CUTOFF_HZ = 6.0
WALK_MIN_SPEED = 0.1  # m/s of smoothed horizontal pelvis travel below which a motion is not a walk
ROM_MIN_DEG = 1.0  # joints moving less than this are left out of the range-of-motion symmetry index

GLOBAL_FEATURES: dict[str, str] = {
    "fundamental_hz": "fundamental frequency of the joint rotations, Hz",
    "period_s": "1 / fundamental_hz, s",
    "periodicity": "normalised autocorrelation of the joint rotations at one period (1 = exact repeat)",
    "cycles": "number of cycles in the motion (duration x fundamental)",
    **{f"harmonic_energy_frac:h{k}": f"share of joint-rotation variance in harmonic {k}"
       for k in range(1, HARMONICS + 1)},
    "harmonic_centroid_hz": "energy-weighted mean frequency of the harmonics, Hz",
    "travel_speed_mps": "horizontal pelvis speed, smoothed over one cycle, m/s",
    "stride_length_m": "walks: pelvis travel per gait cycle (two steps), m",
    "cadence_steps_per_min": "walks: steps per minute (two per gait cycle)",
    "root_speed_mps": "mean 3D speed of the pelvis, m/s",
    "root_height_m": "mean pelvis height, m",
    "root_bob_m": "peak-to-peak vertical pelvis motion, m",
    "bbox_width_m": "mean lateral extent of the joints (heading frame), m",
    "bbox_depth_m": "mean fore-aft extent of the joints (heading frame), m",
    "bbox_height_m": "mean vertical extent of the joints, m",
    "bbox_volume_m3": "mean volume of the joints' bounding box (heading frame), m^3",
    "hand_spread_m": "mean distance between the hands, m",
    "hand_spread_peak_m": "largest distance between the hands, m",
    "lr_rom_asym_pct": "mean symmetry index 200|L-R|/(L+R) of paired joints' range of motion, %",
    "lr_speed_asym_pct": "mean symmetry index of the hands' and feet's mean speeds, %",
    "lr_speed_corr": "correlation of left and right effector speeds (same time)",
    "lr_speed_corr_halfcycle": "correlation of left effector speeds with right ones half a cycle later",
}
EFFECTOR_FEATURES: dict[str, str] = {
    "speed_mps": "mean world speed, m/s",
    "speed_peak_mps": "peak world speed, m/s",
    "body_path_m_per_cycle": "path length relative to the pelvis (heading frame) per cycle, m",
    "jerk_rms_mps3": "RMS world jerk after a 6 Hz low-pass, m/s^3",
    "jerk_dimless": "RMS jerk x period^3 / world path per cycle: smoothness free of size and tempo",
}
JOINT_FEATURES: dict[str, str] = {
    "rom_deg": "range of motion: largest angle between two poses of the local rotation, degrees",
    "ang_speed_dps": "mean local angular speed, degrees/s",
    "ang_speed_peak_dps": "peak local angular speed, degrees/s",
}


def describe(column: str) -> str:
    """What a feature column means, with its unit ('' for columns that are not features)."""
    base = column.split(":", 1)[0]
    if column in GLOBAL_FEATURES:
        return GLOBAL_FEATURES[column]
    if column in GLOBAL_FEET_FEATURES:
        return GLOBAL_FEET_FEATURES[column]
    if base in FOOT_FEATURES and ":" in column:
        return f"{FOOT_FEATURES[base]} ({column.split(':', 1)[1]})"
    if base in EFFECTOR_FEATURES and ":" in column:
        return f"{EFFECTOR_FEATURES[base]} ({column.split(':', 1)[1]})"
    if base in JOINT_FEATURES and ":" in column:
        return f"{JOINT_FEATURES[base]} (joint {column.split(':', 1)[1]})"
    return ""


def features_of(
    motion: Motion, fundamental_hz: float | None = None, contacts: Contacts | None = None
) -> dict[str, float]:
    """Every feature of `motion` (see the module docstring), as an ordered {column: value} dict.

    fundamental_hz: a recorded fundamental (e.g. ImpressionAPI's impression:frequency) used for the
    per-cycle features only when none can be measured (a motion shorter than two cycles). The measured
    value is always what `fundamental_hz` reports. contacts: the motion's foot contacts (a blend layer
    records its own); detected on the motion when not given.
    """
    sk = motion.skeleton
    f, j = motion.num_frames, sk.num_joints
    dt = 1.0 / motion.fps
    bm = body_map(sk)
    norms = np.linalg.norm(motion.rotations, axis=-1, keepdims=True)
    q = motion.rotations if np.all(np.abs(norms - 1.0) < 1e-12) else motion.rotations / norms  # (no copy if unit)
    del norms
    out: dict[str, float] = dict.fromkeys(GLOBAL_FEATURES, math.nan)

    # ---- periodicity -----------------------------------------------------------------------------
    per = measure_periodicity(q, motion.fps, harmonics=HARMONICS)
    pos = motion.world_positions()  # (after the periodicity's arrays are gone: a long take's peak is lower)
    f0 = per.fundamental_hz
    out["fundamental_hz"] = f0
    out["periodicity"] = per.score
    for k in range(HARMONICS):
        out[f"harmonic_energy_frac:h{k + 1}"] = float(per.harmonic_energy[k])
    if math.isfinite(f0):
        e = np.nan_to_num(per.harmonic_energy)
        out["harmonic_centroid_hz"] = float(f0 * (np.arange(1, HARMONICS + 1) * e).sum() / max(e.sum(), 1e-300))
    cyc_hz = f0 if math.isfinite(f0) else (float(fundamental_hz) if fundamental_hz else math.nan)
    if math.isfinite(cyc_hz) and cyc_hz > 0:
        out["period_s"] = 1.0 / cyc_hz
        out["cycles"] = motion.duration * cyc_hz

    # ---- pelvis, travel, walk ----------------------------------------------------------------------
    pelvis = pos[:, bm.pelvis]
    out["root_speed_mps"] = float(time_mean(np.linalg.norm(derivative(pelvis, dt), axis=-1)))
    out["root_height_m"] = float(time_mean(pelvis[:, 1]))
    if f >= 3:
        out["root_bob_m"] = float(peak(pelvis[:, 1]) + peak(-pelvis[:, 1]))
    travel = _travel_speed(pelvis[:, [0, 2]], motion.fps, cyc_hz)
    out["travel_speed_mps"] = travel
    has_feet = "Foot_L" in bm.effectors and "Foot_R" in bm.effectors
    if has_feet and math.isfinite(cyc_hz) and travel >= WALK_MIN_SPEED:
        out["stride_length_m"] = travel / cyc_hz
        out["cadence_steps_per_min"] = 120.0 * cyc_hz

    # ---- body extent in the heading frame ------------------------------------------------------------
    body = _heading_frame(pos, bm)  # [F,J,3] relative to the pelvis, lateral = x, up = y, forward = z
    members = _descendants(sk.parents, bm.pelvis)
    ext = body[:, members].max(axis=1) - body[:, members].min(axis=1)
    out["bbox_width_m"], out["bbox_height_m"], out["bbox_depth_m"] = (float(v) for v in time_mean(ext))
    out["bbox_volume_m3"] = float(time_mean(ext.prod(axis=1)))
    eff = bm.effectors
    if "Hand_L" in eff and "Hand_R" in eff:
        spread = np.linalg.norm(pos[:, eff["Hand_L"]] - pos[:, eff["Hand_R"]], axis=-1)
        out["hand_spread_m"] = float(time_mean(spread))
        out["hand_spread_peak_m"] = float(peak(spread))

    # ---- end effectors ----------------------------------------------------------------------------------
    eff_cols: dict[str, float] = {}
    labels = list(EFFECTORS)
    found = [lab for lab in labels if lab in eff]
    speeds: dict[str, np.ndarray] = {}
    if found:
        idx = [eff[lab] for lab in found]
        p = pos[:, idx]  # [F,E,3]
        speed = np.linalg.norm(derivative(p, dt), axis=-1)  # [F,E]
        body_speed = np.linalg.norm(derivative(body[:, idx], dt), axis=-1)
        jerk = _rms_jerk(p, motion.fps, cyc_hz)
        mean_speed, peak_speed, body_mean = time_mean(speed), peak(speed), time_mean(body_speed)
        for e, lab in enumerate(found):
            speeds[lab] = speed[:, e]
            eff_cols[f"speed_mps:{lab}"] = float(mean_speed[e])
            eff_cols[f"speed_peak_mps:{lab}"] = float(peak_speed[e])
            eff_cols[f"body_path_m_per_cycle:{lab}"] = (
                float(body_mean[e] / cyc_hz) if math.isfinite(cyc_hz) else math.nan
            )
            eff_cols[f"jerk_rms_mps3:{lab}"] = float(jerk[e])
            if math.isfinite(cyc_hz) and mean_speed[e] > 1e-9:
                # (m/s^3) * T^3 / (m per cycle): 43.9 for any sinusoid, higher for jerkier shapes
                eff_cols[f"jerk_dimless:{lab}"] = float(jerk[e] / cyc_hz**3 / (mean_speed[e] / cyc_hz))

    # ---- joints ---------------------------------------------------------------------------------------------
    del body  # (the feet's features, last, still need the positions)
    rom = np.degrees(_rom(q))
    ang_speed = np.degrees(angular_speed(q, dt))  # [F,J]
    ang_mean, ang_peak = time_mean(ang_speed), peak(ang_speed)

    # ---- symmetry --------------------------------------------------------------------------------------------
    idx_l = [a for a, b in bm.pairs if rom[a] + rom[b] > 2 * ROM_MIN_DEG]
    idx_r = [b for a, b in bm.pairs if rom[a] + rom[b] > 2 * ROM_MIN_DEG]
    if idx_l:
        out["lr_rom_asym_pct"] = float(np.mean(_sym_index(rom[idx_l], rom[idx_r])))
    lr = [(f"{part}_L", f"{part}_R") for part in ("Hand", "Foot") if f"{part}_L" in speeds and f"{part}_R" in speeds]
    if lr:
        sl = np.stack([speeds[a] for a, _ in lr], axis=1)
        sr = np.stack([speeds[b] for _, b in lr], axis=1)
        out["lr_speed_asym_pct"] = float(np.mean(_sym_index(time_mean(sl), time_mean(sr))))
        out["lr_speed_corr"] = _corr(sl, sr)
        if math.isfinite(cyc_hz):
            shift = int(round(0.5 * motion.fps / cyc_hz))
            if 0 < shift < f - 4:
                out["lr_speed_corr_halfcycle"] = _corr(sl[: f - shift], sr[shift:])

    for lab in labels:
        for feat in EFFECTOR_FEATURES:
            out[f"{feat}:{lab}"] = eff_cols.get(f"{feat}:{lab}", math.nan)
    for name, values in (("rom_deg", rom), ("ang_speed_dps", ang_mean), ("ang_speed_peak_dps", ang_peak)):
        for jj in range(j):
            out[f"{name}:{sk.names[jj]}"] = float(values[jj])

    # ---- feet on the ground --------------------------------------------------------------------------------
    feet = feet_of_joints(sk, contacts.joints) if contacts is not None else None  # the recorded plants' feet
    feet = feet if feet is not None else find_feet(sk)
    if feet is None or f < 2:
        out.update(empty_feet_features())
    else:
        if contacts is None or contacts.planted.shape != (f, len(feet.contact_joints)):
            contacts = contacts_from_positions(sk.names, feet, pos[:, list(feet.contact_joints)], motion.fps)
        out.update(feet_features(pos, motion.fps, feet, contacts, cyc_hz))
    return out


# ---- helpers ------------------------------------------------------------------------------------------------
def _descendants(parents: np.ndarray, root: int) -> np.ndarray:
    """Indices of `root` and every joint below it (parents come first, so one pass suffices)."""
    inside = np.zeros(len(parents), dtype=bool)
    inside[root] = True
    for k in range(root + 1, len(parents)):
        inside[k] = parents[k] >= 0 and inside[parents[k]]
    return np.flatnonzero(inside)


def _heading_frame(pos: np.ndarray, bm: BodyMap) -> np.ndarray:
    """Joint positions relative to the pelvis, turned about the vertical so that the hips' axis (left
    minus right) is +x: the body's own frame for extents and body-relative paths. World axes when the
    skeleton has no named hips."""
    rel = pos - pos[:, bm.pelvis : bm.pelvis + 1]
    if bm.hips is None:
        return rel
    lat = pos[:, bm.hips[0], [0, 2]] - pos[:, bm.hips[1], [0, 2]]
    n = np.linalg.norm(lat, axis=-1, keepdims=True)
    c, s = np.moveaxis(np.where(n > 1e-9, lat / np.maximum(n, 1e-300), [1.0, 0.0]), -1, 0)
    x = rel[..., 0].copy()  # turned in place, in rel itself: a long take's [F,J,3] once, not three times
    z = rel[..., 2]
    rel[..., 0] = c[:, None] * x + s[:, None] * z
    rel[..., 2] = -s[:, None] * x + c[:, None] * z
    return rel


def _travel_speed(xz: np.ndarray, fps: float, cycle_hz: float) -> float:
    """Horizontal speed of the path smoothed over one cycle (a box filter one period wide removes the
    sway of each step); the net displacement over the duration when there is no cycle."""
    f = len(xz)
    if f < 2:
        return math.nan
    if not math.isfinite(cycle_hz) or cycle_hz <= 0:
        return float(np.linalg.norm(xz[-1] - xz[0]) * fps / (f - 1))
    w = int(round(fps / cycle_hz))
    if w < 2 or w >= f - 1:
        return float(np.linalg.norm(xz[-1] - xz[0]) * fps / (f - 1))
    c = np.cumsum(np.vstack([np.zeros((1, 2)), xz]), axis=0)
    smooth = (c[w:] - c[:-w]) / w
    return float(np.linalg.norm(np.diff(smooth, axis=0), axis=-1).sum() * fps / (len(smooth) - 1))


@functools.lru_cache(maxsize=16)
def _lowpass(fps: float) -> np.ndarray:
    """Fourth-order Butterworth low-pass at JERK_CUTOFF_HZ as second-order sections (cached per fps)."""
    return butter(4, JERK_CUTOFF_HZ, fs=fps, output="sos")


def _rms_jerk(p: np.ndarray, fps: float, cycle_hz: float) -> np.ndarray:
    """[E] RMS magnitude of the third derivative of p [F,E,3] after a zero-phase low-pass, averaged away
    from the ends (where the filter's padding and the one-sided stencils disturb it) over a whole
    number of cycles when there is a cycle."""
    f = p.shape[0]
    edge = max(8, int(np.ceil(0.5 * fps)))  # the 6 Hz filter settles within half a second
    if f < 2 * edge + 4:
        return np.full(p.shape[1], math.nan)
    if JERK_CUTOFF_HZ < 0.45 * fps:
        p = sosfiltfilt(_lowpass(float(fps)), p, axis=0, padlen=min(f - 1, 27))
    dt = 1.0 / fps
    jerk = derivative(derivative(derivative(p, dt), dt), dt)
    sq = (jerk * jerk).sum(axis=-1)  # [F,E]
    span = float(f - 1 - 2 * edge)
    if math.isfinite(cycle_hz) and cycle_hz > 0:
        period = fps / cycle_hz
        if span >= period:
            span = np.floor(span / period) * period
    return np.sqrt(_window_mean(sq, float(edge), span))


def _window_mean(y: np.ndarray, start: float, length: float) -> np.ndarray:
    """Time average of y [F, ...] (linear between frames) over frames [start, start + length]."""
    t = np.arange(y.shape[0], dtype=np.float64)
    grid = np.concatenate([[start], t[(t > start) & (t < start + length)], [start + length]])
    flat = y.reshape(y.shape[0], -1)
    vals = np.stack([np.interp(grid, t, flat[:, c]) for c in range(flat.shape[1])], axis=1)
    return (np.trapezoid(vals, grid, axis=0) / length).reshape(y.shape[1:])


def _rom(q: np.ndarray, full_search: int = 4000, candidates: int = 64) -> np.ndarray:
    """[J] largest angle (radians) between any two frames' rotations of each joint, refined below a frame
    at both ends by parabolas: 2A for a swing of amplitude A about one axis (at most 180 degrees, the
    largest angle between two rotations). The search is exhaustive up to `full_search` frames (a few
    minutes at 30 fps); longer motions are searched on every s-th frame first, then exhaustively within
    s frames of each of the best `candidates` coarse pairs, which can miss the exact pair by a few
    degrees on fast motion."""
    f, j = q.shape[:2]
    out = np.zeros(j)
    if f < 2:
        return out
    step = max(1, int(np.ceil(f / full_search)))
    fs = len(range(0, f, step))
    chunk = max(1, int(4_000_000 // (fs * fs)))
    off = np.arange(-step, step + 1)
    for s in range(0, j, chunk):
        qc = np.ascontiguousarray(np.swapaxes(q[:, s : s + chunk], 0, 1))  # [c,F,4]
        c = len(qc)
        rows = np.arange(c)
        qs = qc[:, ::step]
        if step == 1:
            a, b = np.divmod(_smallest_dots(qs, 1)[:, 0], fs)
        else:  # exhaustive search within one step of each of the best coarse pairs
            k = min(candidates, fs * fs)
            ca, cb = np.divmod(_smallest_dots(qs, k), fs)  # [c,k]
            wa = np.clip((ca * step)[..., None] + off, 0, f - 1)  # [c,k,W]
            wb = np.clip((cb * step)[..., None] + off, 0, f - 1)
            qa = qc[rows[:, None, None], wa]  # [c,k,W,4]
            qb = qc[rows[:, None, None], wb]
            local = np.abs(qa @ np.swapaxes(qb, -1, -2)).reshape(c, -1)  # [c,k*W*W]
            best = local.argmin(axis=1)
            kk, rest = np.divmod(best, len(off) ** 2)
            la, lb = np.divmod(rest, len(off))
            a, b = wa[rows, kk, la], wb[rows, kk, lb]
        base = qangle(qc[rows, a], qc[rows, b])
        out[s : s + c] = base + _end_gain(qc, a, b) + _end_gain(qc, b, a)
    return out


def _smallest_dots(qs: np.ndarray, k: int, budget: int = 1 << 21) -> np.ndarray:
    """[c,k] flat indices (row * Fs + column) of the k smallest |q_r . q_s| over all pairs of frames of
    each of the c joints' rotations qs [c,Fs,4], ascending for k = 1 (the first of equal ones, as
    argmin): rows of the [Fs,Fs] dot matrix a block at a time (about `budget` dots), so that a long
    take's matrix is never in memory whole; the best of the blocks' best are the best of all."""
    c, fs = qs.shape[:2]
    rows = max(1, budget // max(1, c * fs))
    qt = np.swapaxes(qs, 1, 2)
    best_v = np.empty((c, 0))
    best_i = np.empty((c, 0), dtype=np.intp)
    for r0 in range(0, fs, rows):
        dots = np.abs(qs[:, r0:r0 + rows] @ qt).reshape(c, -1)  # [c,R*Fs]
        kk = min(k, dots.shape[1])
        idx = dots.argmin(axis=1)[:, None] if k == 1 else np.argpartition(dots, kk - 1, axis=1)[:, :kk]
        best_v = np.concatenate([best_v, np.take_along_axis(dots, idx, axis=1)], axis=1)
        best_i = np.concatenate([best_i, idx + r0 * fs], axis=1)
        if k == 1:  # keep the first smallest so far (an earlier block wins a tie, as argmin would)
            pick = np.argmin(best_v, axis=1)[:, None]
        else:
            pick = np.argpartition(best_v, min(k, best_v.shape[1]) - 1, axis=1)[:, :k]
        best_v, best_i = np.take_along_axis(best_v, pick, axis=1), np.take_along_axis(best_i, pick, axis=1)
    return best_i


def _end_gain(qc: np.ndarray, moving: np.ndarray, fixed: np.ndarray) -> np.ndarray:
    """Sub-frame gain of the angle between frame `fixed` and frames around `moving`, by a parabola."""
    f = qc.shape[1]
    rows = np.arange(len(qc))
    inner = np.clip(moving, 1, f - 2)
    ref = qc[rows, fixed]
    ang = [qangle(qc[rows, inner + d], ref) for d in (-1, 0, 1)]
    y0, y1, y2 = ang
    den = y0 - 2 * y1 + y2
    ok = (moving == inner) & (den < 0) & (y1 >= y0) & (y1 >= y2)
    return np.where(ok, -0.125 * (y0 - y2) ** 2 / np.where(ok, den, -1.0), 0.0)


def _sym_index(left: np.ndarray, right: np.ndarray) -> np.ndarray:
    total = left + right
    return np.where(total > 0, 200.0 * np.abs(left - right) / np.where(total > 0, total, 1.0), 0.0)


def _corr(a: np.ndarray, b: np.ndarray) -> float:
    a = (a - a.mean(axis=0)).ravel()
    b = (b - b.mean(axis=0)).ravel()
    den = math.sqrt(float(a @ a) * float(b @ b))
    return float(a @ b / den) if den > 0 else math.nan

"""Weighted synthesis in the frequency domain: interpolation and extrapolation of motions.

    F = F_std + sum_i w_i (F_i - F_std)

per channel and per bin, with amplitudes and phases combined separately and each phase difference
wrapped to (-pi, pi] (the paper's "careful operation of the phases"); the mean of each channel (bin 0)
is blended as a signed value. The fundamental frequency, the per-joint mean rotations, the root's
stride, heading and start point are blended the same way, so every quantity is linear in the weights
and w = 0 / w = 1 give back the standard / the comparison through the same code as every other weight.

Each comparison is first aligned to the standard by one time shift (the same for all joints, so the
coordination between them is kept) that maximises the correlation of their rotation channels; the
output then runs at the weighted shift, so that w = 1 is the comparison in its own timing.

Output, three ways:
* `cycles` (by default the analysed count): a seamless loop of that many whole cycles, its length
  rounded to whole frames and its tempo adjusted to fit exactly (by at most half a frame over the
  loop). A number of cycles that is not a multiple of the analysed count keeps only the whole
  harmonics (the mean cycle), since the cycle-to-cycle variation repeats only over the analysed window.
* `frames`: exactly that many frames at the exact blended tempo, smooth throughout (the same
  drift-free signal a loop plays); its last frame joins its first seamlessly only when the frames
  happen to hold whole windows (info["seamless"]).
* `loop=False`: a clip at the exact blended tempo that keeps each window's own drift, so that weights
  0 and 1 give back the inputs' selected frames themselves (the paper's Figure 6 check); past one
  window it repeats with the data's own seam.

Bins above the output's Nyquist frequency are kept: sampled at the output frames they fold back just
as they did when the inputs were sampled, which is what lets weights 0 and 1 give the inputs' own
frames back (to ~0.005 degrees). Only a blend much faster than an input folds some of that input's
fast (> fps/4, small) content; `harmonics` truncates it when that matters.
"""

from __future__ import annotations

import hashlib
import threading
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from impress.errors import InputError
from impress.motion import MAX_FRAMES, Motion, Skeleton
from impress.rotations import qmul, quat_from_axis_angle
from impress.spectral.channels import (
    UP,
    rotation_channels,
    rotations_from_channels,
    rotations_from_vectors,
    wrap_angle,
)
from impress.spectral.feet import Contacts
from impress.spectral.feet.blend import blend_contacts, check_mode, feet_of_blend
from impress.spectral.limits import clamp_to_limits
from impress.spectral.spectra import Spectrum, analyze, source_label

NEGLIGIBLE = 1e-12  # amplitude below which a bin's phase carries no information
# The documented range of a comparison's weight: any finite w with |w| <= WEIGHT_LIMIT (0 is the
# standard, 1 the comparison; beyond 1 or below 0 extrapolates). Far outside it a blend is no longer
# the input's impression made stronger, only its differences amplified past any human motion.
WEIGHT_LIMIT = 10.0


@dataclass(frozen=True, eq=False)
class BlendResult:
    """A synthesised motion and the facts about how it was made (JSON-compatible `info`, whose keys
    include every ImpressionAPI field: see impress.usd.impression.IMPRESSION_FIELDS), and the plants of
    its feet (impress.spectral.feet.Contacts; None for a skeleton without feet)."""

    motion: Motion
    info: dict
    contacts: Contacts | None = None


def check_comparisons(standard: Spectrum, comps: Sequence[tuple[Spectrum, float]]) -> None:
    """InputError naming the comparison's source unless every (comparison, weight) can be blended with
    the standard: a finite weight within +-WEIGHT_LIMIT, the standard's skeleton and root joint, the
    same number of analysed cycles."""
    for spec, w in comps:
        if not isinstance(spec, Spectrum):
            raise TypeError(f"comparisons must be (Spectrum, weight) pairs, got {type(spec).__name__}")
        if not np.isfinite(w):
            raise InputError(f"weight {w} is not a number", source_label(spec))
        if abs(w) > WEIGHT_LIMIT:
            raise InputError(f"weight {w!r} is outside the range -{WEIGHT_LIMIT:g} .. {WEIGHT_LIMIT:g}",
                             source_label(spec))
        check_skeleton(standard.skeleton, spec.skeleton, source_label(standard), source_label(spec))
        if spec.root != standard.root:
            names = standard.skeleton.names
            raise InputError(
                f"travels with joint {names[spec.root]!r} but the standard with {names[standard.root]!r}",
                source_label(spec),
            )
        if spec.cycles != standard.cycles:
            raise InputError(
                f"analysed over {spec.cycles} cycles but the standard over {standard.cycles}: "
                "analyse every input with the same number of cycles",
                source_label(spec),
            )


def check_skeleton(standard: Skeleton, other: Skeleton, standard_source: str, source: str) -> None:
    """InputError naming `source` unless `other` has the standard's joints and parents."""
    if not other.same_topology(standard):
        raise InputError(
            f"skeleton differs from the standard's ({other.num_joints} joints vs {standard.num_joints}"
            + _first_difference(standard.names, other.names)
            + f"; standard {standard_source}); retarget it onto the standard's skeleton first (impress retarget, "
            "or impress blend --map MAP.toml)",
            source,
        )


def _first_difference(a: Sequence[str], b: Sequence[str]) -> str:
    for i, (x, y) in enumerate(zip(a, b, strict=False)):
        if x != y:
            return f", joint {i} is {y!r} not {x!r}"
    return ", different parents" if len(a) == len(b) else ""


def time_shift(standard: Spectrum, comparison: Spectrum) -> float:
    """Shift in cycles, in [-0.5, 0.5), that best aligns `comparison` to `standard`: the delta that
    maximises the correlation of x_std(phase) with x_cmp(phase + delta) summed over all rotation
    channels, from their whole harmonics (on a grid of 1/256 cycle, then refined by Newton steps)."""
    n = standard.cycles
    j3 = 3 * standard.num_joints
    k = min(standard.coeffs.shape[1], comparison.coeffs.shape[1])
    bins = np.arange(n, k, n)
    if bins.size == 0:
        return 0.0
    harm = bins // n
    cross = (standard.coeffs[:j3, bins] * comparison.coeffs[:j3, bins].conj()).sum(axis=0)  # [H]
    # R(d) = sum_h Re(cross_h exp(-2 pi i h d)) = sum_h Re(conj(cross_h) exp(2 pi i h d)); on the grid
    # d = m / size this is one real inverse FFT (up to a positive factor, which argmax ignores).
    size = max(256, 2 * int(harm[-1]) + 2)
    z = np.zeros(size // 2 + 1, dtype=np.complex128)
    z[harm] = cross.conj()
    r = np.fft.irfft(z, n=size)
    d = int(np.argmax(r)) / size
    om = 2 * np.pi * harm
    for _ in range(4):
        e = cross * np.exp(-1j * om * d)
        g1 = float((om * e.imag).sum())  # R'(d)
        g2 = float(-(om * om * e.real).sum())  # R''(d)
        if g2 >= 0:
            break
        step = min(max(-g1 / g2, -1.0 / size), 1.0 / size)
        d += step
        if abs(step) < 1e-13:
            break
    return float((d + 0.5) % 1.0 - 0.5)


def _length(
    f_blend: float, fps_out: float, n_cyc: int, frames: int | None, cycles: int | None, loop: bool
) -> tuple[int, float, float, bool]:
    """(frames, frequency used, output cycles, whole cycles?) for a loop, a length in frames or a clip."""
    if frames is not None and cycles is not None:
        raise InputError("give the output length as frames or as cycles, not both")
    if frames is not None and int(frames) < 1:
        raise InputError(f"frames must be at least 1, not {frames}")
    if frames is not None and int(frames) > MAX_FRAMES:
        raise InputError(f"frames {frames}: more than the {MAX_FRAMES} frames a motion may have")
    try:
        n_frames, f_used, out_cycles, whole = _length_of(f_blend, fps_out, n_cyc, frames, cycles, loop)
    except (OverflowError, ValueError):  # a length that is no number of frames at all (infinite)
        n_frames, f_used, out_cycles, whole = MAX_FRAMES + 1, f_blend, float(cycles or n_cyc), False
    if n_frames > MAX_FRAMES:
        raise InputError(f"{out_cycles:g} cycles at {fps_out:g} fps are {float(n_frames):.3g} frames, more than the "
                         f"{MAX_FRAMES} a motion may have")
    return n_frames, f_used, out_cycles, whole


def _length_of(
    f_blend: float, fps_out: float, n_cyc: int, frames: int | None, cycles: int | None, loop: bool
) -> tuple[int, float, float, bool]:
    if cycles is not None and int(cycles) < 1:
        raise InputError(f"cycles must be at least 1, not {cycles}")
    if frames is not None:
        n_frames = int(frames)
        return n_frames, f_blend, n_frames * f_blend / fps_out, False
    n_out = n_cyc if cycles is None else int(cycles)
    if loop:
        # A whole number of cycles in a whole number of frames: the tempo is adjusted to fit.
        n_frames = max(2, int(round(n_out * fps_out / f_blend)))
        return n_frames, n_out * fps_out / n_frames, float(n_out), True
    # A clip: every frame whose time falls within the cycles (as the selected range's frames do).
    n_frames = int(np.floor(n_out * fps_out / f_blend - 1e-9)) + 1
    return n_frames, f_blend, n_frames * f_blend / fps_out, False


def synthesize(
    standard: Spectrum,
    comparisons: Sequence[tuple[Spectrum, float]],
    *,
    fps: float | None = None,
    frames: int | None = None,
    cycles: int | None = None,
    harmonics: int | None = None,
    loop: bool = True,
    feet: str = "clean",
) -> BlendResult:
    """Blend the spectra: standard + sum_i w_i (comparison_i - standard), for any number of
    comparisons and any weights (negative or above 1 extrapolate). See the module docstring for the
    output: `cycles` (a seamless loop of whole cycles, the default), `frames` (that many frames at the
    exact blended tempo) or `loop=False` (a clip that reproduces the inputs' own frames at weights 0
    and 1); `fps` (default the standard's); `harmonics` (keep harmonics 1..H of the fundamental;
    default all); `feet`: 'clean' holds the feet on the blend's plants (impress.spectral.feet), 'keep'
    leaves the blend exactly as the spectra give it (its plants are still found and returned)."""
    comps = [(s, float(w)) for s, w in comparisons]
    check_comparisons(standard, comps)
    check_mode(feet)
    fps_out = float(fps or standard.fps)
    if not np.isfinite(fps_out) or fps_out <= 0:
        raise InputError(f"output frame rate must be positive, not {fps}")
    n_cyc = standard.cycles
    j = standard.num_joints
    specs = [standard] + [s for s, _ in comps]
    w = np.array([wt for _, wt in comps], dtype=np.float64)
    n_in = len(specs)

    # ---- tempo and output length ----------------------------------------------------------------------
    freqs = np.array([s.frequency for s in specs])
    f_blend = float(freqs[0] + w @ (freqs[1:] - freqs[0]))
    if not f_blend > 0:
        raise InputError(
            f"the blended fundamental frequency is {f_blend:.3f} Hz: these weights extrapolate too far "
            f"(standard {freqs[0]:.3f} Hz, comparisons {', '.join(f'{f:.3f}' for f in freqs[1:])} Hz)"
        )
    n_frames, f_used, out_cycles, whole = _length(f_blend, fps_out, n_cyc, frames, cycles, loop)
    variation = not whole or int(out_cycles) % n_cyc == 0
    windows = out_cycles / n_cyc
    seamless = whole or bool(loop and round(windows) >= 1 and abs(windows - round(windows)) < 1e-9)

    # ---- alignment, and the coefficients of the channels that move in any input ----------------------
    deltas = np.array([time_shift(standard, s) for s in specs[1:]], dtype=np.float64)
    delta_out = float(w @ deltas)
    k_all = max(s.coeffs.shape[1] for s in specs)
    h_avail = (k_all - 1) // n_cyc
    h_keep = h_avail if harmonics is None else int(harmonics)
    if h_keep < 1:
        raise InputError(f"harmonics must be at least 1, not {harmonics}")
    h_keep = min(h_keep, h_avail)
    k_use = h_keep * n_cyc + 1  # bins 0 .. k_use-1
    active = np.logical_or.reduce([s.active for s in specs])
    rows = np.flatnonzero(active)
    kk = np.arange(1, k_use)
    ac = np.zeros((n_in, rows.size, k_use - 1), dtype=np.complex128)
    for i, s in enumerate(specs):
        k = min(s.coeffs.shape[1], k_use)
        ac[i, :, : k - 1] = s.coeffs[rows, 1:k]
        if i > 0:
            ac[i] *= np.exp((2j * np.pi * deltas[i - 1] / n_cyc) * kk)

    # ---- the blend, per bin: signed means, amplitudes and wrapped phases separately --------------------
    dc = np.stack([s.coeffs[:, 0].real for s in specs])
    dc_out = dc[0] + w @ (dc[1:] - dc[0])
    out = _blend_bins(ac, w)  # [R, k_use-1], bins 1..k_use-1
    if not variation:
        out[:, kk % n_cyc != 0] = 0.0

    # ---- evaluate the series at the output frames (channel rows [C,L]) -------------------------------
    u = np.arange(n_frames) * (f_used / fps_out)  # cycles since the start
    x = np.repeat(dc_out[:, None], n_frames, axis=1)
    if rows.size:
        x[rows] += _evaluate(out, n_cyc, delta_out, n_frames, f_used / fps_out, out_cycles if whole else None)

    # Drift: the root's travel goes on (the walk walks); every other channel's drift is spread over
    # the window for a loop (its seam closes; the mean is kept) or repeats with each window for a clip
    # (as the data itself does).
    trends = np.stack([s.trend for s in specs])
    trend = trends[0] + w @ (trends[1:] - trends[0])
    travel = np.zeros(dc_out.size, dtype=bool)
    r = standard.root
    travel[[3 * j + 3 * r, 3 * j + 3 * r + 2]] = True
    x[travel] += np.outer(trend[travel], u)
    if loop:
        x[~travel] += trend[~travel, None] * (n_cyc / 2.0)
    else:
        x[~travel] += np.outer(trend[~travel], np.mod(u, n_cyc))

    motion, clamped, heading = _to_motion(standard, comps, w, x, fps_out, j)
    ch, sh = np.cos(heading), np.sin(heading)
    sx, sz = trend[travel]
    stride = np.array([ch * sx + sh * sz, -sh * sx + ch * sz])  # metres per cycle, world x, z
    info = _info(standard, comps, w, deltas, f_blend, f_used, n_frames, out_cycles, h_keep, clamped,
                 seamless, variation, fps_out)
    info.update(
        heading_deg=float(np.degrees(heading)),
        stride=[float(v) for v in stride],
        speed=float(np.hypot(*stride) * f_used),
        loop_travel=[float(v) for v in stride * out_cycles],
    )
    contacts = blend_contacts(standard, comps, deltas, motion, step=f_used / fps_out, shift=delta_out,
                              whole_cycles=variation, cyclic=seamless)
    motion, feet_info = feet_of_blend(standard, motion, contacts, feet, stride * out_cycles if seamless else None)
    info.update(feet_info)
    return BlendResult(motion=motion, info=info, contacts=contacts)


def _blend_bins(ac: np.ndarray, w: np.ndarray) -> np.ndarray:
    """[n_in,R,K] aligned coefficients (the standard's first) and [n_in-1] weights -> [R,K] blended
    coefficients: amplitudes blended as values, phases by their wrapped differences.

    Phases are taken relative to a base phasor: the angle of c_i conj(base) is the phase difference
    already wrapped to (-pi, pi], one arctan2 per bin and comparison and no explicit wrap. A bin without
    amplitude has no phase: the base is the standard's bin or, where it has none, the first
    comparison's that has one; a comparison without one takes the base's (difference 0), so that it
    does not drag the others' phases."""
    n_in = ac.shape[0]
    amp = np.abs(ac)
    amp_out = amp[0].copy()
    for i in range(1, n_in):
        amp_out += w[i - 1] * (amp[i] - amp[0])
    base, base_amp = ac[0], amp[0]
    for i in range(1, n_in):
        none = base_amp <= NEGLIGIBLE
        base, base_amp = np.where(none, ac[i], base), np.where(none, amp[i], base_amp)
    # (where no input has a phase the blended amplitude is negligible too: the bin is left 0)
    unit = base / np.maximum(base_amp, 1e-300)
    out = amp_out * unit
    if n_in > 1:
        turn = np.zeros(amp_out.shape)
        for i in range(1, n_in):
            diff = np.angle(ac[i] * unit.conj())
            diff[amp[i] <= NEGLIGIBLE] = 0.0
            diff *= w[i - 1]
            turn += diff
        out *= np.exp(1j * turn)
    return out


def _evaluate(
    coeffs: np.ndarray, n_cyc: int, delta: float, n_frames: int, step: float, loop_cycles: float | None
) -> np.ndarray:
    """[R,K'] one-sided coefficients of bins 1..K' -> [R,L] values Re sum_k b_k e^{2 pi i k (n step -
    delta) / N} at frames n = 0..L-1. A loop of whole cycles puts every bin on a whole number of turns
    per L frames, so the sum is one inverse FFT of length L (bins folded modulo L, which is what
    sampling does); a clip evaluates the series directly."""
    kk = np.arange(1, coeffs.shape[1] + 1)
    shifted = coeffs * np.exp((-2j * np.pi * delta / n_cyc) * kk)
    if loop_cycles is not None:
        n_out = int(round(loop_cycles))
        turns = kk * n_out  # turns of bin k over the loop, times N
        keep = turns % n_cyc == 0
        idx = turns[keep] // n_cyc
        size = -(-(int(idx[-1]) + 1) // n_frames) * n_frames if idx.size else n_frames
        z = np.zeros((coeffs.shape[0], size), dtype=np.complex128)
        z[:, idx] = shifted[:, keep]
        z = z.reshape(coeffs.shape[0], -1, n_frames).sum(axis=1)
        # Re(ifft(z) L) is the real inverse FFT of z's Hermitian part, (z_m + conj(z_-m)) / 2: half the work.
        half = n_frames // 2 + 1
        herm = z[:, :half] + z[:, (-np.arange(half)) % n_frames].conj()
        herm *= 0.5 * n_frames
        return np.fft.irfft(herm, n=n_frames, axis=1)
    phase = np.arange(n_frames) * step
    e = np.exp((2j * np.pi / n_cyc) * np.outer(kk, phase))
    return (shifted @ e).real


def _to_motion(
    standard: Spectrum, comps: Sequence[tuple[Spectrum, float]], w: np.ndarray, x: np.ndarray, fps_out: float, j: int
) -> tuple[Motion, int, float]:
    """Channel values [C,L] back to a Motion over the standard's skeleton; also the samples clamped
    and the blended heading (radians about +Y)."""
    n = x.shape[1]
    r = standard.root
    specs = [s for s, _ in comps]

    # Mean rotations: standard * exp(sum w_i log(standard^-1 comparison_i)), per joint.
    mean0 = standard.mean_rotations
    if specs:
        rel = rotation_channels(np.stack([s.mean_rotations for s in specs]), mean0)  # [n,J,3]
        mean = rotations_from_channels(np.tensordot(w, rel, axes=1)[None], mean0)[0]
    else:
        mean = mean0

    # Root travel: start point and heading blended (the stride is in the channels' drift).
    heading = float(standard.heading)
    origin = standard.origin
    if specs:
        heading += float(w @ wrap_angle(np.array([s.heading for s in specs]) - standard.heading))
        origin = origin + w @ (np.stack([s.origin for s in specs]) - origin)

    # The root's heading turns its mean rotation: yaw * (mean * exp(r)) = (yaw * mean) * exp(r).
    mean = mean.copy()
    mean[r] = qmul(quat_from_axis_angle(UP, heading), mean[r])
    quats = rotations_from_vectors(x[: 3 * j].reshape(j, 3, n), mean)

    trans = np.ascontiguousarray(x[3 * j :].reshape(j, 3, n).transpose(2, 0, 1))
    ch, sh = np.cos(heading), np.sin(heading)
    hx, hz = trans[:, r, 0].copy(), trans[:, r, 2].copy()
    trans[:, r, 0] = origin[0] + ch * hx + sh * hz
    trans[:, r, 2] = origin[2] - sh * hx + ch * hz

    quats, clamped = clamp_to_limits(quats, standard.skeleton.limits)
    meta = {k: v for k, v in standard.metadata.items() if k in ("units",)}
    meta["blend"] = True
    return Motion(standard.skeleton, fps_out, trans, quats, metadata=meta), clamped, heading


def _info(standard, comps, w, deltas, f_blend, f_used, n_frames, out_cycles, h_keep, clamped, seamless,
          variation, fps_out) -> dict:
    specs = [s for s, _ in comps]
    return {
        "names": [s.name for s in specs],
        "weights": [float(v) for v in w],
        "standard": standard.source,
        "standard_name": standard.name,
        "comparisons": [s.source for s in specs],
        "standard_range": list(standard.frame_range),
        "comparison_ranges": [list(s.frame_range) for s in specs],
        "standard_frequency": float(standard.frequency),
        "comparison_frequencies": [float(s.frequency) for s in specs],
        "blended_frequency": float(f_blend),
        "frequency": float(f_used),
        "cycles": int(standard.cycles),
        "output_cycles": float(out_cycles),
        "frames": int(n_frames),
        "fps": float(fps_out),
        "harmonics": int(h_keep),
        "clamped_samples": int(clamped),
        "periodicity": [float(standard.selection.periodicity_deg)]
        + [float(s.selection.periodicity_deg) for s in specs],
        "time_shifts": [float(d) for d in deltas],
        "seamless": bool(seamless),
        "cycle_variation": bool(variation),
        "root": standard.skeleton.names[standard.root],
    }


def blend(
    standard: Motion,
    comparisons: Sequence[tuple[Motion, float]],
    *,
    cycles: int = 3,
    frame_range: tuple[int, int] | None = None,
    comparison_ranges: Sequence[tuple[int, int] | None] | None = None,
    out_cycles: int | None = None,
    **kw,
) -> BlendResult:
    """analyze() every motion (`cycles` cycles; the standard within frame_range, comparison i within
    comparison_ranges[i]; each analysis remembered by the motion's content, so that blending the same
    motions at many weights analyses them once) and synthesize() them: `out_cycles` is synthesize's `cycles` (the output
    loop's), remaining keywords (fps, frames, harmonics, loop) go to synthesize() as they are."""
    ranges = list(comparison_ranges) if comparison_ranges is not None else [None] * len(comparisons)
    if len(ranges) != len(comparisons):
        raise ValueError("one comparison range per comparison")
    for m, _ in comparisons:
        check_skeleton(standard.skeleton, m.skeleton, _source(standard), _source(m))
    std = _analysis(standard, cycles, frame_range)
    specs = [(_analysis(m, cycles, rg), w) for (m, w), rg in zip(comparisons, ranges, strict=True)]
    return synthesize(std, specs, cycles=out_cycles, **kw)


_CACHE: OrderedDict[tuple, Spectrum] = OrderedDict()
_CACHE_SIZE = 32
_CACHE_LOCK = threading.Lock()  # blend() may run in a Dask worker's threads


def _analysis(motion: Motion, cycles: int, frame_range: tuple[int, int] | None) -> Spectrum:
    """analyze(), remembered by the motion's content (a digest of its arrays, frame rate and skeleton),
    so that blending the same motions at many weights analyses each of them once."""
    h = hashlib.blake2b(digest_size=16)
    for a in (motion.translations, motion.rotations, motion.skeleton.offsets, motion.skeleton.parents):
        h.update(np.ascontiguousarray(a).tobytes())
    h.update(repr((motion.fps, motion.skeleton.names, str(motion.metadata.get("source", "")))).encode())
    if motion.skeleton.limits is not None:
        h.update(np.ascontiguousarray(motion.skeleton.limits).tobytes())
    key = (h.digest(), int(cycles), None if frame_range is None else tuple(int(v) for v in frame_range))
    with _CACHE_LOCK:
        spec = _CACHE.get(key)
        if spec is not None:
            _CACHE.move_to_end(key)
            return spec
    spec = analyze(motion, cycles=cycles, frame_range=frame_range)
    with _CACHE_LOCK:
        _CACHE[key] = spec
        while len(_CACHE) > _CACHE_SIZE:
            _CACHE.popitem(last=False)
    return spec


def _source(motion: Motion) -> str:
    return str(motion.metadata.get("source", "")) or "motion"

"""Spectra of the selected cycles of a motion, on a per-cycle phase grid.

`analyze(motion)` does, once per input, everything that does not depend on the other motions of a
blend: cycle selection (cycles.py), channels (channels.py), resampling of the selected N cycles onto
a grid of M samples per cycle (so that bin k of every motion is harmonic k/N of its own fundamental,
whatever its frequency: the paper's spectrum extension/compression), and one real FFT over all
channels at once. The result, a Spectrum, is small, picklable and reused by every blend.

Channels, in order: 3 rotation-vector channels per joint (relative to the joint's mean rotation over
the range), then 3 local-translation channels per joint. The travelling root (channels.moving_root)
is described in a canonical frame: its start point and heading are taken out, its horizontal position
becomes the periodic residual after the per-cycle stride (metres per cycle, a vector along +Z) is
taken out, so that a walk blends its stride and its sway separately and still walks. Its height is an
ordinary periodic channel.

Before the FFT each channel's drift over the range (its value at the end minus its value at the
start, per cycle) is taken out, so that the series has no jump at the window's seam to ring at.

Coefficients are one-sided Fourier series coefficients: x(phase) = Re sum_k b[k] exp(2 pi i k phase/N)
with phase in cycles from the start of the range, so spectra of different grid sizes line up bin by
bin and can be evaluated at any phase.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
from scipy.fft import rfft

from impress.errors import InputError
from impress.motion import Motion, Skeleton
from impress.rotations import qmean, qmul, quat_from_axis_angle
from impress.spectral.channels import UP, heading_of, moving_root, rotation_vectors
from impress.spectral.cycles import CycleSelection, FrameSpline, select_cycles
from impress.spectral.feet import PlantTiming, find_feet, window_timing

MIN_SAMPLES_PER_CYCLE = 64
# Grid samples per source frame, at least: the spectrum then holds the data's content up to 1.5x its
# frame Nyquist, so the spline's own content above it folds back at the input's frames as it did when
# sampled. Weights 0 and 1 give the walks back to 0.0105 degrees RMS at worst, as with 2.0 (1.25:
# 0.0118); each blend has a quarter fewer bins than with 2.0.
OVERSAMPLE = 1.5
MAX_TURN = np.radians(170.0)  # beyond this from its mean a joint's rotation vector could wrap at 180
STATIC_AMPLITUDE = 1e-9  # channels whose harmonics are all below this are evaluated as constants


def _grid_size(period_frames: float) -> int:
    """Samples per cycle: even, 2^a 3^b 5^c (fast FFT sizes), >= OVERSAMPLE * period and >= 64."""
    return _fast_even_size(max(MIN_SAMPLES_PER_CYCLE, int(np.ceil(OVERSAMPLE * period_frames))))


@lru_cache(maxsize=256)
def _fast_even_size(need: int) -> int:
    """The smallest even 2^a 3^b 5^c >= need."""
    best = None
    for a in range(1, 14):
        for b in range(0, 9):
            for c in range(0, 6):
                n = 2**a * 3**b * 5**c
                if n >= need and (best is None or n < best):
                    best = n
                if n >= need:
                    break
    return int(best)


@dataclass(frozen=True, eq=False)
class Spectrum:
    """The analysed selected cycles of one motion (see the module docstring).

    coeffs: [C,K] complex one-sided Fourier coefficients over the N-cycle window (C = 6 J channels:
        rotation vectors, then local translations; bin k is harmonic k/N of the fundamental).
    active: [C] bool, channels with any non-constant content.
    mean_rotations: [J,4] per-joint mean rotation (scipy x,y,z,w), the root's in its canonical heading.
    root: the travelling root joint; heading: its travel direction (rad about +Y, 0 = +Z); origin:
        [3] its translation at the start of the range; stride: [2] canonical (x, z) metres per cycle.
    trend: [C] per-cycle drift of each channel over the range (taken out before the FFT; the root's
        canonical x, z entries are its stride).
    selection: the CycleSelection (start frame, period, cycles, score, periodicity).
    samples_per_cycle: M, the phase grid's samples per cycle (even, >= 64 and >= 1.5 times the frames per
        cycle); name, source, metadata: the impression name, the file and the motion's metadata.
    feet: the plants of the feet over the selected cycles, in their phase (impress.spectral.feet:
        detected on the whole take), None for a skeleton without two feet.
    """

    skeleton: Skeleton
    fps: float
    selection: CycleSelection
    samples_per_cycle: int
    coeffs: np.ndarray
    active: np.ndarray
    mean_rotations: np.ndarray
    root: int
    heading: float
    origin: np.ndarray
    stride: np.ndarray
    trend: np.ndarray
    name: str = ""
    source: str = ""
    metadata: dict = field(default_factory=dict)
    feet: PlantTiming | None = None

    @property
    def frequency(self) -> float:
        """Fundamental frequency of the selected cycles, Hz."""
        return self.selection.frequency

    @property
    def cycles(self) -> int:
        return self.selection.cycles

    @property
    def frame_range(self) -> tuple[int, int]:
        return self.selection.frame_range

    @property
    def num_joints(self) -> int:
        return self.skeleton.num_joints

    @property
    def harmonics(self) -> int:
        """Highest whole harmonic of the fundamental the grid holds."""
        return (self.coeffs.shape[1] - 1) // self.cycles

    def evaluate(self, phase: np.ndarray) -> np.ndarray:
        """[L] phases (cycles from the range start, 0 <= phase < N) -> [L,C] channel values: the series
        plus the drift, i.e. the channels of the selected range itself (for inspection and plots; the
        root's x, z in its canonical frame, relative to its start)."""
        phase = np.asarray(phase, dtype=np.float64)
        k = np.arange(self.coeffs.shape[1])
        e = np.exp(2j * np.pi * np.outer(phase, k) / self.cycles)
        return (e @ self.coeffs.T).real + np.outer(phase, self.trend)


def _name_of(motion: Motion, source: str) -> str:
    meta = motion.metadata
    for key in ("impression", "name", "style"):
        if isinstance(meta.get(key), str) and meta[key]:
            return meta[key]
    return os.path.splitext(os.path.basename(source))[0] if source else ""  # Path(source).stem, cheaper


def analyze(
    motion: Motion,
    *,
    cycles: int = 3,
    frame_range: tuple[int, int] | None = None,
    name: str | None = None,
    feet_joints: Mapping[str, Sequence[str]] | None = None,
) -> Spectrum:
    """Select `cycles` whole cycles of `motion` (within frame_range [start, end) when given) and compute
    their spectra. Done once per input; the Spectrum is what synthesize() blends. Its feet (their plants
    in the cycles' phase) are found by name, or given: `feet_joints` {'L': [heel, toe], 'R': [...]}.

    InputError (naming the source) when the motion has no stable period or holds too few cycles."""
    source = str(motion.metadata.get("source", "")) or "motion"
    f, j = motion.num_frames, motion.skeleton.num_joints
    if f < 8:
        raise InputError(f"too short to blend: {f} frames", source)
    lo, hi = (0, f) if frame_range is None else (int(frame_range[0]), int(frame_range[1]))
    if not (0 <= lo < hi <= f):
        raise InputError(f"frame range {lo}:{hi} is outside the motion's frames 0:{f}", source)

    # Detection on rotation channels relative to a central rotation of the searched range (the
    # normalised hemisphere-aligned sum: any central reference serves to find a period). Channel-major
    # [C,frames] / [C,grid] arrays from here: rows are whole channels for the spline, the FFT and the
    # selection of the channels that vary.
    quats = motion.rotations
    rot_all = rotation_vectors(quats[lo:hi], qmean(quats[lo:hi], exact=False)).reshape(3 * j, hi - lo)
    moving = np.flatnonzero(rot_all.std(axis=1) > 1e-4)
    if not moving.size:
        raise InputError("no stable period: no joint rotates", source)
    if hi - lo == f:
        det = rot_all[moving]
    else:
        det = np.zeros((moving.size, f))
        det[:, lo:hi] = rot_all[moving]
    sel = select_cycles(det.T, motion.fps, cycles=cycles, frame_range=(lo, hi), source=source)

    # Channels over the frames the selected range needs (one frame beyond its end for the spline).
    a = sel.start
    b = min(int(np.ceil(sel.end)) + 2, f)
    a0 = max(a - 2, 0)
    mean = qmean(quats[a:b])
    values = np.empty((6 * j, b - a0))
    rot = rotation_vectors(quats[a0:b], mean, out=values[: 3 * j].reshape(j, 3, b - a0))
    values[3 * j :].reshape(j, 3, b - a0)[...] = motion.translations[a0:b].transpose(1, 2, 0)
    turn_max = np.sqrt(np.einsum("jcf,jcf->jf", rot, rot).max(axis=1))  # [J] farthest from the mean, radians
    if turn_max.max() > MAX_TURN:
        jj = int(np.argmax(turn_max))
        raise InputError(
            f"joint {motion.skeleton.names[jj]!r} turns {np.degrees(turn_max[jj]):.0f} degrees away from its "
            f"mean rotation in frames {sel.frame_range[0]}:{sel.frame_range[1]}: a spin or a turn, not a "
            "periodic swing, cannot be blended as one",
            source,
        )
    m = _grid_size(sel.period)
    g = sel.cycles * m
    grid = sel.start + np.arange(g + 1) * (sel.period / m)  # + the end point, for the stride
    # Only the channels that vary, and the root's x, z (which the canonical frame below changes), are
    # sampled and transformed: every other channel is a constant, its value its mean.
    r = moving_root(motion)
    cx, cz = 3 * j + 3 * r, 3 * j + 3 * r + 2
    cols = np.ptp(values, axis=1) > 0
    cols[[cx, cz]] = True
    rows = np.flatnonzero(cols)
    sampled = FrameSpline(a0, values[rows], channels_first=True).sample(grid)  # [R,g+1]
    ix, iz = int(np.searchsorted(rows, cx)), int(np.searchsorted(rows, cz))

    # Canonical root: origin and heading out, stride out of its horizontal position (the range starts
    # on a whole frame, where the spline is the data itself).
    origin = values[cx : cx + 3, a - a0].copy()
    travel = (sampled[[ix, iz], g] - sampled[[ix, iz], 0]) / sel.cycles
    heading = heading_of(travel)
    ch, sh = np.cos(heading), np.sin(heading)
    hx, hz = sampled[ix] - origin[0], sampled[iz] - origin[2]
    sampled[ix] = ch * hx - sh * hz  # turned by -heading about +Y
    sampled[iz] = sh * hx + ch * hz
    # Per-cycle drift of every channel over the range (for the root's x, z: its stride). Taking it
    # out makes each channel continuous at the seam of the window, so the Fourier series has no jump
    # to ring at; it is blended linearly and added back (travel) or spread (loops) at synthesis.
    trend = np.zeros(6 * j)
    trend[rows] = (sampled[:, g] - sampled[:, 0]) / sel.cycles
    series = sampled[:, :g]
    series -= np.outer(trend[rows], np.arange(g) / m)
    stride = trend[[cx, cz]].copy()
    mean[r] = qmul(quat_from_axis_angle(UP, -heading), mean[r])

    # One-sided Fourier coefficients: rfft / g, the bins between 0 and Nyquist (their own conjugates'
    # halves) doubled.
    scale = np.full(g // 2 + 1, 2.0 / g)
    scale[0] = 1.0 / g
    if g % 2 == 0:
        scale[-1] = 1.0 / g
    sub = rfft(series, axis=1)
    sub *= scale
    spec = np.zeros((6 * j, g // 2 + 1), dtype=np.complex128)  # [C,K]
    spec[rows] = sub
    spec[~cols, 0] = values[~cols, 0]  # constants: the mean is the value
    active = np.zeros(6 * j, dtype=bool)
    active[rows] = np.abs(sub[:, 1:]).max(axis=1) > STATIC_AMPLITUDE
    src_name = name if name is not None else _name_of(motion, source if source != "motion" else "")
    try:
        feet = find_feet(motion.skeleton, feet_joints)
    except InputError as exc:
        raise InputError(exc.detail, source if source != "motion" else None) from None
    return Spectrum(
        skeleton=motion.skeleton,
        fps=motion.fps,
        selection=sel,
        samples_per_cycle=m,
        coeffs=spec,
        active=active,
        mean_rotations=mean,
        root=r,
        heading=heading,
        origin=origin,
        stride=stride,
        trend=trend,
        name=src_name,
        source=source if source != "motion" else "",
        metadata=dict(motion.metadata),
        feet=None if feet is None else window_timing(motion, feet, sel.start, sel.period, sel.cycles),
    )


def source_label(spectrum: Spectrum) -> str:
    """The spectrum's source path (or name) for messages."""
    return spectrum.source or spectrum.name or "motion"


"""Fundamental frequency, periodicity score and spectral energy by harmonic of a motion's joint
rotations.

The period is found by the spectral stage's own cycle detection (impress.spectral.cycles.select_cycles
on the rotation channels relative to each joint's mean, as impress.spectral.spectra.analyze uses them),
so what the analysis measures on a blended variant is what the blend would measure and record. Where
the blend refuses a motion (too short, or it does not repeat) the analysis reports NaN instead of
failing. The harmonic energies come from a least-squares fit of a harmonic series of that fundamental
(plus mean and linear trend) to every channel.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from impress.errors import InputError
from impress.rotations import qmean
from impress.spectral.channels import rotation_channels
from impress.spectral.cycles import select_cycles

MOVING_RAD = 1e-4  # channels with a smaller standard deviation are left out (as the blend does)


@dataclass(frozen=True)
class Periodicity:
    """fundamental_hz: NaN when no period was found; score: normalised autocorrelation at the period
    (1 = the motion repeats exactly); harmonic_energy: [K] share of the rotation channels' variance
    carried by harmonics 1..K of the fundamental (NaN without a fundamental)."""

    fundamental_hz: float
    score: float
    harmonic_energy: np.ndarray


def harmonic_fit(x: np.ndarray, fps: float, freq: float, harmonics: int) -> tuple[np.ndarray, float]:
    """Least-squares fit of x [F,C] by mean + linear trend + `harmonics` harmonics of `freq` (Hz).
    Returns ([K] variance carried by each harmonic, summed over channels; residual sum of squares)."""
    t = np.arange(x.shape[0]) / fps
    phase = 2 * np.pi * freq * t[:, None] * np.arange(1, harmonics + 1)
    a = np.concatenate([np.ones((len(t), 1)), t[:, None] - t.mean(), np.cos(phase), np.sin(phase)], axis=1)
    coef, *_ = np.linalg.lstsq(a, x, rcond=None)
    resid = x - a @ coef
    c, s = coef[2 : 2 + harmonics], coef[2 + harmonics :]
    return 0.5 * ((c * c) + (s * s)).sum(axis=1), float((resid * resid).sum())


def measure_periodicity(quats: np.ndarray, fps: float, harmonics: int = 6) -> Periodicity:
    """Periodicity of local joint rotations quats [F,J,4] sampled at fps."""
    f, j = quats.shape[:2]
    nan = Periodicity(math.nan, math.nan, np.full(harmonics, np.nan))
    if f < 8:
        return nan
    ch = rotation_channels(quats, qmean(quats)).reshape(f, 3 * j)
    ch = ch[:, ch.std(axis=0) > MOVING_RAD]
    if ch.shape[1] == 0:
        return nan
    try:
        sel = select_cycles(ch, fps, cycles=1)
    except InputError:
        return nan
    freq = float(sel.frequency)
    # harmonics below the Nyquist limit of the sampling, and no more than the frames can determine
    k = max(1, min(harmonics, int(0.5 * sel.period - 1e-9), (f - 3) // 2))
    energy, rss = harmonic_fit(ch, fps, freq, k)
    frac = np.full(harmonics, np.nan)
    frac[:k] = energy / (energy.sum() + rss / f)  # shares of (fitted + residual) variance: they sum to <= 1
    return Periodicity(freq, float(sel.score), frac)

"""Cycle detection: the fundamental period of an approximately periodic motion, and the selection of
a range of a whole number of cycles in it.

1. The normalised autocorrelation of the rotation channels together gives the period to a frame: the
   shortest lag whose correlation is within 10% of the best one (so that twice the period, which
   correlates as well, is not taken for it). A best correlation below 0.5 means the motion does not
   repeat: it is refused with a message, not blended into garbage.
2. The period is refined below a frame by minimising the mean squared difference between the motion
   and itself one period later (cubic interpolation between frames), over the same frames for every
   candidate period (a smooth cost, minimised exactly: a grid, then Newton steps on its polynomial).
3. Among all start frames, the range of N cycles is the one whose first and last cycles agree best and
   whose end joins its start most smoothly (value and velocity): the seam of the loop made from it.
   The period is then refined once more on that range alone.
4. Periodicity is reported as the RMS difference (degrees) between the first and the last selected
   cycle, over the rotation channels that carry the motion (those whose spread is at least a tenth of
   the largest; the same channels steps 1-3 use).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy.fft import irfft, next_fast_len, rfft
from scipy.linalg.lapack import dgtsv

from impress.errors import InputError

MIN_SCORE = 0.5  # normalised autocorrelation at the period below which a motion "does not repeat"
MIN_PERIOD_S = 0.2  # shortest period considered (seconds), and at least 3 frames
REFINE_GRID = 256  # points of the period search within its span (then Newton steps from the best)
REFINE_BLOCK = 8192  # frames of the refinement's residuals held at once (a long take's, in blocks)

# Anti-diagonals of a 4x4 Gram matrix of cubic coefficients ordered w^3, w^2, w, 1 -> the 7 coefficients
# of w^6 .. w^0 of the squared residual.
_ANTI_DIAGONALS = np.zeros((16, 7))
for _i in range(4):
    for _j in range(4):
        _ANTI_DIAGONALS[4 * _i + _j, _i + _j] = 1.0


@dataclass(frozen=True)
class CycleSelection:
    """A range of `cycles` whole cycles: frames [start, start + cycles * period) of the motion.

    start: first frame (integer); period: frames per cycle (fractional); fps: the motion's frame rate;
    score: normalised autocorrelation at the period (1 = repeats exactly); periodicity_deg: RMS
    difference between the first and last cycle, degrees; frame_range: the whole frames the range
    covers, [start, end) with end exclusive."""

    start: int
    period: float
    cycles: int
    fps: float
    score: float
    periodicity_deg: float

    @property
    def frequency(self) -> float:
        """Fundamental frequency, Hz."""
        return self.fps / self.period

    @property
    def end(self) -> float:
        """Fractional frame where the range ends (start + cycles * period)."""
        return self.start + self.cycles * self.period

    @property
    def frame_range(self) -> tuple[int, int]:
        return self.start, int(np.floor(self.end - 1e-9)) + 1


class FrameSpline:
    """Cubic spline through samples at whole frames x0, x0 + 1, ... (not-a-knot ends): the same curve as
    scipy's CubicSpline(x0 + arange(n), y, axis=0), built and evaluated without its generic machinery
    (a tridiagonal solve for the knot slopes and Horner on gathered or sliced coefficients), which is
    most of the cost of cycle selection otherwise. y [n,C] (n >= 4), or [C,n] with channels_first;
    evaluations [T,C] (views of channel-major [C,T] results: `sample` gives those themselves)."""

    def __init__(self, x0: float, y: np.ndarray, channels_first: bool = False):
        yt = np.asarray(y, dtype=np.float64)
        if not channels_first:
            yt = np.ascontiguousarray(yt.T)  # channel rows: every pass below contiguous
        nc, n = yt.shape
        self.x0, self.n = float(x0), n
        slope = yt[:, 1:] - yt[:, :-1]
        # Horner coefficients per interval (and one more: the last knot, for whole-frame slices that end
        # on it) of the local offset w in [0, 1], highest power first, as c[power][channel][interval].
        c = np.empty((4, nc, n))
        # The knot slopes s: s[i-1] + 4 s[i] + s[i+1] = 3 (slope[i-1] + slope[i]), not-a-knot at both ends
        # (CubicSpline's banded system with unit spacing), solved in place in c[2]: [C,n] row-major is
        # LAPACK's [n,C] column-major.
        rhs = c[2]
        np.multiply(slope[:, :-1] + slope[:, 1:], 3.0, out=rhs[:, 1:-1])
        rhs[:, 0] = (5.0 * slope[:, 0] + slope[:, 1]) / 2.0
        rhs[:, -1] = (slope[:, -2] + 5.0 * slope[:, -1]) / 2.0
        dl, d, du = _not_a_knot_matrix(n)
        _, _, _, st, info = dgtsv(dl, d, du, rhs.T, 0, 0, 0, 1)
        if info != 0:
            raise np.linalg.LinAlgError(f"spline solve failed ({info})")
        if not np.may_share_memory(st, rhs):  # solved in place, as asked; else a copy came back
            rhs[...] = st.T
        sl = rhs
        t = c[0, :, :-1]
        np.subtract(sl[:, :-1] + sl[:, 1:], 2.0 * slope, out=t)
        np.subtract(slope - sl[:, :-1], t, out=c[1, :, :-1])
        c[:2, :, -1] = 0.0
        c[3] = yt
        self.c = c

    @property
    def x(self) -> np.ndarray:
        return self.x0 + np.arange(self.n, dtype=np.float64)

    def sample(self, t: np.ndarray | float, nu: int = 0) -> np.ndarray:
        """Value (nu=0) or first derivative (nu=1) at frames t [T] (extrapolated outside): [C,T]."""
        u = np.asarray(t, dtype=np.float64) - self.x0
        i = np.clip(np.floor(u), 0, self.n - 2).astype(np.intp)
        # Each power's coefficients gathered as Horner needs them: a [C,T] temporary at a time rather
        # than one [4,C,T] gather (the resampling of a range is ~0.5 MB of them).
        return self._horner(lambda p: self.c[p].take(i, axis=1), u - i, nu)

    def __call__(self, t: np.ndarray | float, nu: int = 0) -> np.ndarray:
        """Value (nu=0) or first derivative (nu=1) at frames t [T] (extrapolated outside): [T,C]."""
        return self.sample(t, nu).T

    def shifted(self, first: int, count: int, offset: float, nu: int = 0) -> np.ndarray:
        """Value or derivative at frames x0 + first + k + offset, k = 0..count-1 (offset >= 0), [count,C]:
        one slice of intervals at one local offset, no gather. The points must lie within the knots."""
        k = int(np.floor(offset))
        w = offset - k
        i0 = first + k
        if i0 < 0 or i0 + count > self.n or (w > 0 and i0 + count > self.n - 1):
            return self(self.x0 + first + np.arange(count) + offset, nu)
        if w == 0.0:  # at the knots: the data and the knot slopes themselves (what Horner gives there)
            return self.c[3 - nu, :, i0 : i0 + count].T
        return self._horner(lambda p: self.c[p, :, i0 : i0 + count], w, nu).T

    @staticmethod
    def _horner(coef, w, nu: int) -> np.ndarray:
        """Value or first derivative from coef(p), the [C,...] coefficients of power p (w^3 first)."""
        if nu == 0:
            v = coef(0) * w
            v += coef(1)
            v *= w
            v += coef(2)
            v *= w
            v += coef(3)
            return v
        v = (3.0 * w) * coef(0)
        v += 2.0 * coef(1)
        v *= w
        v += coef(2)
        return v


@lru_cache(maxsize=64)
def _not_a_knot_matrix(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sub-, main and super-diagonal of the not-a-knot spline system on n unit-spaced knots."""
    d = np.full(n, 4.0)
    d[0] = d[-1] = 1.0
    du = np.ones(n - 1)
    dl = np.ones(n - 1)
    du[0] = 2.0
    dl[-1] = 2.0
    for v in (dl, d, du):
        v.flags.writeable = False
    return dl, d, du


def normalised_autocorrelation(x: np.ndarray) -> np.ndarray:
    """[F,C] -> [F]: sum over channels of x[t].x[t+lag], divided by the energies of the two overlapping
    parts, so that a signal that repeats exactly after `lag` scores 1 however short the overlap."""
    f = x.shape[0]
    # Zero-padded to a fast FFT size of at least 2F - 1 (no wrap-around; 2F itself can be twice a prime).
    nfft = next_fast_len(2 * f - 1, real=True)
    spec = rfft(np.ascontiguousarray(x.T), n=nfft, axis=1)  # channel rows: contiguous transforms
    acf = irfft((spec.real**2 + spec.imag**2).sum(axis=0), n=nfft)[:f]
    energy = np.cumsum((x * x).sum(axis=1))
    head = energy[::-1]  # sum over t <= F-1-lag
    tail = energy[-1] - np.concatenate([[0.0], energy[:-1]])  # sum over t >= lag
    return acf / np.sqrt(np.maximum(head * tail, 1e-300))


def coarse_period(x: np.ndarray, fps: float, max_lag: int, source: str = "motion") -> tuple[int, float]:
    """Period in whole frames and its autocorrelation score; InputError when nothing repeats."""
    f = x.shape[0]
    min_lag = max(3, int(np.ceil(MIN_PERIOD_S * fps)))
    max_lag = min(max_lag, f - 2)
    if max_lag <= min_lag:
        raise InputError(f"too short to find a period: {f} frames at {fps:g} fps", source)
    r = normalised_autocorrelation(x)
    lags = np.arange(min_lag, max_lag + 1)
    inner = r[lags]
    left, right = r[lags - 1], r[np.minimum(lags + 1, f - 1)]
    peaks = lags[(inner >= left) & (inner >= right) & (inner > 0)]
    if peaks.size == 0:
        raise InputError(f"no stable period: the motion does not repeat within {max_lag / fps:.2f} s "
                         f"({f} frames searched)", source)
    best = float(r[peaks].max())
    if best < MIN_SCORE:
        raise InputError(
            f"no stable period: the motion does not repeat (best autocorrelation {best:.2f} at "
            f"{peaks[np.argmax(r[peaks])] / fps:.2f} s; at least {MIN_SCORE} needed; a periodic part of it "
            "can be chosen by its frame range)",
            source,
        )
    lag = int(peaks[np.flatnonzero(r[peaks] >= 0.9 * best)[0]])
    return lag, float(r[lag])


def refine_period(
    spline: FrameSpline, x: np.ndarray, lo: int, hi: float, period: float, span: float = 1.0
) -> float:
    """Sub-frame period: minimise the mean squared difference between the signal at frame t (x[t], the
    data itself) and at t + P (cubic interpolation) over P within `span` frames of `period`, for the
    whole frames t in [lo, hi - period - span]: the same frames for every P, so that the cost is a
    smooth function of P (a count of frames that changed with P would make a step at every whole
    frame, and a false minimum at some). x [F,C] holds the frames the spline interpolates."""
    a, b = max(period - span, 2.0), period + span
    first = int(lo) - int(round(spline.x0))
    count = int(math.floor(hi - b)) + 1 - int(lo)
    if count < 1:
        return float(period)
    xt = x[first : first + count].T  # [C,count]
    # For P = k + w (k whole, 0 <= w < 1) the residual at every t is a cubic in w whose coefficients are
    # rows of the spline's: its square summed over frames and channels is a degree-6 polynomial in w,
    # from one 4x4 Gram matrix of those coefficients per k.
    p = a + (np.arange(REFINE_GRID) + 0.5) * ((b - a) / REFINE_GRID)  # the grid the minimum is sought on
    ks = np.arange(int(math.floor(p[0])), int(math.floor(p[-1])) + 1)
    table = np.empty((ks.size, 7))
    for row, k in enumerate(ks):
        gram = np.zeros((4, 4))
        for s in range(0, count, REFINE_BLOCK):  # (one block but for long takes: theirs stay small)
            head = spline.c[:, :, first + k + s : first + k + min(s + REFINE_BLOCK, count)].copy()  # [4,C,n]
            head[3] -= xt[:, s : s + REFINE_BLOCK]
            head = head.reshape(4, -1)
            gram += head @ head.T
        table[row] = gram.reshape(16) @ _ANTI_DIAGONALS
    # The minimum over [a, b]: the cost on the grid, then Newton steps within the best point's k.
    piece = np.floor(p).astype(np.intp) - ks[0]
    coef = table[piece].T  # [7,grid]
    wg = p - np.floor(p)
    v = coef[0].copy()
    for c_row in coef[1:]:
        v *= wg
        v += c_row
    i = int(np.argmin(v))
    k = int(ks[piece[i]])
    c = table[piece[i]].tolist()
    d1 = [c[j] * (6 - j) for j in range(6)]
    d2 = [d1[j] * (5 - j) for j in range(5)]
    w_lo, w_hi = max(a - k, 0.0), min(b - k, 1.0)
    w = best_w = float(wg[i])
    best = float(v[i])
    for _ in range(8):
        g1 = g2 = 0.0
        for c1 in d1:
            g1 = g1 * w + c1
        for c2 in d2:
            g2 = g2 * w + c2
        if not g2 > 0:
            break
        step = g1 / g2
        w = min(max(w - step, w_lo), w_hi)
        val = 0.0
        for c0 in c:
            val = val * w + c0
        if val <= best:
            best, best_w = val, w
        if abs(step) < 1e-12:
            break
    return float(k + best_w)


def select_cycles(
    x: np.ndarray,
    fps: float,
    cycles: int = 3,
    frame_range: tuple[int, int] | None = None,
    source: str = "motion",
) -> CycleSelection:
    """Choose `cycles` whole cycles of the channels x [F,C] (radians) within frame_range [start, end)
    (the whole motion by default). InputError when the motion does not repeat or is too short."""
    if cycles < 1:
        raise InputError(f"cycles must be at least 1, not {cycles}", source)
    f_all = x.shape[0]
    lo, hi = (0, f_all) if frame_range is None else (int(frame_range[0]), int(frame_range[1]))
    if not (0 <= lo < hi <= f_all):
        raise InputError(f"frame range {lo}:{hi} is outside the motion's frames 0:{f_all}", source)
    n = hi - lo
    if n < 8:
        raise InputError(f"too short to find a period: {n} frames", source)
    # Detect and refine on the channels that carry the motion (a tenth of the strongest's spread or more).
    spread = x[lo:hi].std(axis=0)
    xs = x[lo:hi][:, spread >= 0.1 * spread.max()]
    # Search periods up to what overlaps itself by a quarter, so that "too few cycles" can be told
    # apart from "no period".
    lag, score = coarse_period(xs - xs.mean(axis=0), fps, max_lag=int(0.75 * (n - 1)), source=source)
    spline = FrameSpline(lo, xs)
    last = hi - 1.0  # last frame with data
    period = refine_period(spline, xs, lo, last, float(lag))
    if cycles * period > last - lo:
        raise InputError(
            f"too few cycles: frames {lo}:{hi} hold {(last - lo) / period:.1f} cycles of {period / fps:.2f} s; "
            f"{cycles} needed (ask for fewer cycles or give a longer range)",
            source,
        )
    start = _best_start(spline, lo, last, period, cycles)
    if cycles > 1:
        period = refine_period(spline, xs, start, start + cycles * period, period, span=0.5)
        if start + cycles * period > last:
            start = int(np.floor(last - cycles * period))
            if start < lo:
                period = (last - lo) / cycles
                start = lo
    return CycleSelection(
        start=int(start),
        period=float(period),
        cycles=int(cycles),
        fps=float(fps),
        score=score,
        periodicity_deg=periodicity(spline, start, period, cycles),
    )


def _best_start(spline: FrameSpline, lo: int, last: float, period: float, cycles: int) -> int:
    """The integer start frame whose range of cycles has the best-matching first and last cycles and
    the smoothest seam (value and velocity, the velocity weighted by period / 2 pi).

    Every candidate at once: the signal one range (and N-1 cycles) later is sampled once at every whole
    frame, so the first-versus-last-cycle cost of each start is a running sum over one period."""
    starts = np.arange(lo, int(np.floor(last - cycles * period)) + 1)
    length = cycles * period
    first = lo - int(round(spline.x0))
    nt = int(np.floor(last - (cycles - 1) * period)) + 1 - lo
    nc = spline.c.shape[1]

    def at(count: int, offset: float, nu: int = 0) -> np.ndarray:  # [C,count], channel rows
        return spline.shifted(first, count, offset, nu).T

    def mean_square(d: np.ndarray) -> np.ndarray:  # [C,T] -> [T], over channels
        return np.einsum("ct,ct->t", d, d) / nc

    cost = np.zeros(len(starts))
    if cycles > 1:
        e = np.concatenate([[0.0], np.cumsum(mean_square(at(nt, (cycles - 1) * period) - at(nt, 0.0)))])
        u = int(round(period))
        i = starts - lo
        cost += (e[np.minimum(i + u, len(e) - 1)] - e[i]) / u
    ns = len(starts)
    cost += mean_square(at(ns, length) - at(ns, 0.0))
    cost += mean_square(at(ns, length, 1) - at(ns, 0.0, 1)) * (period / (2 * np.pi)) ** 2
    return int(starts[int(np.argmin(cost))])


def periodicity(spline: FrameSpline, start: float, period: float, cycles: int) -> float:
    """RMS difference, degrees, between the first and last cycle of the range; for a single cycle,
    between it and the next (or the previous) cycle of the data, or else its two ends."""
    u = np.linspace(0.0, period, 32, endpoint=False)
    lo, last = spline.x0, spline.x0 + spline.n - 1
    a, shift = float(start), (cycles - 1) * period
    if cycles == 1:
        if start + 2 * period <= last:
            shift = period
        elif start - period >= lo:
            a, shift = start - period, period
        else:
            d = spline(start + period) - spline(start)
            return float(np.degrees(np.sqrt(np.mean(d * d))))
    ends = spline.sample(np.concatenate([a + u + shift, a + u]))  # [C,64]: one evaluation for both
    d = ends[:, :32] - ends[:, 32:]
    return float(np.degrees(np.sqrt(np.mean(d * d))))

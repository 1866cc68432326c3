"""Plant timing in the phase of the cycle, and its blend: so that a blend knows when each foot is down.

Each input's plants (detected on the whole take) are read in the phase of its analysed window: phase =
(frame - start) / period, cycles from the window's start, on the circle [0, N) of its N cycles (the plant
that runs over the window's seam is one plant). A plant is its start phase and its length.

A blend's plants are the standard's and the comparisons' blended with the blend's weights, plant by
plant, like the spectra: each comparison's plants are aligned to the standard by the comparison's time
shift, matched one to one with the standard's (the nearest start within half a cycle), and every start
and length is `std + sum_i w_i (cmp_i - std)` (start differences wrapped to half a cycle), as are the
ground heights. Plants that do not match one to one (a different number of steps, a hop against a
walk) cannot be blended: the blend's own plants are then detected on it instead.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from impress.motion import Motion
from impress.spectral.feet.contacts import Contacts, detect_contacts, plant_runs
from impress.spectral.feet.joints import Feet


@dataclass(frozen=True, eq=False)
class PlantTiming:
    """Plants of one motion's analysed window in phase: per contact joint (`joints`, as in Contacts) the
    start phases [P] in [0, cycles) and lengths [P] (cycles) of its plants, and the joints' ground
    heights [K] (metres); `feet` the skeleton's feet they belong to."""

    feet: Feet
    joints: tuple[str, ...]
    starts: tuple[np.ndarray, ...]
    lengths: tuple[np.ndarray, ...]
    ground: np.ndarray
    cycles: int

    def planted(self, phase: np.ndarray, period: float | None = None) -> np.ndarray:
        """[L,K] bool: whether each joint is down at each phase (cycles from the window's start; the
        plants repeat every `period` cycles, by default the window)."""
        period = float(self.cycles if period is None else period)
        phase = np.asarray(phase, dtype=np.float64)
        out = np.zeros((phase.size, len(self.joints)), dtype=bool)
        for k, (s, n) in enumerate(zip(self.starts, self.lengths, strict=True)):
            if s.size:
                out[:, k] = (np.mod(phase[:, None] - s[None], period) < n[None]).any(axis=1)
        return out


def plant_timing(contacts: Contacts, feet: Feet, start: float, period: float, cycles: int,
                 first: int = 0) -> PlantTiming:
    """The plants of `contacts` (over the take, or frames first.. of it) in the phase of the window of
    `cycles` cycles of `period` frames from frame `start`. A plant covers its frames' time, [a - 1/2,
    b - 1/2) for frames [a, b); those that start in the window are kept, and one running into the window
    from before it stands for the window's last when the take ends before that one does. Plants cut by
    the frames' ends take at least the median length of the joint's whole plants. (A handful of plants
    a joint: plain Python on them, after one numpy pass over the frames.)"""
    f = contacts.num_frames
    a_all, b_all, k_all = plant_runs(contacts.planted)
    starts, lengths = [], []
    for k in range(len(contacts.joints)):
        a, b = a_all[k_all == k].tolist(), b_all[k_all == k].tolist()
        s = [(x - 0.5 + first - start) / period for x in a]
        e = [(x - 0.5 + first - start) / period for x in b]
        cut = [x == 0 or y == f for x, y in zip(a, b, strict=True)]
        n = [y - x for x, y in zip(s, e, strict=True)]
        whole = sorted(m for m, c in zip(n, cut, strict=True) if not c)
        if whole:
            med = float(np.median(whole))
            n = [max(m, med) if c else m for m, c in zip(n, cut, strict=True)]
        inside = [i for i, x in enumerate(s) if 0 <= x < cycles]
        ks, kn = [s[i] for i in inside], [n[i] for i in inside]
        before = [i for i in range(len(s)) if s[i] < 0 < e[i]]
        if before:
            s0, n0 = s[before[-1]] + cycles, n[before[-1]]
            near = [i for i, x in enumerate(ks) if abs(x - s0) < 0.25]
            if not near:
                ks.append(s0)
                kn.append(n0)
            elif inside and cut[inside[-1]]:
                i = min(near, key=lambda i: abs(ks[i] - s0))
                kn[i] = max(kn[i], n0)
        order = sorted(range(len(ks)), key=ks.__getitem__)
        starts.append(np.array([ks[i] for i in order], dtype=np.float64))
        lengths.append(np.array([kn[i] for i in order], dtype=np.float64))
    return PlantTiming(feet=feet, joints=contacts.joints, starts=tuple(starts), lengths=tuple(lengths),
                       ground=np.asarray(contacts.ground, dtype=np.float64).copy(), cycles=int(cycles))


def window_timing(motion: Motion, feet: Feet, start: float, period: float, cycles: int) -> PlantTiming:
    """The plant timing of an analysed window (see plant_timing), the plants detected over the window and
    a cycle either side of it (all the plants that start in it, and one running into it)."""
    f = motion.num_frames
    a = max(int(start - np.ceil(period)) - 2, 0)
    b = min(int(np.ceil(start + (cycles + 1) * period)) + 2, f)
    return plant_timing(detect_contacts(motion[a:b], feet), feet, start, period, cycles, first=a)


def _match(std: np.ndarray, other: np.ndarray, cycles: int) -> tuple[np.ndarray, np.ndarray] | None:
    """For each standard plant start, the signed phase difference to its match among `other` (aligned
    starts, wrapped to the window) and the match's index: None unless the plants match one to one
    within half a cycle."""
    if std.size != other.size:
        return None
    if not std.size:
        return np.zeros(0)
    d = np.mod(other[None, :] - std[:, None] + cycles / 2.0, cycles) - cycles / 2.0  # [P,P]
    pick = np.argmin(np.abs(d), axis=1)
    if np.unique(pick).size != pick.size:
        return None
    diff = d[np.arange(std.size), pick]
    if np.abs(diff).max() >= 0.5:
        return None
    return diff, pick


def blend_timing(
    standard: PlantTiming,
    comparisons: Sequence[tuple[PlantTiming, float, float]],
) -> PlantTiming | None:
    """The blend's plants: `standard + sum_i w_i (comparison_i - standard)` per matched plant (start and
    length), each comparison aligned by its time shift (cycles: its phase p is the standard's p - shift);
    None when some joint's plants do not match one to one. Lengths are kept within one plant a cycle and
    at least a sliver, so extrapolated weights cannot make a plant vanish or swallow its neighbour."""
    n_cyc = standard.cycles
    starts, lengths = [], []
    for k in range(len(standard.joints)):
        s0, n0 = standard.starts[k], standard.lengths[k]
        s, n = s0.copy(), n0.copy()
        for timing, w, shift in comparisons:
            if timing.joints != standard.joints or timing.cycles != n_cyc:
                return None
            m = _match(s0, np.mod(timing.starts[k] - shift, n_cyc), n_cyc)
            if m is None:
                return None
            diff, pick = m
            s = s + w * diff
            n = n + w * (timing.lengths[k][pick] - n0)
        if s.size:
            spacing = n_cyc / s.size
            n = np.clip(n, 0.05 * spacing, 0.95 * spacing)
        starts.append(np.mod(s, n_cyc))
        lengths.append(n)
    ground = standard.ground.copy()
    for timing, w, _ in comparisons:
        ground = ground + w * (timing.ground - standard.ground)
    return PlantTiming(feet=standard.feet, joints=standard.joints, starts=tuple(starts), lengths=tuple(lengths),
                       ground=ground, cycles=n_cyc)


def mean_cycle(timing: PlantTiming) -> PlantTiming | None:
    """The plants of the window's mean cycle (a blend that keeps only whole harmonics): each joint's
    plants folded onto one cycle and averaged, one per step; None unless every cycle has as many."""
    n_cyc = timing.cycles
    starts, lengths = [], []
    for s, n in zip(timing.starts, timing.lengths, strict=True):
        if s.size % n_cyc:
            return None
        per = s.size // n_cyc
        order = np.argsort(s)
        s, n = s[order].reshape(n_cyc, per), n[order].reshape(n_cyc, per)
        turn = np.exp(2j * np.pi * np.mod(s, 1.0))
        starts.append(np.mod(np.angle(turn.mean(axis=0)) / (2 * np.pi), 1.0))
        lengths.append(n.mean(axis=0))
    return PlantTiming(feet=timing.feet, joints=timing.joints, starts=tuple(starts), lengths=tuple(lengths),
                       ground=timing.ground, cycles=1)

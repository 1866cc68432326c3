"""Joint-angle plots like the paper's Figure 6: the standard, the comparison and the blended motions'
rotation channels for chosen joints over one cycle, one panel per joint and channel (matplotlib, Agg,
no display; the figure object is local, so plotting is safe in worker threads).

Angles are each joint's Euler angles in its own rotation order (the source's channels, e.g. Bandai's
Z, X, Y), unwrapped over time. With cycle lengths, each motion is drawn over its first cycle against
phase 0..1, so motions of different tempo line up as in the paper; without, against seconds.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from impress.atomic import atomic_path
from impress.errors import InputError
from impress.motion import Motion
from impress.rotations import euler_from_quat, qlog

STANDARD_STYLE = {"color": "#111111", "lw": 2.0, "ls": "-"}
COMPARISON_STYLE = {"color": "#c0392b", "lw": 1.8, "ls": "--"}


def joint_angles(motion: Motion, joint: str) -> tuple[np.ndarray, tuple[str, ...]]:
    """[F,k] Euler angles (degrees) of `joint` in its rotation order, and the channel names."""
    sk = motion.skeleton
    try:
        j = sk.index(joint)
    except KeyError:
        raise InputError(f"no joint named {joint!r} (have: {', '.join(sk.names)})") from None
    order = sk.rotation_order(j) or "ZXY"
    return euler_from_quat(motion.rotations[:, j], order, unwrap=True), tuple(f"{a}rotation" for a in order)


def busiest_joints(motion: Motion, n: int = 4) -> list[str]:
    """The n joints whose rotation sweeps the widest range (the ones a reviewer looks at), parents
    of the skeleton's roots left out."""
    sk = motion.skeleton
    rv = qlog(motion.rotations)
    swing = np.ptp(rv, axis=0).max(axis=-1)
    swing[sk.parents < 0] = -1.0  # global orientation, not a joint angle
    return [sk.names[i] for i in np.argsort(-swing, kind="stable")[:n]]


def plot_joint_angles(series: Sequence[tuple[str, Motion]] | Mapping[str, Motion], joints: Sequence[str],
                      out_path: str | os.PathLike, *, cycles: Mapping[str, float] | None = None,
                      title: str | None = None, roles: Sequence[str] | None = None, dpi: int = 100) -> Path:
    """Plot the rotation channels of `joints` for every (label, motion) of `series` into out_path (PNG).

    The first series is drawn as the standard (solid black), the second as the comparison (dashed red),
    the rest as blends (a colour ramp). cycles: label -> cycle length in seconds (1 / fundamental
    frequency); a series with one is drawn over its first cycle against phase. roles: per series
    'standard', 'comparison' or 'blend', to style them otherwise than by position. Returns out_path."""
    from matplotlib import colormaps
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    items = list(series.items()) if isinstance(series, Mapping) else list(series)
    if not items:
        raise InputError("nothing to plot: no motions given")
    if not joints:
        raise InputError("nothing to plot: no joints given")
    cycles = dict(cycles or {})
    use_phase = bool(cycles) and all(cycles.get(lbl) for lbl, _ in items)
    ramp = colormaps["viridis"]
    ncols = max(len(joint_angles(items[0][1], j)[1]) for j in joints)
    width, height = 3.4 * ncols, 1.9 * len(joints) + 0.9
    fig = Figure(figsize=(width, height), dpi=dpi)
    FigureCanvasAgg(fig)
    # margins in inches, set once (matplotlib's constrained layout took half of each plot's time)
    fig.subplots_adjust(left=0.75 / width, right=1 - 0.15 / width, bottom=0.85 / height,
                        top=1 - (0.65 if title else 0.3) / height, hspace=0.5, wspace=0.3)
    axes = fig.subplots(len(joints), ncols, squeeze=False, sharex=True)
    roles = list(roles) if roles is not None else ["standard", "comparison"][: len(items)] + ["blend"] * (
        len(items) - 2)
    if len(roles) != len(items):
        raise ValueError(f"{len(roles)} roles for {len(items)} series")
    nblend = max(roles.count("blend"), 1)
    refs: dict[str, np.ndarray] = {}
    b = 0
    for i, (label, motion) in enumerate(items):
        if roles[i] == "standard":
            style = STANDARD_STYLE
        elif roles[i] == "comparison":
            style = COMPARISON_STYLE
        else:
            style = {"color": ramp(0.1 + 0.75 * b / max(nblend - 1, 1)), "lw": 1.3, "ls": "-"}
            b += 1
        t = np.arange(motion.num_frames) / motion.fps
        keep = np.ones(motion.num_frames, dtype=bool)
        x = t
        if use_phase:
            period = float(cycles[label])
            keep = t <= period + 0.5 / motion.fps
            x = t / period
        for r, joint in enumerate(joints):
            ang, names = joint_angles(motion, joint)
            # Euler angles are defined modulo 360: put each series on the first one's branch
            ref = refs.setdefault(joint, ang[keep].mean(axis=0))
            ang = ang + 360.0 * np.round((ref - ang[keep].mean(axis=0)) / 360.0)
            for c in range(ang.shape[1]):
                ax = axes[r, c]
                ax.plot(x[keep], ang[keep, c], label=label if (r, c) == (0, 0) else None, **style)
                ax.set_title(f"{joint} {names[c]}", fontsize=9)
    for ax in axes.ravel():
        ax.grid(True, alpha=0.3)
        ax.tick_params(labelsize=8)
    for ax in axes[-1]:
        ax.set_xlabel("phase (cycles)" if use_phase else "time (s)", fontsize=8)
    for ax in axes[:, 0]:
        ax.set_ylabel("degrees", fontsize=8)
    fig.legend(loc="lower center", bbox_to_anchor=(0.5, 0.0), ncols=min(len(items), 6), fontsize=8, frameon=False)
    if title:
        fig.suptitle(title, fontsize=11)
    out_path = Path(out_path)
    with atomic_path(out_path) as tmp:
        fig.savefig(tmp, format="png")
    return out_path

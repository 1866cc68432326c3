"""Vectorised kinematic primitives for the features: fourth-order time derivatives (of positions, and
of rotations through the log chart, with impress.rotations' quaternion algebra in scipy (x, y, z, w)
order), sub-sample peaks and time averages. Every function works on whole [F, ...] arrays at once."""

from __future__ import annotations

import numpy as np

from impress.rotations import qconj, qlog, qmul

# Fourth-order first-derivative stencils (offsets 0..4 one-sided at the ends, -2..2 in the interior).
_D_START = np.array([[-25.0, 48.0, -36.0, 16.0, -3.0], [-3.0, -10.0, 18.0, -6.0, 1.0]]) / 12.0
_D_MID = np.array([1.0, -8.0, 0.0, 8.0, -1.0]) / 12.0


def derivative(x: np.ndarray, dt: float) -> np.ndarray:
    """d/dt of x [F, ...] sampled every dt, fourth-order accurate at every frame (F >= 5; else central
    differences)."""
    f = x.shape[0]
    if f < 5:
        return np.gradient(x, dt, axis=0) if f > 1 else np.zeros_like(x)
    out = np.empty_like(x)
    out[2:-2] = (x[:-4] - 8 * x[1:-3] + 8 * x[3:-1] - x[4:]) / 12.0
    head, tail = x[:5], x[-5:][::-1]
    for i, row in enumerate(_D_START):
        out[i] = np.tensordot(row, head, axes=1)
        out[f - 1 - i] = -np.tensordot(row, tail, axes=1)
    return out / dt


def angular_velocity(q: np.ndarray, dt: float, block: int = 4096) -> np.ndarray:
    """Body-frame angular velocity [F,J,3] (rad/s) of rotations q [F,J,4], fourth-order accurate: the
    stencil is applied in the log chart centred on each frame, log(q_t^-1 q_{t+k}) (`block` frames at
    a time)."""
    out = np.zeros(q.shape[:-1] + (3,))
    for a, b, v in _velocity_blocks(q, block):
        out[a:b] = v
    out /= dt
    return out


def angular_speed(q: np.ndarray, dt: float, block: int = 4096) -> np.ndarray:
    """[F,J] |angular_velocity| (rad/s), without the [F,J,3] velocities of a long take in memory."""
    out = np.zeros(q.shape[:-1])
    for a, b, v in _velocity_blocks(q, block):
        v /= dt
        out[a:b] = np.linalg.norm(v, axis=-1)
    return out


def _velocity_blocks(q: np.ndarray, block: int):
    """(first, end, dt x angular velocity [end-first,J,3]) of q [F,J,4] over every frame, in blocks."""
    f = q.shape[0]
    if f < 2:
        yield 0, f, np.zeros(q.shape[:-1] + (3,))
        return
    if f < 5:
        rel = qlog(qmul(qconj(q[:-1]), q[1:]))
        yield 0, f, np.concatenate([rel, rel[-1:]], axis=0)
        return
    for a in range(2, f - 2, block):  # the interior, a block of frames at a time
        b = min(a + block, f - 2)
        inv = qconj(q[a:b])
        v = np.zeros((b - a,) + q.shape[1:-1] + (3,))
        for k, c in zip((-2, -1, 1, 2), _D_MID[[0, 1, 3, 4]], strict=True):
            v += c * qlog(qmul(inv, q[a + k : b + k]))
        yield a, b, v
    head, tail = qconj(q[:5]), qconj(q[-5:])
    start, end = np.zeros((2,) + q.shape[1:-1] + (3,)), np.zeros((2,) + q.shape[1:-1] + (3,))
    for i, row in enumerate(_D_START):
        for k in range(5):
            if k != i:
                start[i] += row[k] * qlog(qmul(head[i], q[k]))
                end[1 - i] -= row[k] * qlog(qmul(tail[4 - i], q[f - 1 - k]))
    yield 0, 2, start
    yield f - 2, f, end


def time_mean(x: np.ndarray) -> np.ndarray:
    """Trapezoidal time average of x [F, ...] over frames (exact for whole cycles of a periodic x)."""
    if x.shape[0] == 1:
        return x[0]
    return (x.sum(axis=0) - 0.5 * (x[0] + x[-1])) / (x.shape[0] - 1)


def peak(x: np.ndarray) -> np.ndarray:
    """Maximum of x [F, ...] over frames, refined below a frame by a parabola through the largest
    sample and its neighbours (exact to ~1e-5 for a sinusoid sampled 30 times a cycle)."""
    f = x.shape[0]
    i = np.argmax(x, axis=0)
    top = np.take_along_axis(x, i[None], axis=0)[0]
    if f < 3:
        return top
    inner = np.clip(i, 1, f - 2)
    y0 = np.take_along_axis(x, (inner - 1)[None], axis=0)[0]
    y1 = np.take_along_axis(x, inner[None], axis=0)[0]
    y2 = np.take_along_axis(x, (inner + 1)[None], axis=0)[0]
    den = y0 - 2 * y1 + y2
    ok = (i == inner) & (den < 0)
    gain = np.where(ok, -0.125 * (y0 - y2) ** 2 / np.where(ok, den, -1.0), 0.0)
    return top + gain

"""Joint centres by linear least squares (after O'Brien, Bodenheimer, Brostow and Hodgins 2000).

A joint between a parent sensor p and a child sensor c is a point fixed in both sensors' frames:

    R_p(t) c_p + t_p(t) = R_c(t) c_c + t_c(t)      for every frame t.

Rotating into the parent sensor's frame (which keeps residual norms) gives, per frame,
`c_p - M_t c_c = u_t` with `M_t = R_p^T R_c` and `u_t = R_p^T (t_c - t_p)`, so the 6x6 normal equations
are a handful of weighted sums over frames: solving a 20-minute take is milliseconds per joint.

* Weights follow the tracker's noise, whose S.D. grows in proportion to the distance from the
  transmitter (the paper, section 2): a frame's variance is s(d_p)^2 + s(d_c)^2.
* Outlier frames (a glitch, a sensor knocked) are down-weighted by iteratively reweighted least squares
  with a Cauchy loss on each frame's residual norm, scaled by a robust (median) estimate of the noise.
* A hinge-like joint (elbow, knee) leaves the centre free along its axis: the eigenvalues of the normal
  matrix show it (`condition`). Along each weak direction the solution takes the bone-radius prior
  (the paper's shift of the intersection point by the bone radius): the joint centre lies on the bone
  axis, `radius` under the sensor (sensor axes `inward` and `along` from the rig), blended with the
  data by their uncertainties (a Gaussian prior of S.D. `prior_sd`).
* Degenerate input raises InputError naming the joint: too few frames, a sensor with no valid samples, a
  joint that never moves (its sensors keep the same relative rotation).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from impress.errors import InputError
from impress.rotations import matrix_angle, matrix_mean

REFERENCE_DISTANCE = 1.5  # metres: where the tracker noise has its nominal S.D.
MIN_DISTANCE = 0.3
UNKNOWNS = 6


@dataclass(frozen=True)
class SidePrior:
    """The bone-radius prior on one side: the centre lies on the bone axis, `radius` metres deep along
    `inward` (sensor frame), anywhere along `along`."""

    radius: float
    inward: np.ndarray
    along: np.ndarray

    def rows(self) -> tuple[np.ndarray, np.ndarray]:
        """Two constraint rows (inward, lateral) and their targets (radius, 0)."""
        lateral = np.cross(self.inward, self.along)
        return np.stack([self.inward, lateral]), np.array([self.radius, 0.0])


@dataclass(frozen=True)
class CentreFit:
    """One joint's solved centre and how well the data determined it.

    center_in_parent / center_in_child: [3] metres in each sensor's frame. rms_residual: RMS distance (m)
    between the two sensors' estimates of the centre over inlier frames. condition: sqrt of the normal
    matrix's eigenvalue ratio (large for a hinge). uncertainty: the data's S.D. (m) along its weakest
    direction. prior_shift: how far (m) the bone-radius prior moved the solution. weak_axis: the weakest
    direction in the parent sensor's frame. rotation_range_deg: RMS rotation of child relative to parent
    about its mean. frames: frames used; outliers: frames whose robust weight fell below one half.
    """

    center_in_parent: np.ndarray
    center_in_child: np.ndarray
    rms_residual: float
    condition: float
    uncertainty: float
    prior_shift: float
    weak_axis: np.ndarray
    rotation_range_deg: float
    frames: int
    outliers: int

    def as_dict(self) -> dict:
        return {
            "center_in_parent": [float(v) for v in self.center_in_parent],
            "center_in_child": [float(v) for v in self.center_in_child],
            "rms_residual": float(self.rms_residual),
            "condition": float(self.condition),
            "uncertainty": float(self.uncertainty),
            "prior_shift": float(self.prior_shift),
            "weak_axis": [float(v) for v in self.weak_axis],
            "rotation_range_deg": float(self.rotation_range_deg),
            "frames": int(self.frames),
            "outliers": int(self.outliers),
        }


def distance_variance(t_p: np.ndarray, t_c: np.ndarray, reference_distance: float = REFERENCE_DISTANCE) -> np.ndarray:
    """[n] relative noise variance of each frame's constraint: both sensors' position noise, each with an
    S.D. proportional to its distance from the transmitter (floored near it)."""
    return distance_scale2(t_p, reference_distance) + distance_scale2(t_c, reference_distance)


def distance_scale2(t: np.ndarray, reference_distance: float = REFERENCE_DISTANCE) -> np.ndarray:
    """[n] one sensor's relative noise variance: (distance / reference distance)^2, floored near the
    transmitter."""
    d2 = np.einsum("na,na->n", t, t)
    return np.maximum(d2, MIN_DISTANCE**2) / reference_distance**2


def _rotation_spread_deg(m: np.ndarray) -> float:
    """RMS angle (deg) of the rotations m [n,3,3] about their chordal mean."""
    ang = matrix_angle(m, matrix_mean(m))
    return float(np.rad2deg(np.sqrt(np.mean(ang * ang))))


def solve_centre(
    r_p: np.ndarray,
    t_p: np.ndarray,
    r_c: np.ndarray,
    t_c: np.ndarray,
    *,
    valid: np.ndarray | None = None,
    name: str = "joint",
    sensors: tuple[str, str] = ("parent", "child"),
    priors: tuple[SidePrior | None, SidePrior | None] = (None, None),
    prior_sd: float = 0.01,
    weak_sd: float = 0.001,
    hinge_condition: float = 20.0,
    robust: bool = True,
    iterations: int = 6,
    min_range_deg: float = 2.0,
    reference_distance: float = REFERENCE_DISTANCE,
    variance: np.ndarray | None = None,
) -> CentreFit:
    """Solve one joint centre from the two sensors' poses over a calibration take.

    r_p, r_c: [F,3,3] sensor -> transmitter rotations; t_p, t_c: [F,3] positions (m); valid: [F] frames
    where both sensors are valid and finite (default: where both poses are finite). priors: the
    bone-radius prior of the parent and child side (or None). A direction whose data S.D. exceeds
    `weak_sd` (m) blends in the prior; one whose condition (sqrt of the largest eigenvalue over its
    own) exceeds `hinge_condition` is a hinge's free axis, where the data's estimate is biased by the
    noise in the rotations: it takes the prior alone.
    """
    label = f"joint {name!r}"
    if valid is None:
        ok = np.isfinite(t_p).all(-1) & np.isfinite(t_c).all(-1)
        ok &= np.isfinite(r_p).all((-1, -2)) & np.isfinite(r_c).all((-1, -2))
    else:
        ok = np.asarray(valid, dtype=bool)
    n = int(ok.sum())
    if n < UNKNOWNS:
        raise InputError(f"{label}: only {n} frames where sensors {sensors[0]!r} and {sensors[1]!r} are both valid; "
                         f"its centre has {UNKNOWNS} unknowns and needs at least {UNKNOWNS} frames")
    if variance is None:
        variance = distance_variance(t_p, t_c, reference_distance)
    if n < len(ok):
        r_p, t_p, r_c, t_c, variance = r_p[ok], t_p[ok], r_c[ok], t_c[ok], variance[ok]
    m = np.matmul(np.swapaxes(r_p, -1, -2), r_c)  # [n,3,3] child sensor -> parent sensor
    spread = _rotation_spread_deg(m)
    if spread < min_range_deg:
        raise InputError(f"{label} never moves: sensors {sensors[0]!r} and {sensors[1]!r} keep the same relative "
                         f"rotation (RMS {spread:.2f} deg over {n} frames); move it through its range in the "
                         "calibration take")
    dt = t_c - t_p
    u = np.matmul(dt[:, None, :], r_p)[:, 0]  # R_p^T dt
    v = np.matmul(dt[:, None, :], r_c)[:, 0]  # R_c^T dt = M^T u
    base_w = 1.0 / variance
    mflat = m.reshape(n, 9)

    def normal(w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        sw = w.sum()
        sm = (w @ mflat).reshape(3, 3)
        big = np.empty((6, 6))
        big[:3, :3] = np.eye(3) * sw
        big[3:, 3:] = np.eye(3) * sw
        big[:3, 3:] = -sm
        big[3:, :3] = -sm.T
        return big, np.concatenate([w @ u, -(w @ v)])

    def residuals(x: np.ndarray) -> np.ndarray:
        return x[:3] - (m.reshape(-1, 3) @ x[3:]).reshape(n, 3) - u  # [n,3], parent sensor frame

    w = base_w
    big, g = normal(w)
    x = np.linalg.lstsq(big, g, rcond=None)[0]
    robust_w = np.ones(n)
    for _ in range(iterations if robust else 0):
        e = np.sqrt(np.einsum("na,na->n", *(residuals(x),) * 2) * base_w)  # normalised residual norms
        scale = max(float(np.median(e)) / 1.538, 1e-9)  # per-axis S.D. of an isotropic 3-D Gaussian
        robust_w = 1.0 / (1.0 + (e / (4.0 * scale)) ** 2)
        w = base_w * robust_w
        big, g = normal(w)
        x_new = np.linalg.lstsq(big, g, rcond=None)[0]
        done = np.abs(x_new - x).max() < 1e-6
        x = x_new
        if done:
            break
    e = residuals(x)
    e2 = np.einsum("na,na->n", e, e)
    # Data information: the normal matrix over the noise variance (per axis, relative weights).
    dof = max(3 * n - UNKNOWNS, 1)
    sigma2 = max(float((w * e2).sum()) / dof, 1e-12)
    info = big / sigma2
    lam, vec = np.linalg.eigh(info)
    lam = np.maximum(lam, lam[-1] * 1e-16)  # exact (noise-free) data: a condition of 1e8 at most
    condition = float(np.sqrt(lam[-1] / lam[0]))
    data_sd = 1.0 / np.sqrt(lam)
    hinge = np.sqrt(lam[-1] / lam) > hinge_condition
    weak = (data_sd > weak_sd) | hinge
    prior_shift = 0.0
    rows, targets = [], []
    for side, prior in enumerate(priors):
        if prior is None or prior.radius is None:
            continue
        pr, pq = prior.rows()
        full = np.zeros((2, 6))
        full[:, 3 * side: 3 * side + 3] = pr
        rows.append(full)
        targets.append(pq)
    if weak.any() and rows:
        p = np.concatenate(rows)
        q = np.concatenate(targets)
        basis = vec[:, weak]  # only the weak subspace takes the prior
        # min over y in the weak subspace: data (y - y0)^T L (y - y0) + |P (x_s + B y) - q|^2 / prior_sd^2
        y0 = basis.T @ x
        x_strong = x - basis @ y0
        # A hinge's free axis ignores the data (1e-6 of its weight: where the prior says nothing either,
        # the data's estimate stands).
        lw = np.diag(np.where(hinge[weak], 1e-6, 1.0) * lam[weak])
        pb = p @ basis
        lhs = lw + pb.T @ pb / prior_sd**2
        rhs = lw @ y0 + pb.T @ (q - p @ x_strong) / prior_sd**2
        y = np.linalg.lstsq(lhs, rhs, rcond=None)[0]
        x_new = x_strong + basis @ y
        prior_shift = float(np.linalg.norm(x_new - x))
        x = x_new
        e = residuals(x)
        e2 = np.einsum("na,na->n", e, e)
    inlier = robust_w >= 0.5
    rms = float(np.sqrt(e2[inlier].mean())) if inlier.any() else float(np.sqrt(e2.mean()))
    return CentreFit(
        center_in_parent=x[:3].copy(),
        center_in_child=x[3:].copy(),
        rms_residual=rms,
        condition=condition,
        uncertainty=float(data_sd[0]),
        prior_shift=prior_shift,
        weak_axis=vec[:3, 0] / max(np.linalg.norm(vec[:3, 0]), 1e-12),
        rotation_range_deg=spread,
        frames=n,
        outliers=int((~inlier).sum()),
    )

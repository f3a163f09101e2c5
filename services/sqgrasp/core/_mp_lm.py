"""Bounded Levenberg-Marquardt for one superquadric against a fixed set of SDF samples.

Private to :mod:`sqgrasp.core.marching_primitives`; normalised units (grid half side = 1).

The unknowns are (e1, e2, ax, ay, az) and the position t, each boxed, plus the rotation,
which is unbounded: a step perturbs it by a body-frame rotation vector ``w``
(``R <- R exp([w]x)``), so no Euler angle and no gimbal lock enters the optimisation.
The residual of sample i is ``(clip(d_i, +-T) - sdf_i) sqrt(weight_i)`` with the radial
distance ``d`` of :mod:`._mp_kernel`; its Jacobian is analytic.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ._mp_kernel import radial_distance, radial_distance_jac

FloatArray = NDArray[np.float64]

N_PARAMS = 11  # e1, e2, ax, ay, az, w0, w1, w2, tx, ty, tz
# Indices of the boxed unknowns inside the 11-vector, and their slot in the 8-vector bounds.
_BOXED = np.array([0, 1, 2, 3, 4, 8, 9, 10])
_LAMBDA0 = 1e-3
_LAMBDA_MIN, _LAMBDA_MAX = 1e-9, 1e9


@dataclass(frozen=True)
class SQState:
    """One superquadric in normalised units: eps (2,), scale (3,), rot (3, 3) body->grid, t (3,)."""

    eps: FloatArray
    scale: FloatArray
    rot: FloatArray
    t: FloatArray

    def boxed(self) -> FloatArray:
        """(8,) the boxed unknowns (e1, e2, ax, ay, az, tx, ty, tz)."""
        return np.concatenate([self.eps, self.scale, self.t])

    def with_boxed(self, v: FloatArray, rot: FloatArray | None = None) -> SQState:
        return SQState(v[0:2].copy(), v[2:5].copy(), self.rot if rot is None else rot, v[5:8].copy())

    def clipped(self, lb: FloatArray, ub: FloatArray) -> SQState:
        """The state projected onto the box [lb, ub] (8,)."""
        return self.with_boxed(np.clip(self.boxed(), lb, ub))


@dataclass(frozen=True)
class Samples:
    """The SDF samples one LM call fits: points (3, n) grid frame, sdf (n,), sqrt_w (n,)."""

    points: FloatArray
    sdf: FloatArray
    sqrt_w: FloatArray
    truncation: float


def _local(state: SQState, points: FloatArray) -> FloatArray:
    """(3, n) canonical-frame coordinates of (3, n) grid-frame points."""
    return state.rot.T @ (points - state.t[:, None])


def residual(state: SQState, s: Samples) -> FloatArray:
    """(n,) weighted truncated residuals."""
    q = _local(state, s.points)
    d = radial_distance(q[0], q[1], q[2], state.eps[0], state.eps[1], state.scale)
    np.clip(d, -s.truncation, s.truncation, out=d)
    d -= s.sdf
    d *= s.sqrt_w
    return d


def residual_jac(state: SQState, s: Samples) -> tuple[FloatArray, FloatArray]:
    """(n,) residuals and their (11, n) Jacobian (rows in the order of ``N_PARAMS``)."""
    q = _local(state, s.points)
    d, d_shape, d_q = radial_distance_jac(q, state.eps[0], state.eps[1], state.scale)
    # Where the distance is truncated it does not move with the parameters.
    live = (np.abs(d) < s.truncation) * s.sqrt_w
    np.clip(d, -s.truncation, s.truncation, out=d)
    r = (d - s.sdf) * s.sqrt_w
    jac = np.zeros((N_PARAMS, q.shape[1]))
    jac[0:5] = d_shape
    # q = R^T (p - t): dq/dw = [q]x (body-frame increment), dq/dt = -R^T.
    jac[5] = d_q[1] * q[2] - d_q[2] * q[1]
    jac[6] = d_q[2] * q[0] - d_q[0] * q[2]
    jac[7] = d_q[0] * q[1] - d_q[1] * q[0]
    jac[8:11] = -(state.rot @ d_q)
    jac *= live
    return r, jac


def rotation_exp(w: FloatArray) -> FloatArray:
    """(3, 3) rotation matrix of the rotation vector w (3,) [rad] (Rodrigues)."""
    theta = float(np.sqrt(w @ w))
    k = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    if theta < 1e-12:
        return np.eye(3) + k
    return np.eye(3) + (np.sin(theta) / theta) * k + ((1.0 - np.cos(theta)) / theta**2) * (k @ k)


def _step(
    hess: FloatArray, grad: FloatArray, lam: float, x8: FloatArray, lb: FloatArray, ub: FloatArray
) -> FloatArray:
    """Damped Gauss-Newton step (11,) with boxed unknowns that sit on a bound and would
    leave it held fixed (a projected, active-set step)."""
    diag = np.maximum(np.diag(hess), 1e-12 * max(1.0, float(np.max(np.diag(hess)))))
    a = hess + lam * np.diag(diag)
    free = np.ones(N_PARAMS, dtype=bool)
    at_lb = x8 <= lb + 1e-12 * (1.0 + np.abs(lb))
    at_ub = x8 >= ub - 1e-12 * (1.0 + np.abs(ub))
    step = np.zeros(N_PARAMS)
    for _ in range(2):
        idx = np.flatnonzero(free)
        try:
            step[:] = 0.0
            step[idx] = np.linalg.solve(a[np.ix_(idx, idx)], -grad[idx])
        except np.linalg.LinAlgError:
            step[:] = 0.0
            step[idx] = -grad[idx] / diag[idx] / (1.0 + lam)
        sb = step[_BOXED]
        blocked = (at_lb & (sb < 0)) | (at_ub & (sb > 0))
        if not blocked.any():
            break
        free[_BOXED[blocked]] = False
    return step


def _apply(state: SQState, step: FloatArray, lb: FloatArray, ub: FloatArray) -> SQState:
    x8 = np.clip(state.boxed() + step[_BOXED], lb, ub)
    return state.with_boxed(x8, state.rot @ rotation_exp(step[5:8]))


def levenberg_marquardt(
    state: SQState, s: Samples, lb: FloatArray, ub: FloatArray, n_iter: int
) -> tuple[SQState, float]:
    """``n_iter`` LM iterations from ``state`` (assumed inside the box).

    Each iteration is one trial step; a rejected trial raises the damping and the next one
    retries from the same point, as a trust-region method with that evaluation budget would.

    Returns
    -------
    state : SQState
        The best state found.
    cost : float
        Sum of squared weighted residuals there.
    """
    r, jac = residual_jac(state, s)
    cost = float(r @ r)
    lam = _LAMBDA0
    for it in range(n_iter):
        hess = jac @ jac.T
        grad = jac @ r
        step = _step(hess, grad, lam, state.boxed(), lb, ub)
        trial = _apply(state, step, lb, ub)
        last = it == n_iter - 1
        if last:
            r_new = residual(trial, s)
        else:
            r_new, jac_new = residual_jac(trial, s)
        cost_new = float(r_new @ r_new)
        if np.isfinite(cost_new) and cost_new < cost:
            state, cost, r = trial, cost_new, r_new
            if not last:
                jac = jac_new
            lam = max(lam / 10.0, _LAMBDA_MIN)
        else:
            lam = min(lam * 10.0, _LAMBDA_MAX)
    return state, cost

"""Bounded Levenberg-Marquardt for one superquadric against a fixed set of SDF samples.

Private to :mod:`sqgrasp.core.marching_primitives` (normalised units, grid half side = 1)
and :mod:`sqgrasp.core.sq_refinement` (voxels), which brings its own :class:`Objective`.

The unknowns are (e1, e2, ax, ay, az) and the position t, each boxed, plus the rotation,
which is unbounded: a step perturbs it by a body-frame rotation vector ``w``
(``R <- R exp([w]x)``), so no Euler angle and no gimbal lock enters the optimisation.
The residual of sample i is ``(clip(d_i, +-T) - sdf_i) sqrt(weight_i)`` with the radial
distance ``d`` of :mod:`._mp_kernel`; its Jacobian is analytic.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from ._mp_kernel import BOXED, cost, damped_step, distances, normal_equations

FloatArray = NDArray[np.float64]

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

    def cost(self, state: SQState) -> float:
        """Sum of squared weighted truncated residuals at ``state``."""
        return float(cost(self.points, self.sdf, self.sqrt_w, self.truncation, state.rot, state.t,
                          state.eps[0], state.eps[1], state.scale))

    def normal(self, state: SQState) -> tuple[float, FloatArray, FloatArray]:
        """Cost, ``J^T J`` (11, 11) and ``J^T r`` (11,) at ``state``."""
        c, hess, grad = normal_equations(self.points, self.sdf, self.sqrt_w, self.truncation, state.rot,
                                         state.t, state.eps[0], state.eps[1], state.scale)
        return float(c), hess, grad


def residual(state: SQState, s: Samples) -> FloatArray:
    """(n,) weighted truncated residuals ``(clip(d, +-T) - sdf) sqrt_w``."""
    d = distances(s.points, state.rot, state.t, state.eps[0], state.eps[1], state.scale)
    np.clip(d, -s.truncation, s.truncation, out=d)
    d -= s.sdf
    d *= s.sqrt_w
    return d


def sum_of_squares(state: SQState, s: Samples) -> float:
    """Sum of squared weighted truncated residuals at ``state``."""
    return s.cost(state)


class Objective(Protocol):
    """A least-squares cost of one SQ: its value, and its Gauss-Newton normal equations."""

    def cost(self, state: SQState) -> float: ...

    def normal(self, state: SQState) -> tuple[float, FloatArray, FloatArray]: ...


def rotation_exp(w: FloatArray) -> FloatArray:
    """(3, 3) rotation matrix of the rotation vector w (3,) [rad] (Rodrigues)."""
    theta = float(np.sqrt(w @ w))
    k = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    if theta < 1e-12:
        return np.eye(3) + k
    return np.eye(3) + (np.sin(theta) / theta) * k + ((1.0 - np.cos(theta)) / theta**2) * (k @ k)


def _apply(state: SQState, step: FloatArray, lb: FloatArray, ub: FloatArray) -> SQState:
    x8 = np.clip(state.boxed() + step[BOXED], lb, ub)
    return state.with_boxed(x8, state.rot @ rotation_exp(step[5:8]))


def levenberg_marquardt(
    state: SQState, s: Objective, lb: FloatArray, ub: FloatArray, n_iter: int,
    max_trials: int | None = None,
) -> tuple[SQState, float]:
    """``n_iter`` Levenberg-Marquardt iterations from ``state`` (assumed inside the box).

    An iteration ends with an accepted step, as in a trust-region method's iteration
    count (MATLAB ``lsqnonlin``'s ``MaxIterations``): a rejected trial raises the damping
    and retries from the same point, up to ``max_trials`` trials in all (default
    ``n_iter + 4``). Without the retries a call whose first trials overshoot returns its
    start unchanged, which the outer loop reads as convergence and stops too early.

    Returns
    -------
    state : SQState
        The best state found.
    cost : float
        Sum of squared weighted residuals there.
    """
    trials = n_iter + 4 if max_trials is None else max_trials
    cost0, hess, grad = s.normal(state)
    lam = _LAMBDA0
    done = 0
    for _ in range(trials):
        # Damped Gauss-Newton step; boxed unknowns on a bound that would leave it are held.
        step = damped_step(hess, grad, lam, state.boxed(), lb, ub)
        trial = _apply(state, step, lb, ub)
        last = done == n_iter - 1
        if last:
            cost_new = s.cost(trial)
        else:
            cost_new, hess_new, grad_new = s.normal(trial)
        if np.isfinite(cost_new) and cost_new < cost0:
            state, cost0 = trial, cost_new
            done += 1
            if done == n_iter:
                break
            hess, grad = hess_new, grad_new
            lam = max(lam / 10.0, _LAMBDA_MIN)
        else:
            lam = min(lam * 10.0, _LAMBDA_MAX)
    return state, cost0


def reference_trf(
    state: SQState, s: Samples, lb: FloatArray, ub: FloatArray, n_iter: int,
) -> tuple[SQState, float]:
    """The reference's optimiser, for comparison: ``scipy.optimize.least_squares`` (TRF) on
    the MP row parameters (intrinsic ZYX Euler angles in [-2 pi, 2 pi]) with a 3-point
    numerical Jacobian and ``max_nfev = n_iter``, as ``MPS.py`` calls it.

    Returns the state reached and its sum of squared residuals.
    """
    from scipy.optimize import least_squares
    from scipy.spatial.transform import Rotation

    def to_state(x: FloatArray) -> SQState:
        return SQState(x[0:2].copy(), x[2:5].copy(), Rotation.from_euler("ZYX", x[5:8]).as_matrix(),
                       x[8:11].copy())

    lo = np.concatenate([lb[:5], np.full(3, -2.0 * np.pi), lb[5:]])
    hi = np.concatenate([ub[:5], np.full(3, 2.0 * np.pi), ub[5:]])
    with warnings.catch_warnings():  # at gimbal lock the angles still give the matrix
        warnings.simplefilter("ignore", UserWarning)
        eul = Rotation.from_matrix(state.rot).as_euler("ZYX")
    x0 = np.clip(np.concatenate([state.eps, state.scale, eul, state.t]), lo, hi)
    # least_squares needs lb < x0 < ub strictly inside for TRF; nudge points on a bound.
    span = hi - lo
    x0 = np.clip(x0, lo + 1e-10 * span, hi - 1e-10 * span)
    res = least_squares(lambda x: residual(to_state(x), s), x0, bounds=(lo, hi),
                        max_nfev=n_iter, jac="3-point", method="trf")
    out = to_state(res.x)
    return out, sum_of_squares(out, s)

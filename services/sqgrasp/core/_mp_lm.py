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

from . import _lm_kernel as lm_kernel
from . import _threads
from ._mp_kernel import SampleSet, cost, distances

FloatArray = NDArray[np.float64]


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
        return SQState(
            v[0:2].copy(), v[2:5].copy(), self.rot if rot is None else rot, v[5:8].copy()
        )

    def clipped(self, lb: FloatArray, ub: FloatArray) -> SQState:
        """The state projected onto the box [lb, ub] (8,)."""
        return self.with_boxed(np.clip(self.boxed(), lb, ub))


def _parallel(n_samples: int) -> bool:
    """Whether an MP sample set this large is evaluated on all cores (``_threads``)."""
    return _threads.PARALLEL and n_samples >= _threads.PARALLEL_MIN_SAMPLES


@dataclass(frozen=True)
class Samples:
    """The SDF samples one LM call fits: points (3, n) grid frame, sdf (n,), sqrt_w (n,)."""

    points: FloatArray
    sdf: FloatArray
    sqrt_w: FloatArray
    truncation: float

    def cost(self, state: SQState) -> float:
        """Sum of squared weighted truncated residuals at ``state``."""
        parallel = _parallel(self.points.shape[1])
        return float(cost(self.arrays()[1], state.boxed(), state.rot, parallel))

    def arrays(self) -> tuple[int, SampleSet]:
        return lm_kernel.MP_SAMPLES, SampleSet(self.points, self.sdf, self.sqrt_w, self.truncation)


def residual(state: SQState, s: Samples) -> FloatArray:
    """(n,) weighted truncated residuals ``(clip(d, +-T) - sdf) sqrt_w``."""
    d = distances(s.points, state.rot, state.t, state.eps[0], state.eps[1], state.scale)
    np.clip(d, -s.truncation, s.truncation, out=d)
    d -= s.sdf
    d *= s.sqrt_w
    return d


class Objective(Protocol):
    """A least-squares objective of one SQ, as the compiled LM takes it: its kind
    (``_lm_kernel.MP_SAMPLES`` or ``UNION``) and its samples (points (3, n), the two
    per-sample arrays (n,) and the truncation)."""

    def arrays(self) -> tuple[int, SampleSet]: ...


def levenberg_marquardt(
    state: SQState,
    s: Objective,
    lb: FloatArray,
    ub: FloatArray,
    n_iter: int,
    max_trials: int | None = None,
) -> tuple[SQState, float]:
    """``n_iter`` Levenberg-Marquardt iterations from ``state`` (assumed inside the box).

    An iteration ends with an accepted step, as in a trust-region method's iteration
    count (MATLAB ``lsqnonlin``'s ``MaxIterations``): a rejected trial raises the damping
    tenfold and retries from the same point, up to ``max_trials`` trials in all (default
    ``n_iter + 4``). Without the retries a call whose first trials overshoot returns its
    start unchanged, which the outer loop reads as convergence and stops too early. The
    step solves ``(H + lam diag(H)) s = -g`` (``_mp_kernel.damped_step``), lam starts at
    1e-3 and falls tenfold after an accepted step. The loop is compiled
    (``_lm_kernel.levenberg_marquardt``).

    Returns
    -------
    state : SQState
        The best state found; ``state`` itself when no step was accepted.
    cost : float
        Sum of squared weighted residuals there.
    """
    trials = n_iter + 4 if max_trials is None else max_trials
    kind, samples = s.arrays()
    parallel = kind == lm_kernel.MP_SAMPLES and _parallel(samples.points.shape[1])
    # C order: the kernel is compiled once per memory layout of its arguments.
    x8, rot, cost0, moved = lm_kernel.levenberg_marquardt(
        kind,
        samples,
        state.boxed(),
        np.ascontiguousarray(state.rot),
        lb,
        ub,
        n_iter,
        trials,
        parallel,
    )
    if not moved:
        return state, float(cost0)
    return SQState(x8[0:2], x8[2:5], rot, x8[5:8]), float(cost0)


def reference_trf(
    state: SQState,
    s: Samples,
    lb: FloatArray,
    ub: FloatArray,
    n_iter: int,
) -> tuple[SQState, float]:
    """The reference's optimiser, for comparison: ``scipy.optimize.least_squares`` (TRF) on
    the MP row parameters (intrinsic ZYX Euler angles in [-2 pi, 2 pi]) with a 3-point
    numerical Jacobian and ``max_nfev = n_iter``, as ``MPS.py`` calls it.

    Returns the state reached and its sum of squared residuals.
    """
    from scipy.optimize import least_squares
    from scipy.spatial.transform import Rotation

    def to_state(x: FloatArray) -> SQState:
        return SQState(
            x[0:2].copy(),
            x[2:5].copy(),
            Rotation.from_euler("ZYX", x[5:8]).as_matrix(),
            x[8:11].copy(),
        )

    lo = np.concatenate([lb[:5], np.full(3, -2.0 * np.pi), lb[5:]])
    hi = np.concatenate([ub[:5], np.full(3, 2.0 * np.pi), ub[5:]])
    with warnings.catch_warnings():  # at gimbal lock the angles still give the matrix
        warnings.simplefilter("ignore", UserWarning)
        eul = Rotation.from_matrix(state.rot).as_euler("ZYX")
    x0 = np.clip(np.concatenate([state.eps, state.scale, eul, state.t]), lo, hi)
    # least_squares needs lb < x0 < ub strictly inside for TRF; nudge points on a bound.
    span = hi - lo
    x0 = np.clip(x0, lo + 1e-10 * span, hi - 1e-10 * span)
    res = least_squares(
        lambda x: residual(to_state(x), s),
        x0,
        bounds=(lo, hi),
        max_nfev=n_iter,
        jac="3-point",
        method="trf",
    )
    out = to_state(res.x)
    return out, s.cost(out)

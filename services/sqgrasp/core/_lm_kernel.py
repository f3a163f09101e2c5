"""Bounded Levenberg-Marquardt for one superquadric, compiled (numba).

Private to :mod:`._mp_lm`. The same iteration as documented there, run in one compiled call
so that a least-squares solve costs no Python per trial. The objective is chosen by ``kind``:

- ``MP_SAMPLES`` (0): Marching Primitives' weighted truncated radial residual
  (:func:`._mp_kernel.normal_equations`; the sample set's ``values`` = observed SDF, ``extra`` =
  sqrt weights);
- ``UNION`` (1): the refinement's union residual
  (:func:`._refine_kernel.union_normal_equations`; ``values`` = clipped SDF, ``extra`` = caps).

A state is the boxed unknowns ``x8`` (e1, e2, ax, ay, az, tx, ty, tz) and the rotation (3, 3).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from . import _mp_kernel as mk
from . import _refine_kernel as rk
from ._jit import kernel

FloatArray = NDArray[np.float64]

MP_SAMPLES = 0
UNION = 1
_LAMBDA0 = 1e-3
_LAMBDA_MIN, _LAMBDA_MAX = 1e-9, 1e9


@kernel
def cost(kind: int, s: mk.SampleSet, x8: FloatArray, rot: FloatArray, parallel: bool) -> float:
    """Sum of squared residuals of the objective ``kind`` on the samples s at the state
    (x8, rot); with ``parallel``, Marching Primitives' large sample sets use the threaded
    kernel (same bits)."""
    if kind == MP_SAMPLES:
        return mk.cost(s, x8, rot, parallel)
    return rk.union_cost(s, x8, rot)


@kernel
def normal(
    kind: int, s: mk.SampleSet, x8: FloatArray, rot: FloatArray, parallel: bool
) -> tuple[float, FloatArray, FloatArray]:
    """Cost, ``J^T J`` (11, 11) and ``J^T r`` (11,) of the objective ``kind`` at (x8, rot)."""
    if kind == MP_SAMPLES:
        return mk.normal_equations(s, x8, rot, parallel)
    return rk.union_normal_equations(s, x8, rot)


@kernel
def levenberg_marquardt(
    kind: int,
    s: mk.SampleSet,
    x8: FloatArray,
    rot: FloatArray,
    lb: FloatArray,
    ub: FloatArray,
    n_iter: int,
    max_trials: int,
    parallel: bool,
) -> tuple[FloatArray, FloatArray, float, bool]:
    """``n_iter`` accepted LM steps from (x8, rot) on the samples s, at most ``max_trials``
    trials in all; ``parallel``: evaluate the objective with the threaded kernels (the same
    result).

    Returns the best state (x8, rot), its cost, and whether any step was accepted.
    """
    cost0, hess, grad = normal(kind, s, x8, rot, parallel)
    hess_new, grad_new = hess, grad
    lam = _LAMBDA0
    done = 0
    for _ in range(max_trials):
        # Damped Gauss-Newton step; boxed unknowns on a bound that would leave it are held.
        step = mk.damped_step(hess, grad, lam, x8, lb, ub)
        x8_t, rot_t = mk.apply_step(x8, rot, step, lb, ub)
        if done == n_iter - 1:
            cost_new = cost(kind, s, x8_t, rot_t, parallel)
        else:
            cost_new, hess_new, grad_new = normal(kind, s, x8_t, rot_t, parallel)
        if math.isfinite(cost_new) and cost_new < cost0:
            x8, rot, cost0 = x8_t, rot_t, cost_new
            done += 1
            if done == n_iter:
                break
            hess, grad = hess_new, grad_new
            lam = max(lam / 10.0, _LAMBDA_MIN)
        else:
            lam = min(lam * 10.0, _LAMBDA_MAX)
    return x8, rot, cost0, done > 0

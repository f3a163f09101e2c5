"""Marching Primitives' truncated radial superquadric distance and its analytic Jacobian.

Private to :mod:`sqgrasp.core.marching_primitives`. Everything here works in the
normalised units of that module (grid half side = 1) on points in the SQ's canonical frame.

The radial distance of a point ``q`` (canonical frame) is ``d = |q| (1 - F(q)^(-e1/2))``
with the inside-outside function ``F``. Fractional powers are evaluated through logarithms
that the value and all eleven derivatives share, so one call costs about ten transcendental
evaluations per point and never overflows (``F`` itself is only ever held as ``log F``).

Derivatives (``H = |q| G``, ``G = F^(-e1/2)``, ``bF = B/F``, ``cF = C/F``, ``xA = X/A``):

- ``dd/de1 = H/2 (log F - bF log B - cF log C)``
- ``dd/de2 = H/2 bF (log A - xA log X - yA log Y)``
- ``dd/da  = -H (bF xA / ax, bF yA / ay, cF / az)``
- ``dd/dq  = (1 - G) q/|q| + H (bF xA / qx, bF yA / qy, cF / qz)``

where ``X = (|qx|/ax)^(2/e2)``, ``Y`` likewise, ``A = X + Y``, ``B = A^(e2/e1)``,
``C = (|qz|/az)^(2/e1)`` and ``F = B + C``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .constants import tol

FloatArray = NDArray[np.float64]

# Smallest magnitude that enters a logarithm: keeps log finite for points on an SQ axis.
_TINY = 1e-300
_LOG_F_MIN = float(np.log(tol.min_inside_outside))


def _logs(
    q0: FloatArray, q1: FloatArray, q2: FloatArray, e1: float, e2: float, a: FloatArray
) -> tuple[FloatArray, ...]:
    """Shared logarithms: log X, log Y, log C, log A, log B, log F (clamped), X/A."""
    k2 = 2.0 / e2
    k1 = 2.0 / e1
    lx = k2 * (np.log(np.maximum(np.abs(q0), _TINY)) - np.log(a[0]))
    ly = k2 * (np.log(np.maximum(np.abs(q1), _TINY)) - np.log(a[1]))
    lc = k1 * (np.log(np.maximum(np.abs(q2), _TINY)) - np.log(a[2]))
    x = np.exp(lx)
    s = x + np.exp(ly)
    np.maximum(s, _TINY, out=s)
    la = np.log(s)
    x /= s  # X / A, in [0, 1]
    lb = (e2 / e1) * la
    lf = np.logaddexp(lb, lc)
    return lx, ly, lc, la, lb, lf, x


def radial_distance(
    q0: FloatArray, q1: FloatArray, q2: FloatArray, e1: float, e2: float, a: FloatArray
) -> FloatArray:
    """Untruncated radial distance ``|q| (1 - F^(-e1/2))`` at canonical-frame points.

    Parameters
    ----------
    q0, q1, q2 : (...) float
        Canonical-frame coordinates (any common shape).
    e1, e2 : float
        Shape exponents (> 0).
    a : (3,) float
        Semi-axes (> 0).

    Returns
    -------
    (...) float, negative inside.
    """
    _, _, _, _, _, lf, _ = _logs(q0, q1, q2, e1, e2, a)
    np.maximum(lf, _LOG_F_MIN, out=lf)
    g = np.exp(-0.5 * e1 * lf)
    n = np.sqrt(q0 * q0 + q1 * q1 + q2 * q2)
    return n * (1.0 - g)


def radial_distance_jac(
    q: FloatArray, e1: float, e2: float, a: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Radial distance and its derivatives at (3, n) canonical-frame points.

    Returns
    -------
    d : (n,) float
        Radial distance.
    d_shape : (5, n) float
        Derivatives with respect to (e1, e2, ax, ay, az).
    d_q : (3, n) float
        Derivatives with respect to the canonical coordinates (qx, qy, qz).
    """
    q0, q1, q2 = q[0], q[1], q[2]
    lx, ly, lc, la, lb, lf, xa = _logs(q0, q1, q2, e1, e2, a)
    clamped = lf < _LOG_F_MIN
    np.maximum(lf, _LOG_F_MIN, out=lf)
    bf = np.exp(lb - lf)
    bf[clamped] = 0.0  # F held at its floor: no dependence on the parameters there
    cf = 1.0 - bf
    cf[clamped] = 0.0
    ya = 1.0 - xa
    g = np.exp(-0.5 * e1 * lf)
    n = np.sqrt(q0 * q0 + q1 * q1 + q2 * q2)
    h = n * g
    d = n - h

    d_shape = np.zeros((5, q.shape[1]))
    half_h = 0.5 * h
    d_shape[0] = half_h * (lf - bf * lb - cf * lc)
    hb = h * bf
    d_shape[1] = 0.5 * hb * (la - xa * lx - ya * ly)
    d_shape[2] = -hb * xa / a[0]
    d_shape[3] = -hb * ya / a[1]
    d_shape[4] = -h * cf / a[2]

    # 1/q with 0 on an axis (the matching X/A or C/F factor vanishes there).
    inv = np.reciprocal(np.where(np.abs(q) > _TINY, q, np.inf))
    radial = (1.0 - g) / np.maximum(n, _TINY)
    d_q = radial * q
    d_q[0] += hb * xa * inv[0]
    d_q[1] += hb * ya * inv[1]
    d_q[2] += h * cf * inv[2]
    return d, d_shape, d_q

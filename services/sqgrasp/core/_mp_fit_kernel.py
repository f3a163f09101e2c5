"""The per-iteration set-up of one Marching Primitives region fit, compiled (numba).

Private to :mod:`._mp_fit`, whose ``fit_superquadric_tsdf`` documents the steps; normalised
units. Each function reproduces the numpy expression it replaced operation for operation
(products through BLAS as numpy's ``@`` does, sums in numpy's order), so the fit's output is
the same bit for bit; what goes is the Python cost of some thirty small array operations per
iteration.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from ._jit import kernel
from ._mp_kernel import Window, active_band

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]


@kernel
def size_valid(
    x8: FloatArray, rot: FloatArray, t_lb: FloatArray, t_ub: FloatArray, trunc: float
) -> NDArray[np.bool_]:
    """(6,) do the six axis end points ``t +- a_k R[:, k]`` stay within [t_lb, t_ub] grown by
    trunc (low x, y, z; high x, y, z)? x8 = (e1, e2, ax, ay, az, tx, ty, tz)."""
    out = np.zeros(6, dtype=np.bool_)
    for d in range(3):
        low = math.inf
        high = -math.inf
        for k in range(3):
            end = rot[d, k] * x8[2 + k]
            low = min(low, x8[5 + d] - end, x8[5 + d] + end)
            high = max(high, x8[5 + d] - end, x8[5 + d] + end)
        out[d] = low >= t_lb[d] - trunc
        out[3 + d] = high <= t_ub[d] + trunc
    return out


@kernel
def scale_upper(
    rot: FloatArray, t: FloatArray, corners: FloatArray, cap: float, floor: FloatArray
) -> FloatArray:
    """(3,) semi-axis upper bounds: mean ``|R^T (corner - t)|`` over the 8 box corners (8, 3),
    capped at cap, and never below floor (the lower bounds)."""
    body = np.abs(np.dot(corners - t, rot))  # (8, 3)
    out = np.zeros(3)
    for k in range(3):
        acc = body[0, k]
        for c in range(1, 8):
            acc += body[c, k]
        out[k] = max(min(acc / 8.0, cap), floor[k])
    return out


class PaddedBox(NamedTuple):
    """A region's padded box on the normalised grid: the grid's SDF values (nx, ny, nz) (NaN
    where carved), its axes ax (nx,), ay (ny,), az (nz,) and spacing, and the box's inclusive
    voxel index range [lo, hi] (3,) each."""

    values: FloatArray
    ax: FloatArray
    ay: FloatArray
    az: FloatArray
    spacing: float
    lo: IntArray
    hi: IntArray


class FitBounds(NamedTuple):
    """The bounds of a region's fit: the padded box's corners (8, 3), the boxed unknowns'
    lower and upper bounds lb, ub (8,), and the cap on the semi-axes."""

    corners: FloatArray
    lb: FloatArray
    ub: FloatArray
    scale_max: float


@kernel
def box_range(
    box: PaddedBox, x8: FloatArray, rot: FloatArray, margin: float
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Index range [i0, i1] (3,) each, inclusive, of the voxels of the padded box within
    ``margin`` of the SQ's oriented bounding box; empty where i1 < i0."""
    lo, hi, spacing = box.lo, box.hi, box.spacing
    half = np.dot(np.abs(rot), x8[2:5] + margin)
    i0 = np.zeros(3, dtype=np.int64)
    i1 = np.zeros(3, dtype=np.int64)
    origin = (box.ax[0], box.ay[0], box.az[0])
    for d in range(3):
        i0[d] = max(lo[d], int(math.ceil((x8[5 + d] - half[d] - origin[d]) / spacing - 1e-9)))
        i1[d] = min(hi[d], int(math.floor((x8[5 + d] + half[d] - origin[d]) / spacing + 1e-9)))
    return i0, i1


@kernel
def iteration_setup(
    box: PaddedBox,
    x8: FloatArray,
    rot: FloatArray,
    band: float,
    trunc: float,
    sigma2: float,
    inlier_const: float,
    bounds: FitBounds,
    parallel_min: int,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    """The active set of the SQ (x8, rot) in the padded box, its weights and bounds. A window
    of at least ``parallel_min`` voxels is scanned on all cores (same result; 0: never).

    Returns points (3, m), observed SDF (m,), weights (m,) and their square roots (m,), the
    upper bounds (8,) for this iterate, and the iterate clipped to them (8,).
    """
    i0, i1 = box_range(box, x8, rot, band)
    if i1[0] < i0[0] or i1[1] < i0[1] or i1[2] < i0[2]:
        pts, obs, dist = np.zeros((3, 0)), np.zeros(0), np.zeros(0)
    else:
        x, y, z = box.ax[i0[0] : i1[0] + 1], box.ay[i0[1] : i1[1] + 1], box.az[i0[2] : i1[2] + 1]
        sub = box.values[i0[0] : i1[0] + 1, i0[1] : i1[1] + 1, i0[2] : i1[2] + 1]
        parallel = 0 < parallel_min <= x.shape[0] * y.shape[0] * z.shape[0]
        pts, obs, dist = active_band(Window(x, y, z, sub), x8, rot, band, parallel)
    # Outlier weights: voxels observed inside get the posterior of being an inlier.
    weight = np.ones(obs.shape[0])
    for i in range(obs.shape[0]):
        if obs[i] < 0.0:
            diff = min(max(dist[i], -trunc), trunc) - obs[i]
            p = math.exp(-(diff * diff) / (2.0 * sigma2))
            weight[i] = p / (inlier_const + p)
    sqrt_w = np.sqrt(weight)
    corners, lb, ub, scale_max = bounds
    ub_x = ub.copy()
    ub_x[2:5] = scale_upper(rot, x8[5:8], corners, scale_max, lb[2:5])
    x8_c = np.zeros(8)
    for k in range(8):
        x8_c[k] = min(max(x8[k], lb[k]), ub_x[k])
    return pts, obs, weight, sqrt_w, ub_x, x8_c

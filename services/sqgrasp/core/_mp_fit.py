"""Fit one superquadric to one Marching Primitives region (step 2 of the algorithm).

Private to :mod:`sqgrasp.core.marching_primitives`; normalised units (grid half side = 1).

Only the voxels that can matter are ever evaluated: the active band ``|d| < 3 T`` and the
carve set ``d < nanRange`` both lie inside the SQ's oriented box grown by that margin,
because the radial distance is never shorter than the Euclidean distance to the surface. So
each evaluation covers the axis-aligned hull of that grown box, clipped to the region's
padded box, instead of the whole padded box (up to ~60^3 voxels in the reference).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from . import _threads
from ._mp_fit_kernel import (
    FitBounds,
    PaddedBox,
    box_range,
    iteration_setup,
    scale_upper,
    size_valid,
)
from ._mp_kernel import box_distances
from ._mp_lm import Samples, SQState, levenberg_marquardt, reference_trf

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]

_SQRT2 = float(np.sqrt(2.0))
_ROT_Z45 = np.array(
    [
        [np.cos(np.pi / 4), -np.sin(np.pi / 4), 0.0],
        [np.sin(np.pi / 4), np.cos(np.pi / 4), 0.0],
        [0.0, 0.0, 1.0],
    ]
)


@dataclass(frozen=True)
class FitSettings:
    """The per-region constants, already in normalised units."""

    truncation: float
    w: float
    tolerance: float
    relative_tolerance: float
    switch_tolerance: float
    max_switch: int
    iter_min: int
    max_opti_iter: int
    max_iter: int
    active_multiplier: float
    nan_range: float
    scale_init_ratio: float
    scale_max: float  # upper bound of a semi-axis: the grid half side (1 in these units)
    eps_min: float
    padding: int
    scale_min: float  # lower bound of a semi-axis (MPS.py uses the truncation; see MPParams)
    optimizer: str = "lm"  # "lm": analytic-Jacobian LM; "reference": scipy TRF as MPS.py
    # A region filling at least this share of its tightest box is also fitted from that box
    # (``marching_primitives``, "Box start"); 0: the reference's start alone.
    box_start_fill: float = 0.0


def _optimise(
    state: SQState, samples: Samples, lb: FloatArray, ub: FloatArray, cfg: FitSettings
) -> tuple[SQState, float]:
    if cfg.optimizer == "reference":
        return reference_trf(state, samples, lb, ub, cfg.max_opti_iter)
    return levenberg_marquardt(state, samples, lb, ub, cfg.max_opti_iter)


@dataclass(frozen=True)
class Grid:
    """The normalised SDF: values (nx, ny, nz) with NaN where carved, axes (3 x (n_d,)), spacing."""

    values: FloatArray
    axes: tuple[FloatArray, FloatArray, FloatArray]
    spacing: float

    @property
    def shape(self) -> tuple[int, int, int]:
        s = self.values.shape
        return (int(s[0]), int(s[1]), int(s[2]))


@dataclass(frozen=True)
class FitResult:
    """state: the fitted SQ; carve: flat voxel indices explained by it (sdf <= 0 and d < nanRange);
    n_in / n_out / n_in_strict: the acceptance counts over voxels inside the SQ;
    valid: (6,) the final size check (low x, y, z; high x, y, z)."""

    state: SQState
    carve: IntArray
    n_in: int
    n_out: int
    n_in_strict: int
    valid: NDArray[np.bool_]


@dataclass
class _Window:
    """Voxels of a sub-box: flat indices (m,), observed sdf (m,), radial distance d (m,)."""

    flat: IntArray
    sdf: FloatArray
    dist: FloatArray


def _window(grid: Grid, state: SQState, margin: float, lo: IntArray, hi: IntArray) -> _Window:
    """Radial distance of ``state`` at every voxel of the padded box [lo, hi] (inclusive) that
    lies within ``margin`` of the SQ's oriented bounding box."""
    box = PaddedBox(grid.values, *grid.axes, grid.spacing, lo, hi)
    i0, i1 = box_range(box, state.boxed(), state.rot, margin)
    if np.any(i1 < i0):
        empty = np.zeros(0)
        return _Window(np.zeros(0, dtype=np.intp), empty, empty)
    dist = box_distances(
        grid.axes[0][i0[0] : i1[0] + 1],
        grid.axes[1][i0[1] : i1[1] + 1],
        grid.axes[2][i0[2] : i1[2] + 1],
        state.boxed(),
        state.rot,
    )
    nx, ny, nz = grid.shape
    ii = np.arange(i0[0], i1[0] + 1)[:, None, None] * (ny * nz)
    jj = np.arange(i0[1], i1[1] + 1)[None, :, None] * nz
    kk = np.arange(i0[2], i1[2] + 1)[None, None, :]
    flat = (ii + jj + kk).ravel()
    sub = grid.values[i0[0] : i1[0] + 1, i0[1] : i1[1] + 1, i0[2] : i1[2] + 1].ravel()
    return _Window(flat, sub, dist)


def _duality_side(e: float, a_min: float) -> float:
    """Equal semi-axes of the 45-degree dual of a superellipse with exponent e."""
    if e <= 1.0:
        return ((1.0 - _SQRT2) * e + _SQRT2) * a_min
    return ((_SQRT2 / 2.0 - 1.0) * e + 2.0 - _SQRT2 / 2.0) * a_min


def switch_candidates(state: SQState) -> list[SQState]:
    """Axis-mismatch and duality alternatives of a fit (the EMS switching of MP).

    Two cyclic relabellings of the axes (exponents swapped), then, for each pair of axes whose
    lengths are within 20%, the shape rotated 45 degrees about the third axis with the dual
    exponent ``2 - e``.
    """
    e1, e2 = float(state.eps[0]), float(state.eps[1])
    a0, a1, a2 = (float(v) for v in state.scale)
    r0 = state.rot
    r1 = r0[:, [1, 2, 0]]
    r2 = r0[:, [2, 0, 1]]
    t = state.t
    out = [
        # C order, as every other rotation: the kernels are compiled once per memory layout
        # (a column-permuted view is F order).
        SQState(np.array([e2, e1]), np.array([a1, a2, a0]), np.ascontiguousarray(r1), t.copy()),
        SQState(np.array([e2, e1]), np.array([a2, a0, a1]), np.ascontiguousarray(r2), t.copy()),
    ]
    ratio = np.array([a1 / a0, a2 / a1, a0 / a2])
    if 0.8 < ratio[0] < 1.2:
        s = _duality_side(e2, min(a0, a1))
        out.append(SQState(np.array([e1, 2.0 - e2]), np.array([s, s, a2]), r0 @ _ROT_Z45, t.copy()))
    if 0.8 < ratio[1] < 1.2:
        s = _duality_side(e1, min(a1, a2))
        out.append(SQState(np.array([e2, 2.0 - e1]), np.array([s, s, a0]), r1 @ _ROT_Z45, t.copy()))
    if 0.8 < ratio[2] < 1.2:
        s = _duality_side(e1, min(a2, a0))
        out.append(SQState(np.array([e2, 2.0 - e1]), np.array([s, s, a1]), r2 @ _ROT_Z45, t.copy()))
    return out


def fit_superquadric_tsdf(
    grid: Grid, x_init: SQState, lo: IntArray, hi: IntArray, cfg: FitSettings
) -> FitResult:
    """The per-region fit of MP (``fitSuperquadricTSDF``) on the padded box [lo, hi]."""
    trunc = cfg.truncation
    band = cfg.active_multiplier * trunc
    t_lb = np.array([grid.axes[d][lo[d]] for d in range(3)])
    t_ub = np.array([grid.axes[d][hi[d]] for d in range(3)])
    corners = np.array(
        [
            [x, y, z]
            for x in (t_lb[0], t_ub[0])
            for y in (t_lb[1], t_ub[1])
            for z in (t_lb[2], t_ub[2])
        ]
    )
    lb = np.concatenate([[cfg.eps_min, cfg.eps_min], [cfg.scale_min] * 3, t_lb])
    ub = np.concatenate([[2.0, 2.0], [cfg.scale_max] * 3, t_ub])

    def bounds_for(s: SQState) -> FloatArray:
        u = ub.copy()
        u[2:5] = scale_upper(s.rot, s.t, corners, cfg.scale_max, lb[2:5])
        return u

    x = x_init.clipped(lb, bounds_for(x_init))
    cost = 0.0
    switched = 0
    sigma2 = float(np.exp(trunc) ** 2)
    box = PaddedBox(grid.values, *grid.axes, grid.spacing, lo, hi)
    bounds = FitBounds(corners, lb, ub, cfg.scale_max)
    band_parallel_min = _threads.PARALLEL_MIN_WINDOW if _threads.PARALLEL else 0
    for it in range(cfg.max_iter):
        if not size_valid(x.boxed(), x.rot, t_lb, t_ub, trunc).all():
            break
        # The active band |d| < band of non-carved voxels, their outlier weights (observed
        # inside: the posterior of being an inlier), and the bounds for this iterate.
        inlier_const = cfg.w / ((1.0 - cfg.w) * (2.0 * np.pi * sigma2) ** -0.5 * trunc)
        pts, sdf_a, weight, sqrt_w, ub_x, x8_c = iteration_setup(
            box, x.boxed(), x.rot, band, trunc, sigma2, inlier_const, bounds, band_parallel_min
        )
        n_active = len(sdf_a)
        if n_active == 0:
            break
        samples = Samples(pts, sdf_a, sqrt_w, trunc)
        sum_w = float(weight.sum())
        x_n, cost_n = _optimise(x.with_boxed(x8_c), samples, lb, ub_x, cfg)
        sigma2_n = max(cost_n / sum_w, 1e-300)
        cost_n /= n_active
        rel = abs(cost - cost_n) / cost_n if cost_n > 0 else 0.0
        if (cost_n < cfg.tolerance and it > 0) or (
            rel < cfg.relative_tolerance and switched >= cfg.max_switch and it > cfg.iter_min
        ):
            x = x_n
            break
        if rel < cfg.switch_tolerance and it != 0 and switched < cfg.max_switch:
            x, cost, sigma2 = _switch(
                x, x_n, cost, cost_n, sigma2_n, samples, sum_w, n_active, lb, bounds_for, cfg
            )
            switched += 1
        else:
            x, cost, sigma2 = x_n, cost_n, sigma2_n

    fin = _window(grid, x, max(cfg.nan_range, 0.0), lo, hi)
    obs = fin.sdf
    carve = fin.flat[(fin.dist < cfg.nan_range) & (obs <= 0.0)]
    inside = fin.dist <= 0.0
    obs_in = obs[inside]
    nan_in = np.isnan(obs_in)
    n_strict = int(np.count_nonzero(obs_in <= 0.0))
    return FitResult(
        state=x,
        carve=carve,
        n_in=n_strict + int(np.count_nonzero(nan_in)),
        n_out=int(np.count_nonzero(obs_in > 0.0)),
        n_in_strict=n_strict,
        valid=size_valid(x.boxed(), x.rot, t_lb, t_ub, trunc),
    )


def _switch(
    x: SQState,
    x_n: SQState,
    cost: float,
    cost_n: float,
    sigma2_n: float,
    samples: Samples,
    sum_w: float,
    n_active: int,
    lb: FloatArray,
    bounds_for: Callable[[SQState], FloatArray],
    cfg: FitSettings,
) -> tuple[SQState, float, float]:
    """Try the switching candidates of the previous iterate ``x``, best first; keep the first
    refit that beats both the current and the previous average cost, else take ``x_n``.

    A candidate outside the bounds starts from its projection onto them (the reference's
    ``except ValueError`` branch, which wrongly kept the unswitched result).
    """
    # Candidates start from their projection onto the bounds (e = 2 - e may leave (0, 2]).
    cands = [c.clipped(lb, bounds_for(c)) for c in switch_candidates(x)]
    costs = np.array([samples.cost(c) for c in cands])
    keep = np.flatnonzero(np.isfinite(costs))
    order = keep[np.argsort(costs[keep], kind="stable")]
    best = min(cost_n, cost)
    for i in order:
        x_s, cost_s = _optimise(cands[i], samples, lb, bounds_for(cands[i]), cfg)
        if cost_s / n_active < best:
            return x_s, cost_s / n_active, max(cost_s / sum_w, 1e-300)
    return x_n, cost_n, sigma2_n

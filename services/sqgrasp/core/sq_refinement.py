"""Refine a superquadric set against the SDF it came from (after Marching Primitives).

Why. Marching Primitives fits each region alone, with the *radial* distance (along the ray
through the SQ centre), two Levenberg-Marquardt iterations per call and a 1.2-voxel
truncation. The radial distance overstates the distance along a long face by the secant of
the angle to that ray (up to 7x near the ends of a 28 x 4 voxel plank), so the fitted faces
of planks and slats sit off the true surface by a fraction of a voxel. On the fitting grid
that hardly shows (faces only need to be right to within a voxel there), but the true volume
IoU of the shared chairs' MP sets is only 0.83 (chair6) and 0.76 (chair2) (Monte Carlo,
``metrics.sampled_volume_iou``), and grasps are placed on these surfaces.

What. Block coordinate descent on one objective, the union's SDF residual: superquadric ``i``
is refitted with the others held, to ``min(clip(d_i, +-T), cap_i) - clip(sdf, +-T)`` over
the grid samples around it, where ``d_i`` is a near-Euclidean distance (exact on spheres and
box faces, and near a box-like SQ's edges through a box bound, ``_refine_kernel``) and
``cap_i`` the others' clipped minimum. A few bounded Levenberg-Marquardt iterations per SQ
with the analytic Jacobian; a step is only taken when it lowers that cost, so every round
lowers the union's cost. The SQs are visited in order and each sees its predecessors' new
poses (Gauss-Seidel), so the result is deterministic. Nothing is added or removed: the count
and the rough layout are Marching Primitives'. Per round the centre and semi-axes move at
most 0.75 voxel and the exponents 0.05: the shape class is Marching Primitives' (left free,
a rail's e1 drifted from 0.14 to 0.75 in three rounds and lost 0.9% of the union's volume).

Measured (``bench/bench_mp.py``, one thread; true IoU = Monte Carlo against a 3x finer SDF):

    mesh          SQs   true IoU MP -> refined   grid IoU MP -> refined
    chair6         16        0.833 -> 0.997          0.984 -> 1.000
    chair2         32        0.770 -> 0.949          0.893 -> 0.936
    chair2 657k    32        0.770 -> 0.949          0.895 -> 0.937

(Against a 4x finer SDF, mean of 6 estimates: chair6 0.997, chair2 0.950, 657k chair 0.951,
standard errors 0.0001-0.0004.) Four LM iterations per SQ and round: five gave the same
IoUs (chair2 0.9499 both) in 17% more time.

The refinement costs a fifth to a third of Marching Primitives' time (``bench/bench_mp.py``;
the figures are in the README's performance table).

What was left on chair2 after the first version (0.927) was not the seat's shape: Taubin's
distance read 0.17 voxel for points 1.56 voxels past the seat's bottom edge, which pinned
the seat's bottom face 0.18 voxel low over its whole area (2.6% of the union as false
positive). With the box bound the same settings give 0.948. Left now: faces within 0.1
voxel of where they should be (1.9% false positive within 1 mm outside, 1.6% false negative
within 1 mm inside) and small steps of the real shape (the seat's 8 mm lip over its side
rails) whose surfaces lie on grid planes, so the 100^3 samples cannot see them.
Refitting against a finer SDF (150^3: true IoU 0.961) costs a second SDF, 1.2 s.

On chair2 the voxel IoU on the fitting grid stays below the true IoU: its faces lie within a
few hundredths of a voxel of grid planes (1,572 outside samples within 0.02 voxel of the
surface), so a face placed exactly on the surface leaves each of those samples on either
side by chance. Tried and not kept: a second residual on samples left on the wrong side of
the union's surface (a squared hinge, weight 1-10: grid IoU 0.932-0.916, true IoU lower);
more rounds (3: 0.944 true at 2x, 4: 0.945, each +0.15 s); truncations 0.7 and 0.9 (0.946,
0.941); interior depths measured past the soup's buried faces (the seat's boards overlap;
0.9449 at 2x either way, +0.8 s of SDF).

All lengths inside are in voxels of the SDF grid (points are grid indices).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from . import _refine_kernel as rk
from ._lm_kernel import UNION
from ._mp_kernel import SampleSet
from ._mp_lm import SQState, levenberg_marquardt
from .constants import tol
from .errors import InvalidInput
from .sdf_grid import SDFGrid
from .superquadric import Superquadric

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class RefineParams:
    """Settings of :func:`refine_superquadrics` (lengths in voxels of the SDF grid)."""

    rounds: int = 2  # passes over all SQs (0 = no refinement)
    truncation_voxels: float = 0.8  # residual truncation: only the surface band counts
    iterations: int = 4  # Levenberg-Marquardt iterations per SQ and round (5: same IoU, +17% time)
    max_shift_voxels: float = 0.75  # per round: centre and each semi-axis move at most this
    scale_min_voxels: float = 0.1  # smallest semi-axis
    max_epsilon_shift: float = 0.05  # per round: each exponent moves at most this

    def __post_init__(self) -> None:
        checks = [
            (
                isinstance(self.rounds, int) and 0 <= self.rounds <= 20,
                "rounds must be an integer in [0, 20]",
            ),
            (0.1 <= self.truncation_voxels <= 5.0, "truncation_voxels must be in [0.1, 5]"),
            (
                isinstance(self.iterations, int) and 1 <= self.iterations <= 100,
                "iterations must be an integer in [1, 100]",
            ),
            (0.0 < self.max_shift_voxels <= 10.0, "max_shift_voxels must be in (0, 10]"),
            (0.0 < self.scale_min_voxels <= 5.0, "scale_min_voxels must be in (0, 5]"),
            (0.0 <= self.max_epsilon_shift <= 2.0, "max_epsilon_shift must be in [0, 2]"),
        ]
        for ok, message in checks:
            if not ok:
                raise InvalidInput(f"refinement: {message}")


@dataclass(frozen=True)
class _Union:
    """The samples of one SQ's refit: points (3, n) [voxels], y (n,) clipped SDF, cap (n,)."""

    points: FloatArray
    y: FloatArray
    cap: FloatArray
    truncation: float

    def arrays(self) -> tuple[int, SampleSet]:
        """The objective as the compiled LM takes it (``_mp_lm.Objective``)."""
        return UNION, SampleSet(self.points, self.y, self.cap, self.truncation)


def _to_voxels(sq: Superquadric, sdf: SDFGrid) -> SQState:
    t = (sq.object_from_sq[:3, 3] - sdf.origin) / sdf.spacing
    return SQState(
        np.asarray(sq.epsilon, dtype=np.float64),
        np.asarray(sq.scale) / sdf.spacing,
        np.ascontiguousarray(sq.object_from_sq[:3, :3]),
        t,
    )


def _to_metres(s: SQState, sdf: SDFGrid) -> Superquadric:
    m = np.eye(4)
    m[:3, :3] = s.rot
    m[:3, 3] = sdf.origin + sdf.spacing * s.t
    return Superquadric((float(s.eps[0]), float(s.eps[1])), tuple(sdf.spacing * s.scale), m)


Box = tuple[NDArray[np.intp], NDArray[np.intp]]


def _box(s: SQState, grow: float, shape: tuple[int, int, int]) -> Box:
    """Index bounds (lo, hi inclusive) of the grid box holding the SQ's oriented box grown by ``grow``."""
    half = np.abs(s.rot) @ s.scale + grow
    lo = np.maximum(np.floor(s.t - half), 0).astype(np.intp)
    hi = np.minimum(np.ceil(s.t + half), np.asarray(shape) - 1).astype(np.intp)
    return lo, hi


def refine_superquadrics(
    sqs: list[Superquadric], sdf: SDFGrid, params: RefineParams = RefineParams()
) -> list[Superquadric]:
    """Refit every SQ of the set to the SDF with the others held (module docstring).

    Parameters
    ----------
    sqs : the superquadrics [m], object frame (as Marching Primitives returns them).
    sdf : the SDF grid they were fitted to.

    Returns
    -------
    The same number of superquadrics, in the same order.
    """
    if params.rounds == 0 or not sqs:
        return list(sqs)
    if not np.all(np.isfinite(sdf.values)):
        raise InvalidInput("refinement needs a finite SDF grid")
    trunc = params.truncation_voxels
    shift = params.max_shift_voxels
    values = np.asarray(sdf.values)
    states = [_to_voxels(sq, sdf) for sq in sqs]
    for _ in range(params.rounds):
        bands = np.array([_box(s, trunc, sdf.shape) for s in states], dtype=np.float64)  # (n, 2, 3)
        for i in range(len(states)):
            states[i] = _refit(i, states, bands, values, sdf.spacing, trunc, shift, params)
            bands[i] = _box(states[i], trunc, sdf.shape)
    return [_to_metres(s, sdf) for s in states]


def _refit(
    i: int,
    states: list[SQState],
    bands: FloatArray,
    values: FloatArray,
    spacing: float,
    trunc: float,
    shift: float,
    params: RefineParams,
) -> SQState:
    """SQ i refitted with the others held; ``bands[j]`` (2, 3) is the box (lo, hi inclusive)
    [voxels] of SQ j's band |d| < T; ``values`` the SDF [m] on its grid of ``spacing`` [m]."""
    s = states[i]
    lo, hi = _box(s, trunc + 2.0 * shift, values.shape)
    idx = [np.arange(lo[d], hi[d] + 1, dtype=np.float64) for d in range(3)]
    gx, gy, gz = np.meshgrid(*idx, indexing="ij")
    pts = np.ascontiguousarray(np.stack([gx.ravel(), gy.ravel(), gz.ravel()]))
    # The clipped SDF [voxels] of the box only (clipping the whole grid cost ~5 ms a call).
    y = np.clip(
        values[lo[0] : hi[0] + 1, lo[1] : hi[1] + 1, lo[2] : hi[2] + 1] / spacing, -trunc, trunc
    ).ravel()
    # The others' clipped distance: each only inside its own band's box (beyond, d >= T).
    cap = np.full(pts.shape[1], trunc)
    overlap = np.all(bands[:, 0] <= hi, axis=1) & np.all(bands[:, 1] >= lo, axis=1)
    for j in np.flatnonzero(overlap):
        if j != i:
            o = states[j]
            rk.lower_cap(pts, bands[j, 0], bands[j, 1], o.boxed(), o.rot, trunc, cap)
    np.maximum(cap, -trunc, out=cap)
    # Fit on the samples near the surface whose residual this SQ can change (those not
    # covered deep by the others); the other free samples of the box only check the result.
    d = rk.clipped_distances(pts, s.boxed(), s.rot, trunc)
    free = cap > -trunc
    near = free & (np.abs(d) < trunc)
    if np.count_nonzero(near) < 11:
        return s
    u = _union(pts, y, cap, near, trunc)
    de = params.max_epsilon_shift
    lb = np.concatenate(
        [
            np.maximum(s.eps - de, tol.min_epsilon),
            np.maximum(s.scale - shift, params.scale_min_voxels),
            s.t - shift,
        ]
    )
    ub = np.concatenate([np.minimum(s.eps + de, 2.0), s.scale + shift, s.t + shift])
    start = s.clipped(lb, ub)
    out, fitted_cost = levenberg_marquardt(start, u, lb, ub, params.iterations)
    if out is start or not np.all(np.isfinite(out.scale)):
        return s
    # The new surface band must stay inside the sample box (nothing beyond it was looked at;
    # the rotation is unbounded), and the cost over every free sample of the box, fitted or
    # not, must go down from the SQ's pose before the refit.
    new_lo, new_hi = _box(out, trunc, values.shape)
    if np.any(new_lo < lo) or np.any(new_hi > hi):
        return s
    rest = free & ~near
    rest_pts = np.ascontiguousarray(pts[:, rest])
    d_rest = rk.clipped_distances(rest_pts, out.boxed(), out.rot, trunc)
    after = fitted_cost + _union_cost(d_rest, cap[rest], y[rest])
    if after >= _union_cost(d[free], cap[free], y[free]):
        return s
    return out


def _union_cost(d: FloatArray, cap: FloatArray, y: FloatArray) -> float:
    """The union residual's sum of squares from this SQ's distances d, already clipped to
    [-trunc, trunc] (``rk.clipped_distances``; kernel docstring)."""
    r = np.minimum(d, cap) - y
    return float(np.sum(r * r))  # not r @ r: a BLAS call that wakes its thread pool


def _union(
    pts: FloatArray, y: FloatArray, cap: FloatArray, mask: NDArray[np.bool_], trunc: float
) -> _Union:
    return _Union(
        np.ascontiguousarray(pts[:, mask]),
        np.ascontiguousarray(y[mask]),
        np.ascontiguousarray(cap[mask]),
        trunc,
    )

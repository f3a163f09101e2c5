"""Marching Primitives (Liu et al., CVPR 2023): a truncated SDF -> a set of superquadrics.

The whole algorithm of the paper and its reference code, with that code's bugs fixed:

1. **Connectivity marching.** Threshold the SDF at ``(3/5)^k * nanmin(sdf)`` (k = 0..8, a
   level inside the object), stop once the level is above ``-0.3 T``; label the set
   26-connected; keep components of at least ``min_area`` voxels.
2. **Per region** (padded box of ``padding_voxels``): start at the centroid voxel (or the
   nearest region voxel), then up to ``max_iter`` rounds of: size check, active band
   ``|d_SQ| < 3 T``, outlier weights, a bounded nonlinear least-squares fit of the truncated
   radial distance (``max_opti_iter`` Levenberg-Marquardt iterations, analytic Jacobian),
   the variance update, the stopping rules and the switching between axis-mismatch and
   duality alternatives; when the final size check fails, the box is extended and refitted.
3. **Accept or reject** by the voxel counts inside the SQ, and carve: NaN the voxels the
   accepted SQ explains (or the region's voxels on rejection).

Fixes against the reference: rotations are held as matrices during the fit and converted
with intrinsic ZYX both ways (:func:`eul2rotm` / :func:`rotm2eul`); a switching candidate
that starts outside the bounds is projected onto them and its own result is used; the
marching level uses ``np.nanmin``.

Units. The reference works on a grid normalised to [-1, 1]; some of its constants are in those
units (the upper bound 1 of a semi-axis, the first variance ``exp(T)^2``, the absolute cost
tolerance). Here the grid is mapped to the same normalised frame (centre at the grid centre,
half of its longest side = 1) before fitting and the SQs are mapped back to metres, so every
such constant is relative to the grid and the result does not depend on the length unit.

Order. As in the original MATLAB ``MPS.m``, the regions of a pass are fitted one after
another (in ``regionprops`` order) and each is carved before the next is fitted, so a region
sees the voxels its predecessors explained as NaN. (SuperQ-GRASP's Python port, ``MPS.py``,
fits every region of a pass to the pass's starting SDF and carves them all afterwards.)
With ``workers > 1`` all regions of a pass are first fitted speculatively on a snapshot by
threads (the compiled kernels release the GIL); a speculative fit is kept only if no earlier
region changed a voxel of its final box, else it is redone, so the output is the sequential
one for any worker count.

Speed. The distance, the active-band selection, the cost and the Gauss-Newton normal
equations with the analytic Jacobian are compiled loops (``_mp_kernel``, numba, cached on
disk), and so are each iteration's set-up (``_mp_fit_kernel``) and the Levenberg-Marquardt
solve (``_lm_kernel``); only the active band ``|d| < 3 T`` of non-carved voxels is ever
gathered, inside the SQ's oriented box grown by the band; a sample at least T from the SQ's
box skips the distance (it clips to T), and so does one whose distance logarithm-free
lp-norm bounds already place beyond the band or the truncation (``_mp_kernel.radial_bounds``).
The largest LM sample sets and band-pass windows (a seat's) run on both cores, with the
serial result bit for bit (``_threads``). Its speed against SuperQ-GRASP's own ``MPS.py`` on
the same SDF is measured by ``bench/bench_mp.py --reference-mps``; the figures are in the
README's performance table. ``optimizer="reference"`` swaps in scipy's TRF with a numerical
Jacobian (the reference's optimiser) for comparison.

Thin parts (departure from the reference). The reference's SDF (mesh2sdf, ``level = 2/N``)
is the shell one voxel outside the surface, so its parts are ~2 voxels thicker than in this
project's exact SDF, and two of its thresholds were set on that shell: the semi-axis lower
bound T (1.2 voxels) and the stop level -0.3 T. On the exact SDF they sit one voxel further
in, so a plate thinner than 2T = 2.4 voxels cannot be fitted (its SQ is wider than the
plate, or none is accepted) and voxels less than 0.36 voxel deep never seed a region. Both
are moved in by ``shell_offset_voxels`` (default 1, the mesh2sdf shell): the floor becomes
``max(T - offset, 0.1 voxel)`` and the stop depth ``max(0.3 T - offset, 0)`` (marching then
ends when no region is found at any of the 9 levels or nothing lies strictly inside). Regions
as thick as 2T are fitted exactly as before; ``shell_offset_voxels=0`` is the reference's
rule on this SDF. Measured (``bench/bench_mp.py``, with the tie rule below): shared chair2
27 SQs IoU 0.831 -> 32 SQs 0.893, the 657k chair 0.834 -> 0.895, chair6 0.985 -> 0.984
(14 -> 16 SQs). Still short of
the issue's 0.947 (the reference's figure against its own, inflated occupancy): chair2's
parts are sheets 1.5-3 voxels apart whose surfaces lie within 0.05 voxel of grid planes
(1,850 of its 9,150 inside voxels are within 0.05 voxel of the surface), so every 0.1-voxel
error of an SQ face flips a whole layer of voxels; on the one-voxel-inflated SDF this MP with
``shell_offset_voxels=0`` reaches 0.937 against the inflated occupancy, as the reference
does with its rotm2eul fix.
Tried and not kept (no gain on chair2): a last pass at level 0 over the uncovered inside
voxels with the same fit and acceptance tests (its regions are surface shells and are
rejected), and a floor tied to the region's depth, ``min(T, depth)`` (same output).

Ties (departure from the reference). The first level of every pass is the minimum itself,
``values <= nanmin``. In general position that set is the deepest voxel alone, below any
``min_area`` > 1, and marching goes on to the level 0.6 ``nanmin``; only the truncation makes a
plateau there (every voxel deeper than T reads -T), which is the region the first pass is
meant to fit. But the faces of CAD models often lie parallel to grid planes, and then whole
layers of voxels hold exactly the same distance: on chair2 a pass met a minimum of -1.1
voxels shared by 6 voxels and a later one -0.987 shared by 1,178, and the reference fits such
a plateau as a region. Which regions a pass gets then depends on exact equality, and noise of
1e-9 voxel on the SDF changed chair2 from 28 to 32 SQs (eight noise seeds, all 32). So a
plateau at the minimum above -T counts as its first voxel alone (``_regions(deepest_only=
True)``), as it would with the ties broken; chair2 now gives the 32 SQs of the broken ties
(true IoU with the refinement 0.948 -> 0.950 at a 4x SDF, mean of 4 estimates; the same with
noise of any of 8 seeds). chair6 keeps its 16 SQs: its last bits still matter through the
switching, where candidates of near-square parts have costs equal to ~1e-10 (14-15 SQs with
noise, same IoU). The marching of the reference on generic input, a scanned or NeRF mesh, is
unchanged.

Box start (departure from the reference). The reference starts every region's fit small
(semi-axes 0.1 of the padded box) and lets it grow. Inside a thick solid the truncated SDF is
a flat -T, so a growing SQ's band of active voxels looks the same at every size: its average
cost hardly changes, the relative-cost rule (after the two switches) ends the fit within a
few rounds, and marching fills the rest of the solid with more SQs. On the 100^3 grid with the
default padding a 0.5 m cube came out as 50 SQs (``max_division``) covering grid IoU 0.55, a
sphere as 19, a cylinder as 6. So a region at least ``_BOX_START_MIN_HALF`` voxels thick on
each side of its centre whose voxels fill ``box_start_fill`` (0.5) of their tightest box
(axis-aligned or along their principal axes) is also fitted from that box, grown by T, with
exponents 0.3, and that fit is kept if it passes the size check in the same padded box, is
accepted and explains more voxels than the reference's. (Trying it only where the
reference's fit explained less than 90 % of the region left a 10 x 5 x 2 cm box at 5 SQs: its
fit held the region, the voxels shallower than T around it were tiled later.) A fit from
outside shrinks under the weight-1 voxels that lie outside the object, which no stopping rule
cuts short; the cube, sphere, cylinder and a turned box now come out
as one SQ each (``tests/unit/core/test_mp_box_start.py``). Thin parts keep the reference's
start: on the shape set's thin-walled buckets the box start also took curved wall pieces and
doubled their SQ count (bucket_b 337 -> 731). ``box_start_fill=0`` gives the reference's fit.

The fitting-grid IoU hides how far the faces are from the surface: estimated at random
points against a finer SDF (``metrics.sampled_volume_iou``) these SQ sets score 0.83
(chair6) and 0.77 (chair2). ``pipeline.decompose_sdf`` therefore follows this module with
``core.sq_refinement`` (0.997 and 0.950); this module itself stays the algorithm of the paper.
"""

from __future__ import annotations

import logging
import math
import os
import warnings
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import ndimage
from scipy.spatial.transform import Rotation

from ._mp_fit import FitResult, FitSettings, Grid, fit_superquadric_tsdf
from ._mp_lm import SQState
from .constants import tol
from .errors import InvalidInput
from .sdf_grid import SDFGrid
from .superquadric import Superquadric

log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]

_N_LEVELS = 9  # connRatio = [1, r, ..., r^8]
_STOP_LEVEL = 0.3  # stop when the marching level is above -0.3 T (on the reference's shell)
_SCALE_FLOOR_VOXELS = 0.1  # smallest semi-axis floor: keeps the radial distance finite
_STRUCTURE_26 = np.ones((3, 3, 3), dtype=bool)
_REJECT_OUT_FRACTION = 0.3
_BOX_START_EPSILON = 0.3  # exponents of the box start: nearly a box, so it starts outside
_BOX_START_MIN_HALF = 1.5  # [voxels] thinnest half side of a region given the box start


@dataclass(frozen=True)
class MPParams:
    """Marching Primitives settings; the defaults are the reference code's.

    The grid-dependent values are derived from the SDF grid when left at ``None``:
    ``padding_voxels = ceil(12 * truncation_ratio)`` (15) and ``min_area = ceil(N / 20)`` with N
    the longest grid side (5 for 100^3).
    """

    truncation_ratio: float = 1.2  # truncation T = ratio * spacing; the SDF is clipped to +-T
    padding_voxels: int | None = None  # region box padding and extension step
    min_area: int | None = None  # smallest region (voxels)
    max_division: int = 50  # most marching passes
    scale_init_ratio: float = 0.1  # first semi-axes = ratio * padded box extent
    nan_range_ratio: float = 0.5  # carve band = ratio * spacing
    w: float = 0.99  # outlier prior
    tolerance: float = 1e-6  # absolute average-cost stop (normalised units^2)
    relative_tolerance: float = 1e-4
    switch_tolerance: float = 0.1
    max_switch: int = 2
    iter_min: int = 2
    max_opti_iter: int = 2  # LM iterations per least-squares call
    max_iter: int = 15  # outer rounds per region
    active_multiplier: float = 3.0  # active band |d| < multiplier * T
    conn_ratio: float = 0.6  # marching levels ratio^k * nanmin(sdf), k = 0..8
    # Threads for speculative region fits (0 = os.cpu_count()). Off by default: on the shared
    # chairs most speculative fits are redone (neighbouring regions carve inside each
    # other's padded boxes), so on 2 cores threads did not pay (bench/bench_mp.py).
    workers: int = 1
    # "lm": bounded Levenberg-Marquardt with the analytic Jacobian (this implementation);
    # "reference": scipy least_squares TRF with a 3-point numerical Jacobian, as MPS.py
    # (about 20x slower; for comparison in bench/bench_mp.py).
    optimizer: str = "lm"
    # Offset [voxels] between the surface this SDF puts at 0 and the surface the reference's
    # thresholds were set on: mesh2sdf's shell lies one voxel (level 2/N) outside the mesh,
    # so the reference's semi-axis floor T and stop level -0.3 T sit one voxel further out
    # than on an exact SDF. Both are moved in by this offset (module docstring, "Thin parts");
    # 0 applies them unchanged to this SDF.
    shell_offset_voxels: float = 1.0
    # A region whose voxels fill at least this share of their tightest box (axis-aligned or
    # along their principal axes) is also fitted from that box, and the fit explaining more
    # voxels is kept (module docstring, "Box start"); 0: the reference's start alone.
    box_start_fill: float = 0.5

    def __post_init__(self) -> None:
        def need(ok: bool, name: str) -> None:
            if not ok:
                raise InvalidInput(f"MPParams.{name} is out of range: {getattr(self, name)!r}")

        def is_int(v: object) -> bool:
            return isinstance(v, int | np.integer) and not isinstance(v, bool)

        def finite(v: object) -> bool:
            return isinstance(v, int | float | np.floating | np.integer) and math.isfinite(float(v))

        need(finite(self.truncation_ratio) and self.truncation_ratio > 0, "truncation_ratio")
        need(
            self.padding_voxels is None
            or (is_int(self.padding_voxels) and self.padding_voxels >= 0),
            "padding_voxels",
        )
        need(self.min_area is None or (is_int(self.min_area) and self.min_area >= 1), "min_area")
        need(is_int(self.max_division) and self.max_division >= 1, "max_division")
        need(finite(self.scale_init_ratio) and self.scale_init_ratio > 0, "scale_init_ratio")
        need(finite(self.nan_range_ratio) and self.nan_range_ratio >= 0, "nan_range_ratio")
        need(finite(self.w) and 0 <= self.w < 1, "w")
        for name in ("tolerance", "relative_tolerance", "switch_tolerance", "active_multiplier"):
            need(finite(getattr(self, name)) and getattr(self, name) > 0, name)
        for name in ("max_switch", "iter_min"):
            need(is_int(getattr(self, name)) and getattr(self, name) >= 0, name)
        for name in ("max_opti_iter", "max_iter"):
            need(is_int(getattr(self, name)) and getattr(self, name) >= 1, name)
        need(finite(self.conn_ratio) and 0 < self.conn_ratio < 1, "conn_ratio")
        need(
            finite(self.shell_offset_voxels) and self.shell_offset_voxels >= 0,
            "shell_offset_voxels",
        )
        need(finite(self.box_start_fill) and 0 <= self.box_start_fill <= 1, "box_start_fill")
        need(is_int(self.workers) and self.workers >= 0, "workers")
        need(self.optimizer in ("lm", "reference"), "optimizer")


def eul2rotm(euler_zyx: ArrayLike) -> FloatArray:
    """(3, 3) rotation ``Rz(z) Ry(y) Rx(x)`` of MP's angles (z, y, x) [rad] (intrinsic ZYX)."""
    e = np.asanyarray(euler_zyx, dtype=np.float64)
    if e.shape != (3,):
        raise InvalidInput(f"euler angles must have shape (3,), got {e.shape}")
    rot: FloatArray = Rotation.from_euler("ZYX", e).as_matrix()
    return rot


def rotm2eul(rotation: ArrayLike) -> FloatArray:
    """(3,) intrinsic ZYX angles (z, y, x) [rad] of a rotation matrix: the inverse of
    :func:`eul2rotm` (the reference used extrinsic 'zyx' here, which is not)."""
    r = np.asanyarray(rotation, dtype=np.float64)
    if r.shape != (3, 3):
        raise InvalidInput(f"rotation must have shape (3, 3), got {r.shape}")
    with warnings.catch_warnings():
        # At gimbal lock scipy sets the third angle to 0 and warns; the angles still
        # reproduce the matrix, which is all an MP row needs.
        warnings.simplefilter("ignore", UserWarning)
        euler: FloatArray = Rotation.from_matrix(r).as_euler("ZYX")
        return euler


@dataclass(frozen=True)
class _Region:
    """A marching region: its voxels (flat indices), padded box [lo, hi], start point (3,)."""

    voxels: IntArray
    bbox_lo: IntArray
    bbox_hi: IntArray
    start: FloatArray


@dataclass(frozen=True)
class _Normaliser:
    """Grid frame <-> normalised frame: p_n = (p - centre) / half_side."""

    centre: FloatArray
    half_side: float


def _settings(params: MPParams, trunc_n: float, spacing_n: float) -> FitSettings:
    pad = params.padding_voxels
    if pad is None:
        pad = math.ceil(12.0 * params.truncation_ratio - 1e-9)
    return FitSettings(
        truncation=trunc_n,
        w=params.w,
        tolerance=params.tolerance,
        relative_tolerance=params.relative_tolerance,
        switch_tolerance=params.switch_tolerance,
        max_switch=params.max_switch,
        iter_min=params.iter_min,
        max_opti_iter=params.max_opti_iter,
        max_iter=params.max_iter,
        active_multiplier=params.active_multiplier,
        nan_range=params.nan_range_ratio * spacing_n,
        scale_init_ratio=params.scale_init_ratio,
        scale_max=1.0,
        scale_min=max(
            trunc_n - params.shell_offset_voxels * spacing_n, _SCALE_FLOOR_VOXELS * spacing_n
        ),
        eps_min=tol.min_epsilon,
        padding=int(pad),
        optimizer=params.optimizer,
        box_start_fill=params.box_start_fill,
    )


def _bounding_box(mask: NDArray[np.bool_]) -> tuple[slice, slice, slice] | None:
    """The smallest block holding every True voxel of the 3-D mask, None if there is none
    (projections: far cheaper than ``np.argwhere`` on a 100^3 grid)."""
    crop = []
    for d in range(3):
        hit = np.flatnonzero(mask.any(axis=tuple(e for e in range(3) if e != d)))
        if len(hit) == 0:
            return None
        crop.append(slice(int(hit[0]), int(hit[-1]) + 1))
    return crop[0], crop[1], crop[2]


def _regions(
    values: FloatArray,
    level: float,
    min_area: int,
    pad: int,
    grid: Grid,
    lo: IntArray,
    hi: IntArray,
    deepest_only: bool = False,
) -> list[_Region]:
    """26-connected components of ``values <= level`` with at least ``min_area`` voxels.

    Only the block [lo, hi] (inclusive) is labelled: it holds every voxel that was ever
    inside. Regions come in the order MATLAB's ``regionprops`` gives them (by their first
    voxel in column-major order, x fastest), because carving is sequential and so the order
    matters. ``deepest_only``: the set is the first voxel (C order) holding the block's
    minimum alone, what ``values <= nanmin`` is in general position (module docstring, "Ties").
    """
    block = values[lo[0] : hi[0] + 1, lo[1] : hi[1] + 1, lo[2] : hi[2] + 1]
    if deepest_only:
        mask = np.zeros(block.shape, dtype=bool)
        mask.flat[int(np.nanargmin(block))] = True
    else:
        mask = block <= level
    # Label only the bounding box of the voxels at or below the level (deep levels and late
    # passes keep few): the components, and so the regions, are the same.
    crop = _bounding_box(mask)
    if crop is None:
        return []
    lo = lo + np.array([c.start for c in crop], dtype=np.intp)
    labels, n = ndimage.label(mask[crop], structure=_STRUCTURE_26)
    if n == 0:
        return []
    areas = np.bincount(labels.ravel(), minlength=n + 1)
    shape = np.asarray(values.shape)
    found: list[tuple[int, _Region]] = []
    for k, sl in enumerate(ndimage.find_objects(labels), start=1):
        if sl is None or areas[k] < min_area:
            continue
        offset = np.array([s.start for s in sl], dtype=np.intp)
        idx = np.argwhere(labels[sl] == k) + offset + lo  # (m, 3) grid indices, C order
        first = int(np.ravel_multi_index(idx.T, values.shape, order="F").min())
        c_lo = idx.min(axis=0)
        c_hi = idx.max(axis=0)
        # Start at the centroid voxel if it is in the region, else at the nearest region voxel.
        centre = np.floor(idx.mean(axis=0)).astype(np.intp)
        d2 = np.sum((idx - centre) ** 2, axis=1)
        start_idx = idx[int(np.argmin(d2))]
        start = np.array([grid.axes[d][start_idx[d]] for d in range(3)])
        found.append(
            (
                first,
                _Region(
                    voxels=np.ravel_multi_index(idx.T, values.shape),
                    bbox_lo=np.maximum(c_lo - pad, 0),
                    bbox_hi=np.minimum(c_hi + pad, shape - 1),
                    start=start,
                ),
            )
        )
    found.sort(key=lambda fr: fr[0])
    return [r for _, r in found]


def _tightest_box(
    idx: FloatArray,
) -> tuple[FloatArray, FloatArray, FloatArray, float]:
    """The tighter of the axis-aligned and the principal-axes box of voxels ``idx`` (m, 3)
    [voxel units]: rotation (3, 3) box -> grid, centre (3,) and half sides (3,) [voxel units,
    each voxel a unit cube], and the share of the box the voxels fill."""
    mean = idx.mean(axis=0)
    frames = [np.eye(3)]
    if len(idx) > 3:
        _, vecs = np.linalg.eigh(np.cov((idx - mean).T))
        if np.linalg.det(vecs) < 0:
            vecs[:, 0] = -vecs[:, 0]
        frames.append(vecs)
    best: tuple[FloatArray, FloatArray, FloatArray, float] | None = None
    for rot in frames:
        along = (idx - mean) @ rot
        lo, hi = along.min(axis=0) - 0.5, along.max(axis=0) + 0.5
        fill = len(idx) / float(np.prod(hi - lo))
        if best is None or fill > best[3] + 1e-9:  # ties: the axis-aligned box
            best = (rot, mean + rot @ (0.5 * (lo + hi)), 0.5 * (hi - lo), fill)
    assert best is not None
    return best


def _box_start_fit(
    grid: Grid, region: _Region, cfg: FitSettings, res: FitResult, lo: IntArray, hi: IntArray
) -> FitResult:
    """The fit from the region's tightest box (module docstring, "Box start") when the region
    fills at least ``cfg.box_start_fill`` of it and is ``_BOX_START_MIN_HALF`` voxels thick on
    each side of its centre; the reference's fit ``res`` when the box fit is not accepted,
    fails the size check in the same box [lo, hi], or explains no more voxels."""
    if cfg.box_start_fill <= 0:
        return res
    idx = np.stack(np.unravel_index(region.voxels, grid.shape), axis=1).astype(np.float64)
    rot, centre, half, fill = _tightest_box(idx)
    if fill < cfg.box_start_fill or half.min() < _BOX_START_MIN_HALF:
        return res
    origin = np.array([grid.axes[d][0] for d in range(3)])
    start = SQState(
        np.full(2, _BOX_START_EPSILON),
        half * grid.spacing + cfg.truncation,  # the region lies T inside the surface
        rot,
        origin + grid.spacing * centre,
    )
    box = fit_superquadric_tsdf(grid, start, lo, hi, cfg)
    if box.valid.all() and _accepted(box, 1) and len(box.carve) > len(res.carve):
        return box
    return res


def _fit_region(
    grid: Grid, region: _Region, cfg: FitSettings
) -> tuple[FitResult, IntArray, IntArray]:
    """Fit, and while the size check fails, extend the box by the padding and refit; then,
    for a region that fills its box, the fit from that box when it explains more.

    Returns the fit and the final padded box [lo, hi] (inclusive): the fit read no voxel
    outside it."""
    res, lo, hi = _reference_fit(grid, region, cfg)
    return _box_start_fit(grid, region, cfg, res, lo, hi), lo, hi


def _reference_fit(
    grid: Grid, region: _Region, cfg: FitSettings
) -> tuple[FitResult, IntArray, IntArray]:
    """The reference's fit from its small start, extending the box while the size check
    fails; the fit and the final padded box [lo, hi] (inclusive)."""
    lo = region.bbox_lo.copy()
    hi = region.bbox_hi.copy()
    top = np.asarray(grid.shape, dtype=np.intp) - 1
    while True:
        extent = (hi - lo).astype(np.float64) * grid.spacing
        x_init = SQState(
            np.array([1.0, 1.0]), cfg.scale_init_ratio * extent, np.eye(3), region.start.copy()
        )
        res = fit_superquadric_tsdf(grid, x_init, lo, hi, cfg)
        if res.valid.all():
            return res, lo, hi
        grow_lo = ~res.valid[:3]
        grow_hi = ~res.valid[3:]
        if np.any(lo[grow_lo] == 0) or np.any(hi[grow_hi] == top[grow_hi]) or cfg.padding == 0:
            return res, lo, hi  # the box already touches the grid border where it would grow
        lo = np.where(grow_lo, np.maximum(lo - cfg.padding, 0), lo)
        hi = np.where(grow_hi, np.minimum(hi + cfg.padding, top), hi)


def _accepted(res: FitResult, min_area: int) -> bool:
    total = res.n_in + res.n_out
    if total == 0:
        return False
    return not (
        res.n_out / total > _REJECT_OUT_FRACTION or res.n_in < min_area or res.n_in_strict <= 1
    )


def _march_pass(
    values: FloatArray,
    axes: tuple[FloatArray, ...],
    spacing: float,
    regions: list[_Region],
    cfg: FitSettings,
    min_area: int,
    pool: ThreadPoolExecutor | None,
    states: list[SQState],
) -> int:
    """Fit and carve the regions of one pass, in order, as the reference does: region i is
    fitted to the SDF as carved by regions 0..i-1. Returns how many were accepted.

    With a thread pool every region is first fitted to the SDF as it was at the start of
    the pass (a snapshot); a speculative fit is kept only when no earlier region of the pass
    changed a voxel inside its final box (the only voxels it read), and is otherwise redone
    on the current SDF. So the result is the sequential one whatever the number of workers.
    """
    speculative: list[Future[tuple[FitResult, IntArray, IntArray]]] | None = None
    if pool is not None and len(regions) > 1:
        snapshot = Grid(values.copy(), axes, spacing)  # type: ignore[arg-type]
        speculative = [pool.submit(_fit_region, snapshot, r, cfg) for r in regions]
    live = Grid(values, axes, spacing)  # type: ignore[arg-type]
    dirty = np.zeros(values.shape, dtype=bool) if speculative is not None else None
    flat = values.reshape(-1)
    n_acc = 0
    for i, region in enumerate(regions):
        if speculative is not None and dirty is not None:
            res, lo, hi = speculative[i].result()
            if dirty[lo[0] : hi[0] + 1, lo[1] : hi[1] + 1, lo[2] : hi[2] + 1].any():
                res, lo, hi = _fit_region(live, region, cfg)
        else:
            res, lo, hi = _fit_region(live, region, cfg)
        if _accepted(res, min_area):
            changed = res.carve
            states.append(res.state)
            n_acc += 1
        else:
            changed = region.voxels
        flat[changed] = np.nan
        if dirty is not None:
            dirty.reshape(-1)[changed] = True
    return n_acc


def marching_primitives(
    sdf: SDFGrid,
    params: MPParams = MPParams(),  # noqa: B008 - frozen dataclass, safe as a default
    progress: Callable[[float, str], None] | None = None,
) -> list[Superquadric]:
    """Decompose a truncated SDF into superquadrics.

    Parameters
    ----------
    sdf : SDFGrid
        Signed distances [m] on a regular grid, negative inside. Values are clipped to
        ``+-truncation_ratio * spacing`` as in the reference.
    params : MPParams
        Algorithm settings.
    progress : callable (fraction in [0, 1], message), optional
        Called after every marching pass.

    Returns
    -------
    list of Superquadric
        In the object (grid) frame, metres, in the order they were accepted.
    """
    if not isinstance(params, MPParams):
        raise InvalidInput(f"params must be MPParams, got {type(params).__name__}")
    values_m = np.asarray(sdf.values, dtype=np.float64)
    if np.all(np.isnan(values_m)):
        raise InvalidInput("SDF has no finite value")
    shape = np.asarray(values_m.shape)
    half_side = 0.5 * sdf.spacing * float(shape.max() - 1)
    norm = _Normaliser(sdf.origin + 0.5 * sdf.spacing * (shape - 1), half_side)
    spacing_n = sdf.spacing / half_side
    trunc_n = params.truncation_ratio * spacing_n
    values = values_m / half_side
    np.maximum(values, -trunc_n, out=values)  # np.clip, 3x faster; NaN stays NaN either way
    np.minimum(values, trunc_n, out=values)
    axes = tuple(
        (sdf.origin[d] + sdf.spacing * np.arange(shape[d]) - norm.centre[d]) / half_side
        for d in range(3)
    )
    cfg = _settings(params, trunc_n, spacing_n)
    min_area = params.min_area if params.min_area is not None else math.ceil(int(shape.max()) / 20)
    workers = params.workers or (os.cpu_count() or 1)
    ratios = params.conn_ratio ** np.arange(_N_LEVELS)

    states: list[SQState] = []
    # Marching stops at levels above -stop_depth (or once nothing lies strictly inside).
    stop_depth = max(_STOP_LEVEL * trunc_n - params.shell_offset_voxels * spacing_n, 0.0)
    initial_inside = max(int(np.count_nonzero(values < -stop_depth)), 1)
    inside_box = _bounding_box(values <= 0.0)
    if inside_box is None:
        return []
    block_lo = np.array([sl.start for sl in inside_box], dtype=np.intp)
    block_hi = np.array([sl.stop - 1 for sl in inside_box], dtype=np.intp)
    level_idx = 0
    n_division = 0
    pool = ThreadPoolExecutor(max_workers=workers) if workers > 1 else None
    try:
        while n_division < params.max_division:
            block = values[
                block_lo[0] : block_hi[0] + 1,
                block_lo[1] : block_hi[1] + 1,
                block_lo[2] : block_hi[2] + 1,
            ]
            if np.all(np.isnan(block)):
                break
            deepest = float(np.nanmin(block))
            level = ratios[level_idx] * deepest
            if level > -stop_depth or level >= 0.0:
                break
            # At the first level (the minimum itself) a plateau of tied values counts as one
            # voxel unless it is the truncation's (module docstring, "Ties").
            tie_free = level_idx == 0 and deepest > -trunc_n
            regions = _regions(
                values,
                level,
                min_area,
                cfg.padding,
                Grid(values, axes, spacing_n),
                block_lo,
                block_hi,
                deepest_only=tie_free,
            )
            if not regions:
                level_idx += 1
                if level_idx >= _N_LEVELS:
                    break
                continue
            level_idx = 0
            n_acc = _march_pass(values, axes, spacing_n, regions, cfg, min_area, pool, states)
            n_division += 1
            if progress is not None:
                left = int(np.count_nonzero(values < -stop_depth))
                progress(
                    min(1.0, 1.0 - left / initial_inside),
                    f"pass {n_division}: {len(regions)} regions, {n_acc} accepted, {len(states)} SQs",
                )
            log.debug("MP pass %d: %d regions, %d accepted", n_division, len(regions), n_acc)
    finally:
        if pool is not None:
            pool.shutdown(wait=True)
    if progress is not None:
        progress(1.0, f"{len(states)} superquadrics")
    return [_to_superquadric(s, norm) for s in states]


def _to_superquadric(state: SQState, norm: _Normaliser) -> Superquadric:
    """Normalised state -> object-frame Superquadric [m].

    The rotation goes over as a matrix (re-orthonormalised: LM updates multiply small
    rotations and drift by ~1e-15 a step), not through Euler angles, which lose a degree
    of freedom at gimbal lock; :func:`rotm2eul` gives the MP row angles when wanted.
    """
    u, _, vt = np.linalg.svd(state.rot)
    rot = u @ vt
    if np.linalg.det(rot) < 0:  # cannot happen for products of rotations; guard anyway
        rot = u @ np.diag([1.0, 1.0, -1.0]) @ vt
    object_from_sq = np.eye(4)
    object_from_sq[:3, :3] = rot
    object_from_sq[:3, 3] = state.t * norm.half_side + norm.centre
    eps = np.clip(state.eps, tol.min_epsilon, 2.0)
    a = state.scale * norm.half_side
    return Superquadric(
        (float(eps[0]), float(eps[1])), (float(a[0]), float(a[1]), float(a[2])), object_from_sq
    )

"""Marching Primitives' truncated radial superquadric distance, compiled (numba).

Private to :mod:`sqgrasp.core.marching_primitives`. Everything here works in the normalised
units of that module (grid half side = 1).

The radial distance of a grid-frame point ``p`` to an SQ with rotation ``R`` (body -> grid)
and centre ``t`` is ``d = |q| (1 - F(q)^(-e1/2))`` with ``q = R^T (p - t)`` and the
inside-outside function ``F``. Fractional powers are evaluated through logarithms that the
value and all eleven derivatives share, and ``F`` is only ever held as ``log F`` (it
overflows for small exponents far from the SQ). ``F`` is floored at ``min_inside_outside``
as in the reference.

Derivatives (``H = |q| G``, ``G = F^(-e1/2)``, ``bF = B/F``, ``cF = C/F``, ``xA = X/A``):

- ``dd/de1 = H/2 (log F - bF log B - cF log C)``
- ``dd/de2 = H/2 bF (log A - xA log X - yA log Y)``
- ``dd/da  = -H (bF xA / ax, bF yA / ay, cF / az)``
- ``dd/dq  = (1 - G) q/|q| + H (bF xA / qx, bF yA / qy, cF / qz)``

where ``X = (|qx|/ax)^(2/e2)``, ``Y`` likewise, ``A = X + Y``, ``B = A^(e2/e1)``,
``C = (|qz|/az)^(2/e1)`` and ``F = B + C``. The rotation enters through a body-frame
increment ``R <- R exp([w]x)`` (``dq/dw = [q]x``) and the centre through ``dq/dt = -R^T``.

Most samples never need the logarithms: a sample at least T from the SQ's box clips to T
(the radial distance is never below the distance to the box), and :func:`radial_bounds`
brackets ``d`` from lp-norm inequalities alone, which decides most of the rest (on chair6's
fits, 640k of the 680k band-pass voxels outside the band and 131k of 686k LM samples that
clip). The decided samples get exactly the values the full evaluation gives.

The kernels loop over points once, without temporaries, and accumulate the Gauss-Newton
normal equations in the same pass. Sums run over fixed blocks of points that are added in
order, so results are bit-for-bit the same on every run and for any thread count.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba as nb
import numpy as np
from numpy.typing import NDArray

from . import _threads  # noqa: F401 - sets the threading layer before any parallel kernel compiles
from ._jit import kernel, parallel_kernel
from .constants import tol

FloatArray = NDArray[np.float64]

_TINY = 1e-300  # smallest magnitude that enters a logarithm (points on an SQ axis)
_LOG_F_MIN = math.log(tol.min_inside_outside)


class PointTerms(NamedTuple):
    """The shared terms of the radial distance at one canonical-frame point q (:func:`_point`),
    with X = (|qx|/ax)^(2/e2), Y = (|qy|/ay)^(2/e2), C = (|qz|/az)^(2/e1), A = X + Y,
    B = A^(e2/e1) and F = B + C."""

    d: float  # radial distance |q| (1 - g), negative inside
    n: float  # |q|
    g: float  # F^(-e1/2), i.e. 1/G
    lx: float  # log X
    ly: float  # log Y
    lc: float  # log C
    la: float  # log A
    lb: float  # log B
    lf: float  # log F, floored at log(tol.min_inside_outside)
    xa: float  # X / A
    clamped: float  # 1.0 if F sat on its floor, else 0.0


@kernel
def _point(
    qx: float, qy: float, qz: float, e1: float, e2: float, lax: float, lay: float, laz: float
) -> PointTerms:
    """The :class:`PointTerms` at the canonical-frame point q (``lax`` etc.: log semi-axes)."""
    k2 = 2.0 / e2
    k1 = 2.0 / e1
    lx = k2 * (math.log(max(abs(qx), _TINY)) - lax)
    ly = k2 * (math.log(max(abs(qy), _TINY)) - lay)
    lc = k1 * (math.log(max(abs(qz), _TINY)) - laz)
    x = math.exp(lx)
    s = max(x + math.exp(ly), _TINY)
    la = math.log(s)
    xa = x / s
    lb = (e2 / e1) * la
    hi = max(lb, lc)
    lf = hi + math.log1p(math.exp(-abs(lb - lc)))
    clamped = 0.0
    if lf < _LOG_F_MIN:
        lf = _LOG_F_MIN
        clamped = 1.0
    g = math.exp(-0.5 * e1 * lf)
    n = math.sqrt(qx * qx + qy * qy + qz * qz)
    return PointTerms(n * (1.0 - g), n, g, lx, ly, lc, la, lb, lf, xa, clamped)


@kernel
def local_point(
    points: FloatArray, i: int, rot: FloatArray, t: FloatArray
) -> tuple[float, float, float]:
    """Canonical-frame coordinates ``R^T (p_i - t)`` of column i of the (3, n) points."""
    px = points[0, i] - t[0]
    py = points[1, i] - t[1]
    pz = points[2, i] - t[2]
    return (
        rot[0, 0] * px + rot[1, 0] * py + rot[2, 0] * pz,
        rot[0, 1] * px + rot[1, 1] * py + rot[2, 1] * pz,
        rot[0, 2] * px + rot[1, 2] * py + rot[2, 2] * pz,
    )


@kernel
def box_gap2(qx: float, qy: float, qz: float, a: FloatArray) -> float:
    """Squared distance from the canonical-frame point q to the box |q| <= a (0 inside)."""
    gx = max(abs(qx) - a[0], 0.0)
    gy = max(abs(qy) - a[1], 0.0)
    gz = max(abs(qz) - a[2], 0.0)
    gap2: float = gx * gx + gy * gy + gz * gz
    return gap2


@kernel
def radial_bounds(
    qx: float, qy: float, qz: float, inv_a: FloatArray, e1: float, e2: float, gf: float
) -> tuple[float, float]:
    """Lower and upper bounds of the radial distance ``d`` at the canonical-frame point q,
    without a logarithm (``inv_a``: (3,) reciprocal semi-axes; ``gf``: ``G`` at the floor of
    ``F``, :func:`g_floor`).

    ``G = F^(e1/2) = L_p1(L_p2(|qx|/ax, |qy|/ay), |qz|/az)`` with ``p = 2/e``, and an L_p
    norm falls as p grows: for e in [1, 2] it lies between the L_2 and the L_1 norm, for
    e <= 1 between the L_inf and the L_2 norm. Both bounds are monotone in their arguments,
    so they compose into bounds of ``G``, and ``d = |q| (1 - 1/G)`` grows with ``G``.
    Callers skip a sample's logarithms where the bounds already decide it (its distance
    clips to a truncation or lies outside a band); they keep a relative margin
    (``decided``) for the rounding of the exact evaluation.
    """
    u = abs(qx) * inv_a[0]
    v = abs(qy) * inv_a[1]
    w = abs(qz) * inv_a[2]
    l2 = math.sqrt(u * u + v * v)
    if e2 >= 1.0:
        in_lo, in_hi = l2, u + v
    else:
        in_lo, in_hi = max(u, v), l2
    if e1 >= 1.0:
        g_lo, g_hi = math.sqrt(in_lo * in_lo + w * w), in_hi + w
    else:
        g_lo, g_hi = max(in_lo, w), math.sqrt(in_hi * in_hi + w * w)
    n = math.sqrt(qx * qx + qy * qy + qz * qz)
    return n * (1.0 - 1.0 / max(g_lo, gf)), n * (1.0 - 1.0 / max(g_hi, gf))


_DECIDED_MARGIN = 1e-9  # relative: far above the rounding of either form of d


@kernel
def decided(d_lo: float, d_hi: float, limit: float) -> float:
    """+limit if ``d >= limit`` surely, -limit if ``d <= -limit`` surely, else 0 (bounds
    from :func:`radial_bounds`, limit > 0)."""
    if d_lo - _DECIDED_MARGIN * (1.0 + abs(d_lo)) >= limit:
        return limit
    if d_hi + _DECIDED_MARGIN * (1.0 + abs(d_hi)) <= -limit:
        return -limit
    return 0.0


@kernel
def g_floor(e1: float) -> float:
    """``G`` where ``F`` sits on its floor ``min_inside_outside``."""
    return math.exp(0.5 * e1 * _LOG_F_MIN)


@kernel
def _shape_logs(a: FloatArray, e1: float) -> tuple[float, float, float, FloatArray, float]:
    """Per-SQ constants of the kernels: log a (3 floats), 1/a (3,), :func:`g_floor`."""
    return math.log(a[0]), math.log(a[1]), math.log(a[2]), 1.0 / a, g_floor(e1)


@kernel
def settled(
    qx: float,
    qy: float,
    qz: float,
    a: FloatArray,
    inv_a: FloatArray,
    e1: float,
    e2: float,
    gf: float,
    limit: float,
) -> float:
    """+limit if the radial distance at q is surely at least ``limit`` (the sample is at
    least that far from the SQ's box, or :func:`radial_bounds` say so), -limit if it is
    surely at most -limit, else 0: the samples whose logarithms can be skipped."""
    if box_gap2(qx, qy, qz, a) >= limit * limit:
        return limit  # d >= the distance to the SQ's box >= limit
    return decided(*radial_bounds(qx, qy, qz, inv_a, e1, e2, gf), limit)


class SampleSet(NamedTuple):
    """The samples one superquadric is fitted to, as the kernels take them: grid-frame points
    (3, n), the observed values (n,), a second per-sample array (n,) whose meaning the
    objective gives (Marching Primitives: the square roots of the weights; the refinement's
    union residual: the other superquadrics' caps) and the truncation T, in the units of the
    points."""

    points: FloatArray
    values: FloatArray
    extra: FloatArray
    trunc: float


class Window(NamedTuple):
    """A box of grid samples: the 1-D coordinates x (nx,), y (ny,), z (nz,) of its axes and the
    observed SDF (nx, ny, nz) there (NaN where carved)."""

    x: FloatArray
    y: FloatArray
    z: FloatArray
    sdf: FloatArray


class Band(NamedTuple):
    """Samples of a :class:`Window` in C order: grid-frame points (3, m), observed SDF (m,) and
    the superquadric's radial distance (m,)."""

    points: FloatArray
    sdf: FloatArray
    dist: FloatArray


@kernel
def shape_of(x8: FloatArray) -> tuple[FloatArray, float, float, FloatArray]:
    """(t (3,), e1, e2, a (3,)) of the boxed unknowns x8 = (e1, e2, ax, ay, az, tx, ty, tz)."""
    return x8[5:8], x8[0], x8[1], x8[2:5]


@kernel
def distances(
    points: FloatArray, rot: FloatArray, t: FloatArray, e1: float, e2: float, a: FloatArray
) -> FloatArray:
    """(n,) untruncated radial distance of (3, n) grid-frame points, negative inside."""
    n_pts = points.shape[1]
    out = np.zeros(n_pts)
    lax, lay, laz = math.log(a[0]), math.log(a[1]), math.log(a[2])
    for i in range(n_pts):
        qx, qy, qz = local_point(points, i, rot, t)
        out[i] = _point(qx, qy, qz, e1, e2, lax, lay, laz).d
    return out


@kernel
def _row_start(rot: FloatArray, px: float, py: float) -> tuple[float, float, float]:
    """``R^T (px, py, 0)``: the canonical-frame part of a grid row's points that does not
    change along z (px, py: the row's x and y less the centre's)."""
    return (
        rot[0, 0] * px + rot[1, 0] * py,
        rot[0, 1] * px + rot[1, 1] * py,
        rot[0, 2] * px + rot[1, 2] * py,
    )


@kernel
def _row_point(
    rot: FloatArray, row: tuple[float, float, float], pz: float
) -> tuple[float, float, float]:
    """Canonical-frame point of the grid row ``row`` (:func:`_row_start`) at ``pz`` (its z
    less the centre's)."""
    return row[0] + rot[2, 0] * pz, row[1] + rot[2, 1] * pz, row[2] + rot[2, 2] * pz


@kernel
def box_distances(
    x: FloatArray, y: FloatArray, z: FloatArray, x8: FloatArray, rot: FloatArray
) -> FloatArray:
    """(len(x) * len(y) * len(z),) radial distance of the SQ (x8, rot) at the grid points of
    the box spanned by the 1-D coordinate arrays x, y, z, in C order (z fastest)."""
    t, e1, e2, a = shape_of(x8)
    nx, ny, nz = x.shape[0], y.shape[0], z.shape[0]
    out = np.zeros(nx * ny * nz)
    lax, lay, laz = math.log(a[0]), math.log(a[1]), math.log(a[2])
    m = 0
    for i in range(nx):
        px = x[i] - t[0]
        for j in range(ny):
            row = _row_start(rot, px, y[j] - t[1])
            for k in range(nz):
                qx, qy, qz = _row_point(rot, row, z[k] - t[2])
                out[m] = _point(qx, qy, qz, e1, e2, lax, lay, laz).d
                m += 1
    return out


_BLOCK = 512  # points per partial sum (fixed: the summation order never depends on threads)


@kernel
def n_blocks_of(n_pts: int) -> int:
    """How many :data:`_BLOCK`-point blocks n_pts points make."""
    return (n_pts + _BLOCK - 1) // _BLOCK


@kernel
def block_buffers(n_pts: int) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Zeroed per-block partial sums for n_pts points: costs (b,), upper-triangle ``J^T J``
    (b, 11, 11) and ``J^T r`` (b, 11), b = :func:`n_blocks_of`."""
    n_blocks = n_blocks_of(n_pts)
    return np.zeros(n_blocks), np.zeros((n_blocks, 11, 11)), np.zeros((n_blocks, 11))


@kernel
def block_range(b: int, n_pts: int) -> tuple[int, int]:
    """The points [b0, b1) of block b."""
    return b * _BLOCK, min((b + 1) * _BLOCK, n_pts)


@kernel
def sum_blocks(
    parts: FloatArray, parts_h: FloatArray, parts_g: FloatArray
) -> tuple[float, FloatArray, FloatArray]:
    """Cost, ``J^T J`` (11, 11) and ``J^T r`` (11,) from the blocks' partial sums
    (:func:`block_buffers`), added in block order whoever filled them."""
    hess = np.zeros((11, 11))
    grad = np.zeros(11)
    total = 0.0
    for b in range(parts.shape[0]):
        total += parts[b]
        add_block(parts_h[b], parts_g[b], hess, grad)
    symmetrize(hess)
    return total, hess, grad


@kernel
def _cost_block(s: SampleSet, x8: FloatArray, rot: FloatArray, b: int) -> float:
    """The sum of :func:`cost` over the points of block b."""
    points, sdf, sqrt_w, trunc = s
    t, e1, e2, a = shape_of(x8)
    lax, lay, laz, inv_a, gf = _shape_logs(a, e1)
    b0, b1 = block_range(b, points.shape[1])
    part = 0.0
    for i in range(b0, b1):
        qx, qy, qz = local_point(points, i, rot, t)
        d = settled(qx, qy, qz, a, inv_a, e1, e2, gf, trunc)  # +-trunc where it surely clips
        if d == 0.0:
            d = _point(qx, qy, qz, e1, e2, lax, lay, laz).d
            d = min(max(d, -trunc), trunc)
        r = (d - sdf[i]) * sqrt_w[i]
        part += r * r
    return part


@parallel_kernel
def _cost_blocks(s: SampleSet, x8: FloatArray, rot: FloatArray, parts: FloatArray) -> None:
    for b in nb.prange(parts.shape[0]):
        parts[b] = _cost_block(s, x8, rot, b)


@kernel
def cost(s: SampleSet, x8: FloatArray, rot: FloatArray, parallel: bool) -> float:
    """Sum of squared weighted residuals ``((clip(d, +-T) - values) extra)^2`` (extra: the
    square roots of the weights) of the SQ (x8, rot). With ``parallel`` its blocks are spread
    over threads; they are summed in block order either way, so the result is the same bit
    for bit (``_threads``)."""
    parts = np.zeros(n_blocks_of(s.points.shape[1]))
    if parallel:
        _cost_blocks(s, x8, rot, parts)
    else:
        for b in range(parts.shape[0]):
            parts[b] = _cost_block(s, x8, rot, b)
    total = 0.0
    for b in range(parts.shape[0]):
        total += parts[b]
    return total


@parallel_kernel
def _normal_blocks(
    s: SampleSet,
    x8: FloatArray,
    rot: FloatArray,
    parts: FloatArray,
    parts_h: FloatArray,
    parts_g: FloatArray,
) -> None:
    for b in nb.prange(parts.shape[0]):
        parts[b] = _normal_block(s, x8, rot, b, parts_h[b], parts_g[b])


@kernel
def normal_equations(
    s: SampleSet, x8: FloatArray, rot: FloatArray, parallel: bool
) -> tuple[float, FloatArray, FloatArray]:
    """Cost, ``J^T J`` (11, 11) and ``J^T r`` (11,) of the weighted truncated residuals of
    the SQ (x8, rot); ``parallel`` as in :func:`cost` (the same bits either way).

    Parameter order: e1, e2, ax, ay, az, w0, w1, w2 (body-frame rotation increment),
    tx, ty, tz. A sample whose distance is truncated has a zero Jacobian row.
    """
    parts, parts_h, parts_g = block_buffers(s.points.shape[1])
    if parallel:
        _normal_blocks(s, x8, rot, parts, parts_h, parts_g)
    else:
        for b in range(parts.shape[0]):
            parts[b] = _normal_block(s, x8, rot, b, parts_h[b], parts_g[b])
    return sum_blocks(parts, parts_h, parts_g)


@kernel
def _normal_block(
    s: SampleSet, x8: FloatArray, rot: FloatArray, b: int, part_h: FloatArray, part_g: FloatArray
) -> float:
    """Add the points of block b to the block's upper-triangle ``J^T J`` part_h (11, 11) and
    ``J^T r`` part_g (11,), which start at zero; returns the block's cost."""
    points, sdf, sqrt_w, trunc = s
    t, e1, e2, a = shape_of(x8)
    lax, lay, laz, inv_a, gf = _shape_logs(a, e1)
    b0, b1 = block_range(b, points.shape[1])
    jr = np.zeros(11)
    part = 0.0
    for i in range(b0, b1):
        qx, qy, qz = local_point(points, i, rot, t)
        sw = sqrt_w[i]
        dc = settled(qx, qy, qz, a, inv_a, e1, e2, gf, trunc)
        if dc != 0.0:  # surely truncated, either side: a zero Jacobian row
            r = (dc - sdf[i]) * sw
            part += r * r
            continue
        d, n, g, lx, ly, lc, la, lb, lf, xa, clamped = _point(qx, qy, qz, e1, e2, lax, lay, laz)
        dc = min(max(d, -trunc), trunc)
        r = (dc - sdf[i]) * sw
        part += r * r
        if abs(d) >= trunc or sw == 0.0:
            continue  # truncated: the residual does not move with the parameters
        if clamped > 0.0:
            bf = 0.0
            cf = 0.0
        else:
            bf = math.exp(lb - lf)
            cf = 1.0 - bf
        ya = 1.0 - xa
        h = n * g
        hb = h * bf
        jr[0] = 0.5 * h * (lf - bf * lb - cf * lc)
        jr[1] = 0.5 * hb * (la - xa * lx - ya * ly)
        jr[2] = -hb * xa / a[0]
        jr[3] = -hb * ya / a[1]
        jr[4] = -h * cf / a[2]
        radial = (1.0 - g) / max(n, _TINY)
        dq0 = radial * qx
        dq1 = radial * qy
        dq2 = radial * qz
        if abs(qx) > _TINY:
            dq0 += hb * xa / qx
        if abs(qy) > _TINY:
            dq1 += hb * ya / qy
        if abs(qz) > _TINY:
            dq2 += h * cf / qz
        pose_jacobian(dq0, dq1, dq2, qx, qy, qz, rot, jr)
        add_row(jr, r, sw, part_h, part_g)
    return part


@kernel
def pose_jacobian(
    dq0: float,
    dq1: float,
    dq2: float,
    qx: float,
    qy: float,
    qz: float,
    rot: FloatArray,
    jr: FloatArray,
) -> None:
    """jr[5:11] from dd/dq (3) at the canonical-frame point q: the body-frame rotation
    increment (``dq/dw = [q]x``) and the centre (``dq/dt = -R^T``)."""
    jr[5] = dq1 * qz - dq2 * qy
    jr[6] = dq2 * qx - dq0 * qz
    jr[7] = dq0 * qy - dq1 * qx
    jr[8] = -(rot[0, 0] * dq0 + rot[0, 1] * dq1 + rot[0, 2] * dq2)
    jr[9] = -(rot[1, 0] * dq0 + rot[1, 1] * dq1 + rot[1, 2] * dq2)
    jr[10] = -(rot[2, 0] * dq0 + rot[2, 1] * dq1 + rot[2, 2] * dq2)


@kernel
def add_row(jr: FloatArray, r: float, sw: float, part_h: FloatArray, part_g: FloatArray) -> None:
    """Add one weighted Jacobian row (unweighted jr (11,), weighted residual r) to the upper
    triangle of the block's ``J^T J`` and to its ``J^T r``."""
    for u in range(11):
        ju = jr[u] * sw
        part_g[u] += ju * r
        for v in range(u, 11):
            part_h[u, v] += ju * jr[v] * sw


@kernel
def add_block(part_h: FloatArray, part_g: FloatArray, hess: FloatArray, grad: FloatArray) -> None:
    """Add a block's partial sums to the totals (upper triangle), in a fixed order."""
    for u in range(11):
        grad[u] += part_g[u]
        for v in range(u, 11):
            hess[u, v] += part_h[u, v]


@kernel
def symmetrize(hess: FloatArray) -> None:
    """Copy the upper triangle of (11, 11) to the lower."""
    for u in range(11):
        for v in range(u):
            hess[u, v] = hess[v, u]


@kernel
def active_band(w: Window, x8: FloatArray, rot: FloatArray, band: float, parallel: bool) -> Band:
    """The samples of the window w whose SDF is not NaN and whose radial distance to the SQ
    (x8, rot) is within ``band``, in C order. With ``parallel`` its x slabs are spread over
    threads; each slab fills its own part of the buffers and the parts are joined in slab
    order, so the samples and their order are the same either way.

    Carved (NaN) voxels are skipped before the distance is evaluated, and so are voxels
    at least ``band`` from the SQ's box ``|q| <= a``: the radial distance is ``|q - s|`` for
    the surface point ``s`` on the ray through ``q``, which lies in the box, so it is never
    below the distance to the box (about a third of the window on the chairs)."""
    nx, ny, nz = w.x.shape[0], w.y.shape[0], w.z.shape[0]
    cap = nx * ny * nz
    out = Band(np.zeros((3, cap)), np.zeros(cap), np.zeros(cap))
    counts = np.zeros(nx, dtype=np.int64)
    if parallel:
        _band_slabs(w, x8, rot, band, out, counts)
    else:
        for i in range(nx):
            counts[i] = _band_slab(w, i, x8, rot, band, out, i * ny * nz) - i * ny * nz
    pts, obs, dist = out
    m = 0
    for i in range(nx):  # compact in place, slab by slab (each moves down, never up)
        src = i * ny * nz
        for c in range(counts[i]):
            pts[0, m] = pts[0, src + c]
            pts[1, m] = pts[1, src + c]
            pts[2, m] = pts[2, src + c]
            obs[m] = obs[src + c]
            dist[m] = dist[src + c]
            m += 1
    return Band(np.ascontiguousarray(pts[:, :m]), obs[:m].copy(), dist[:m].copy())


@parallel_kernel
def _band_slabs(
    w: Window, x8: FloatArray, rot: FloatArray, band: float, out: Band, counts: NDArray[np.int64]
) -> None:
    per_slab = w.y.shape[0] * w.z.shape[0]
    for i in nb.prange(w.x.shape[0]):
        counts[i] = _band_slab(w, i, x8, rot, band, out, i * per_slab) - i * per_slab


@kernel
def _band_slab(
    w: Window, i: int, x8: FloatArray, rot: FloatArray, band: float, out: Band, m: int
) -> int:
    """The band samples of the slab x[i], written into out from index m on; returns the next
    index."""
    x, y, z, sdf_box = w
    pts, obs, dist = out
    t, e1, e2, a = shape_of(x8)
    lax, lay, laz, inv_a, gf = _shape_logs(a, e1)
    px = x[i] - t[0]
    for j in range(y.shape[0]):
        row = _row_start(rot, px, y[j] - t[1])
        for k in range(z.shape[0]):
            v = sdf_box[i, j, k]
            if math.isnan(v):
                continue
            qx, qy, qz = _row_point(rot, row, z[k] - t[2])
            if settled(qx, qy, qz, a, inv_a, e1, e2, gf, band) != 0.0:
                continue  # surely |d| >= band: skip the logarithms
            d = _point(qx, qy, qz, e1, e2, lax, lay, laz).d
            if abs(d) < band:
                pts[0, m] = x[i]
                pts[1, m] = y[j]
                pts[2, m] = z[k]
                obs[m] = v
                dist[m] = d
                m += 1
    return m


# Indices of the boxed unknowns (e1, e2, ax, ay, az, tx, ty, tz) among the 11 parameters.
BOXED = np.array([0, 1, 2, 3, 4, 8, 9, 10])


@kernel
def _cholesky_solve(a: FloatArray, b: FloatArray, free: NDArray[np.bool_], out: FloatArray) -> bool:
    """Solve a[free, free] x = b[free] (SPD) into out[free] (other entries 0); False if a
    pivot is not positive."""
    idx = np.flatnonzero(free)
    m = idx.shape[0]
    low = np.zeros((m, m))
    for i in range(m):
        for j in range(i + 1):
            acc = a[idx[i], idx[j]]
            for k in range(j):
                acc -= low[i, k] * low[j, k]
            if i == j:
                if not acc > 0.0:
                    return False
                low[i, i] = math.sqrt(acc)
            else:
                low[i, j] = acc / low[j, j]
    y = np.zeros(m)
    for i in range(m):
        acc = b[idx[i]]
        for k in range(i):
            acc -= low[i, k] * y[k]
        y[i] = acc / low[i, i]
    out[:] = 0.0
    for i in range(m - 1, -1, -1):
        acc = y[i]
        for k in range(i + 1, m):
            acc -= low[k, i] * out[idx[k]]
        out[idx[i]] = acc / low[i, i]
    return True


@kernel
def damped_step(
    hess: FloatArray, grad: FloatArray, lam: float, x8: FloatArray, lb: FloatArray, ub: FloatArray
) -> FloatArray:
    """Levenberg-Marquardt step (11,) of ``(H + lam diag(H)) s = -g``, with the boxed
    unknowns that sit on a bound and would leave it held fixed (one active-set pass)."""
    diag = np.zeros(11)
    dmax = 1.0
    for i in range(11):
        dmax = max(dmax, hess[i, i])
    for i in range(11):
        diag[i] = max(hess[i, i], 1e-12 * dmax)
    a = hess.copy()
    for i in range(11):
        a[i, i] += lam * diag[i]
    neg = -grad
    free = np.ones(11, dtype=np.bool_)
    step = np.zeros(11)
    for _ in range(2):
        if not _cholesky_solve(a, neg, free, step):
            for i in range(11):
                step[i] = neg[i] / diag[i] / (1.0 + lam) if free[i] else 0.0
        blocked = False
        for k in range(8):
            p = BOXED[k]
            on_lb = x8[k] <= lb[k] + 1e-12 * (1.0 + abs(lb[k]))
            on_ub = x8[k] >= ub[k] - 1e-12 * (1.0 + abs(ub[k]))
            if free[p] and ((on_lb and step[p] < 0.0) or (on_ub and step[p] > 0.0)):
                free[p] = False
                blocked = True
        if not blocked:
            break
    if not np.all(free):
        for i in range(11):
            if not free[i]:
                step[i] = 0.0
    return step


@kernel
def apply_step(
    x8: FloatArray, rot: FloatArray, step: FloatArray, lb: FloatArray, ub: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """A step (11,) applied: the boxed unknowns x8 (8,) moved and clipped to [lb, ub], and the
    rotation (3, 3) times ``exp([w]x)`` (Rodrigues) of the body-frame rotation vector
    w = step[5:8] [rad]."""
    out = np.zeros(8)
    for k in range(8):
        out[k] = min(max(x8[k] + step[BOXED[k]], lb[k]), ub[k])
    w0, w1, w2 = step[5], step[6], step[7]
    theta = math.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
    if theta < 1e-12:
        c1, c2 = 1.0, 0.0
    else:
        c1, c2 = math.sin(theta) / theta, (1.0 - math.cos(theta)) / (theta * theta)
    skew = np.array([[0.0, -w2, w1], [w2, 0.0, -w0], [-w1, w0, 0.0]])
    # The products go through BLAS (np.dot), as numpy's ``@`` does, so the result is the
    # one the earlier numpy form gave, bit for bit.
    exp_w = (np.eye(3) + c1 * skew) + c2 * np.dot(skew, skew)
    return out, np.dot(rot, exp_w)

"""A near-Euclidean superquadric distance and the union residual's normal equations (numba).

Private to :mod:`sqgrasp.core.sq_refinement`. Lengths are in voxels of the SDF grid.

Distance. With the inside-outside function ``F`` and ``G = F^(e1/2)`` (homogeneous of degree
one, like a norm), the first-order distance to the level set ``G = 1`` is

    d = (G - 1) / |grad G| = (1 - 1/G) / |grad log G|

(Taubin's approximation applied to ``G``). It is exact for a sphere and on the faces of a box,
unlike Marching Primitives' radial distance, which along a long face grows with the angle
between the face and the ray through the centre (a 28 x 4 voxel plank reads up to 7x the
true distance near its ends). ``G`` is only held through logarithms:

    lx = (2/e2) log(|qx|/ax),  ly likewise,  lz = (2/e1) log(|qz|/az)
    log S = lse(lx, ly),  l1 = (e2/e1) log S,  log F = lse(l1, lz),  log G = e1/2 log F

with ``lse`` = log-sum-exp and the soft-max weights ``wx = exp(lx - log S)``,
``w1 = exp(l1 - log F)`` (``wy = 1 - wx``, ``wz = 1 - w1``), which give

    d log G / dq = (w1 wx / qx, w1 wy / qy, wz / qz).

Every derivative of ``d`` follows by the chain rule from the derivatives of the three leaf
logarithms (``_partial``); the rotation and centre enter as in ``_mp_kernel`` (body-frame
increment ``R <- R exp([w]x)``, parameter order e1, e2, ax, ay, az, w0, w1, w2, tx, ty, tz).

Box bound. Taubin's distance misjudges points near a sharp SQ's edges: just outside a thin
box-like plank, past both its bottom face and a side face, the soft-max picks the face with
the larger *ratio* ``|q|/a``, not the nearer face, and reads 0.17 voxel where the point is
1.56 voxels away (measured on the shared chair2's seat); inside it can read the depth to the
far face of the long axis. Because the SQ lies inside its box ``|q| <= a``, the signed
distance to that box is a lower bound of the true signed distance everywhere (outside the box
the distance to the SQ is at least the distance to the box; inside the SQ the depth is at
most the depth in the box). The distance used is therefore ``max(d_taubin, d_box)``: exact on
box-like SQs near their edges, unchanged on round ones (where the box bound is slack), and
the gradient is that of whichever term is larger.

Residual. Superquadric ``i`` of a set is refitted with the others held: at a sample with
observed truncated SDF ``y`` the union's distance is ``min(clip(d_i, +-T), cap)``, ``cap``
being the other superquadrics' clipped minimum, so the residual is
``min(clip(d_i, +-T), cap) - y``; its Jacobian is that of ``d_i`` where ``|d_i| < T`` and
``d_i < cap``, else zero.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from ._jit import kernel
from ._mp_kernel import (
    SampleSet,
    add_row,
    block_buffers,
    block_range,
    box_gap2,
    local_point,
    n_blocks_of,
    pose_jacobian,
    shape_of,
    sum_blocks,
)

FloatArray = NDArray[np.float64]

# Smallest |q| component [voxels] that enters a logarithm; a coordinate this close to an SQ
# symmetry plane contributes no gradient (the symmetric choice at a crease).
_TINY = 1e-9


@kernel
def _lse(a: float, b: float) -> float:
    m = max(a, b)
    return m + math.log(math.exp(a - m) + math.exp(b - m))


class TaubinTerms(NamedTuple):
    """The shared terms of the near-Euclidean distance at one canonical-frame point q
    (:func:`_terms`; log G = (e1/2) log F, F = S^(e2/e1) + (|qz|/az)^(2/e1), S the x-y sum)."""

    d: float  # distance (1 - 1/G) / |grad log G|
    lx: float  # (2/e2) log(|qx|/ax)
    ly: float  # (2/e2) log(|qy|/ay)
    lz: float  # (2/e1) log(|qz|/az)
    ls: float  # log S
    l1: float  # (e2/e1) log S
    lf: float  # log F
    wx: float  # weight of x in S
    wy: float  # weight of y in S
    w1: float  # weight of the x-y term in F
    w2: float  # weight of the z term in F
    inv_g: float  # 1/G
    gx: float  # x component of grad log G (0 on the axis)
    gy: float  # y component
    gz: float  # z component
    gn: float  # |grad log G| (floored)
    sx: float  # qx, floored away from 0 with its sign
    sy: float  # qy, likewise
    sz: float  # qz, likewise


@kernel
def _terms(
    qx: float, qy: float, qz: float, e1: float, e2: float, lax: float, lay: float, laz: float
) -> TaubinTerms:
    """The :class:`TaubinTerms` at the canonical-frame point q (``lax`` etc.: log semi-axes)."""
    ux, uy, uz = max(abs(qx), _TINY), max(abs(qy), _TINY), max(abs(qz), _TINY)
    sx = ux if qx >= 0.0 else -ux
    sy = uy if qy >= 0.0 else -uy
    sz = uz if qz >= 0.0 else -uz
    k2 = 2.0 / e2
    lx = k2 * (math.log(ux) - lax)
    ly = k2 * (math.log(uy) - lay)
    lz = (2.0 / e1) * (math.log(uz) - laz)
    ls = _lse(lx, ly)
    wx = math.exp(lx - ls)
    wy = math.exp(ly - ls)
    l1 = (e2 / e1) * ls
    lf = _lse(l1, lz)
    w1 = math.exp(l1 - lf)
    w2 = math.exp(lz - lf)
    inv_g = math.exp(-0.5 * e1 * lf)
    gx = w1 * wx / sx if ux > _TINY else 0.0
    gy = w1 * wy / sy if uy > _TINY else 0.0
    gz = w2 / sz if uz > _TINY else 0.0
    gn = math.sqrt(gx * gx + gy * gy + gz * gz)
    gn = max(gn, 1e-300)
    d = (1.0 - inv_g) / gn
    return TaubinTerms(d, lx, ly, lz, ls, l1, lf, wx, wy, w1, w2, inv_g, gx, gy, gz, gn, sx, sy, sz)


@kernel
def _box_distance(qx: float, qy: float, qz: float, a: FloatArray) -> float:
    """Signed distance [voxels] from a canonical-frame point to the box |q| <= a (negative inside)."""
    ox, oy, oz = abs(qx) - a[0], abs(qy) - a[1], abs(qz) - a[2]
    if ox > 0.0 or oy > 0.0 or oz > 0.0:
        return math.sqrt(box_gap2(qx, qy, qz, a))
    inside: float = max(ox, max(oy, oz))
    return inside


@kernel
def _fill_box_gradient(qx: float, qy: float, qz: float, a: FloatArray, out: FloatArray) -> None:
    """out (8,) = d(box distance)/d(e1, e2, ax, ay, az, qx, qy, qz) (zero for the exponents)."""
    q = (qx, qy, qz)
    o = (abs(qx) - a[0], abs(qy) - a[1], abs(qz) - a[2])
    out[:] = 0.0
    if o[0] > 0.0 or o[1] > 0.0 or o[2] > 0.0:
        n = math.sqrt(max(o[0], 0.0) ** 2 + max(o[1], 0.0) ** 2 + max(o[2], 0.0) ** 2)
        for k in range(3):
            if o[k] > 0.0:
                out[2 + k] = -o[k] / n
                out[5 + k] = (o[k] / n) if q[k] >= 0.0 else -(o[k] / n)
        return
    k = 0
    if o[1] > o[k]:
        k = 1
    if o[2] > o[k]:
        k = 2
    out[2 + k] = -1.0
    out[5 + k] = 1.0 if q[k] >= 0.0 else -1.0


@kernel
def _distance(
    qx: float,
    qy: float,
    qz: float,
    e1: float,
    e2: float,
    lax: float,
    lay: float,
    laz: float,
    a: FloatArray,
) -> tuple[float, bool, TaubinTerms]:
    """(d, whether the box bound is the larger term, Taubin's shared terms) at one point."""
    terms = _terms(qx, qy, qz, e1, e2, lax, lay, laz)
    d_box = _box_distance(qx, qy, qz, a)
    if d_box > terms.d:
        return d_box, True, terms
    return terms.d, False, terms


@kernel
def _partial(
    dlx: float,
    dly: float,
    dlz: float,
    dr21: float,
    de1: float,
    dqx: float,
    dqy: float,
    dqz: float,
    e1: float,
    e2: float,
    t: TaubinTerms,
) -> float:
    """d(d) for given derivatives of lx, ly, lz, e2/e1, e1 and q (one direction)."""
    d, lx, ly, lz, ls, l1, lf, wx, wy, w1, w2, inv_g, gx, gy, gz, gn, sx, sy, sz = t
    dls = wx * dlx + wy * dly
    dl1 = (e2 / e1) * dls + ls * dr21
    dlf = w1 * dl1 + w2 * dlz
    dlg = 0.5 * e1 * dlf + 0.5 * lf * de1
    dwx = wx * wy * (dlx - dly)
    dw1 = w1 * w2 * (dl1 - dlz)
    dgx = ((dw1 * wx + w1 * dwx) - gx * dqx) / sx if gx != 0.0 else 0.0
    dgy = ((dw1 * wy - w1 * dwx) - gy * dqy) / sy if gy != 0.0 else 0.0
    dgz = (-dw1 - gz * dqz) / sz if gz != 0.0 else 0.0
    dgn = (gx * dgx + gy * dgy + gz * dgz) / gn
    return (inv_g * dlg - d * dgn) / gn


@kernel
def distances(
    points: FloatArray, rot: FloatArray, t: FloatArray, e1: float, e2: float, a: FloatArray
) -> FloatArray:
    """(n,) near-Euclidean signed distance [voxels] of (3, n) points, negative inside.

    Unclipped, without shortcuts: the form the tests check the distance and
    :func:`clipped_distances` against (the refinement itself calls the latter)."""
    out = np.zeros(points.shape[1])
    lax, lay, laz = math.log(a[0]), math.log(a[1]), math.log(a[2])
    for i in range(points.shape[1]):
        qx, qy, qz = local_point(points, i, rot, t)
        out[i] = _distance(qx, qy, qz, e1, e2, lax, lay, laz, a)[0]
    return out


@kernel
def clipped_distances(
    points: FloatArray, x8: FloatArray, rot: FloatArray, trunc: float
) -> FloatArray:
    """(n,) the distance of :func:`distances` of the SQ (x8, rot) clipped to [-trunc, trunc].

    Points at least ``trunc`` from the SQ's box read ``trunc`` without evaluating the
    distance: it is never below the box's (``_distance``), so it would clip to that anyway.
    """
    t, e1, e2, a = shape_of(x8)
    out = np.zeros(points.shape[1])
    lax, lay, laz = math.log(a[0]), math.log(a[1]), math.log(a[2])
    trunc2 = trunc * trunc
    for i in range(points.shape[1]):
        qx, qy, qz = local_point(points, i, rot, t)
        if box_gap2(qx, qy, qz, a) >= trunc2:
            out[i] = trunc
            continue
        d = _distance(qx, qy, qz, e1, e2, lax, lay, laz, a)[0]
        out[i] = min(max(d, -trunc), trunc)
    return out


@kernel
def gradient(q: FloatArray, e1: float, e2: float, a: FloatArray) -> FloatArray:
    """(8,) dd/d(e1, e2, ax, ay, az, qx, qy, qz) of the distance at one canonical-frame point q (3,)."""
    out = np.zeros(8)
    _d, on_box, t = _distance(
        q[0], q[1], q[2], e1, e2, math.log(a[0]), math.log(a[1]), math.log(a[2]), a
    )
    if on_box:
        _fill_box_gradient(q[0], q[1], q[2], a, out)
    else:
        _fill_gradient(t, e1, e2, a, out)
    return out


@kernel
def _fill_gradient(t: TaubinTerms, e1: float, e2: float, a: FloatArray, out: FloatArray) -> None:
    """out (8,) = dd/d(e1, e2, ax, ay, az, qx, qy, qz) from the point's shared terms t."""
    lx, ly, lz = t.lx, t.ly, t.lz
    sx, sy, sz = t.sx, t.sy, t.sz
    k2, k1 = 2.0 / e2, 2.0 / e1
    out[0] = _partial(0.0, 0.0, -lz / e1, -e2 / (e1 * e1), 1.0, 0.0, 0.0, 0.0, e1, e2, t)
    out[1] = _partial(-lx / e2, -ly / e2, 0.0, 1.0 / e1, 0.0, 0.0, 0.0, 0.0, e1, e2, t)
    out[2] = _partial(-k2 / a[0], 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, e1, e2, t)
    out[3] = _partial(0.0, -k2 / a[1], 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, e1, e2, t)
    out[4] = _partial(0.0, 0.0, -k1 / a[2], 0.0, 0.0, 0.0, 0.0, 0.0, e1, e2, t)
    out[5] = _partial(k2 / sx, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, e1, e2, t) if t.gx != 0.0 else 0.0
    out[6] = _partial(0.0, k2 / sy, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, e1, e2, t) if t.gy != 0.0 else 0.0
    out[7] = _partial(0.0, 0.0, k1 / sz, 0.0, 0.0, 0.0, 0.0, 1.0, e1, e2, t) if t.gz != 0.0 else 0.0


@kernel
def _union_fixed(qx: float, qy: float, qz: float, a: FloatArray, trunc: float, cap: float) -> bool:
    """Whether the union residual at the canonical-frame point q is surely fixed: d is at least
    the box's distance, so where that (or, cheaper, the squared box gap against T^2) reaches
    min(T, cap) the residual is min(T, cap) - y whatever d is, with a zero Jacobian row."""
    return box_gap2(qx, qy, qz, a) >= trunc * trunc or _box_distance(qx, qy, qz, a) >= min(
        trunc, cap
    )


@kernel
def _union_block(
    s: SampleSet, x8: FloatArray, rot: FloatArray, b: int, part_h: FloatArray, part_g: FloatArray
) -> float:
    """Add the points of block b to its upper-triangle ``J^T J`` part_h (11, 11) and ``J^T r``
    part_g (11,) (both zero to start) of the union residual; returns the block's cost."""
    points, y, cap, trunc = s
    t, e1, e2, a = shape_of(x8)
    lax, lay, laz = math.log(a[0]), math.log(a[1]), math.log(a[2])
    g8 = np.zeros(8)
    jr = np.zeros(11)
    b0, b1 = block_range(b, points.shape[1])
    part = 0.0
    for i in range(b0, b1):
        qx, qy, qz = local_point(points, i, rot, t)
        if _union_fixed(qx, qy, qz, a, trunc, cap[i]):
            r = min(trunc, cap[i]) - y[i]
            part += r * r
            continue
        d, on_box, terms = _distance(qx, qy, qz, e1, e2, lax, lay, laz, a)
        r = min(min(max(d, -trunc), trunc), cap[i]) - y[i]
        part += r * r
        if abs(d) >= trunc or d >= cap[i] or part_h.shape[0] == 0:
            continue  # the residual does not move with this SQ here (or only the cost is asked)
        if on_box:
            _fill_box_gradient(qx, qy, qz, a, g8)
        else:
            _fill_gradient(terms, e1, e2, a, g8)
        for u in range(5):
            jr[u] = g8[u]
        pose_jacobian(g8[5], g8[6], g8[7], qx, qy, qz, rot, jr)
        add_row(jr, r, 1.0, part_h, part_g)
    return part


@kernel
def union_cost(s: SampleSet, x8: FloatArray, rot: FloatArray) -> float:
    """Sum over the samples of ``(min(clip(d, +-T), cap) - y)^2`` (values y, extra cap) for
    the SQ (x8, rot)."""
    no_h, no_g = np.zeros((0, 11)), np.zeros(0)
    total = 0.0
    for b in range(n_blocks_of(s.points.shape[1])):
        total += _union_block(s, x8, rot, b, no_h, no_g)
    return total


@kernel
def union_normal_equations(
    s: SampleSet, x8: FloatArray, rot: FloatArray
) -> tuple[float, FloatArray, FloatArray]:
    """Cost, ``J^T J`` (11, 11) and ``J^T r`` (11,) of the union residual (module docstring)
    of the SQ (x8, rot)."""
    parts, parts_h, parts_g = block_buffers(s.points.shape[1])
    for b in range(parts.shape[0]):
        parts[b] = _union_block(s, x8, rot, b, parts_h[b], parts_g[b])
    return sum_blocks(parts, parts_h, parts_g)


@kernel
def lower_cap(
    points: FloatArray,
    lo: FloatArray,
    hi: FloatArray,
    x8: FloatArray,
    rot: FloatArray,
    trunc: float,
    cap: FloatArray,
) -> None:
    """``cap = min(cap, d)`` in place at the (3, n) points inside the box [lo, hi] (3,) [voxels],
    with d the distance of the SQ (x8, rot); outside the box (its band) d is not evaluated, nor where the
    SQ's box is at least ``trunc`` away (there d >= trunc >= cap: caps start at trunc) or
    at least the current cap away (d is never below the box's distance)."""
    t, e1, e2, a = shape_of(x8)
    lax, lay, laz = math.log(a[0]), math.log(a[1]), math.log(a[2])
    trunc2 = trunc * trunc
    for i in range(points.shape[1]):
        if (
            points[0, i] < lo[0]
            or points[0, i] > hi[0]
            or points[1, i] < lo[1]
            or points[1, i] > hi[1]
            or points[2, i] < lo[2]
            or points[2, i] > hi[2]
        ):
            continue
        qx, qy, qz = local_point(points, i, rot, t)
        if box_gap2(qx, qy, qz, a) >= trunc2 or _box_distance(qx, qy, qz, a) >= cap[i]:
            continue  # d >= the box's distance >= cap: no change
        d = _distance(qx, qy, qz, e1, e2, lax, lay, laz, a)[0]
        if d < cap[i]:
            cap[i] = d

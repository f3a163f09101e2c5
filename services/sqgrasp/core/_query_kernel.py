"""The nearest-grasp query's two loops, compiled (numba).

Private to :mod:`sqgrasp.core.sq_distance` and :mod:`sqgrasp.core.grasp_query`. A query is a
few dozen tiny array operations; as numpy calls their cost is mostly call overhead
(``bench/bench_query.py`` and the README's performance table), compiled one pass each.

``surface_order`` orders SQs nearest surface first, exactly as the brute force over all
samples would (``SuperquadricDistance.distance`` then ``lexsort((index, d))``), without
measuring most SQs: the SQs containing the point come first, deepest first; then the others
best-first by bounding spheres (an SQ's samples lie within ``bound`` of its centre, so
``|p - centre| - bound`` bounds its sample distance from below, and it is measured only once
that bound is the smallest left). It stops once the SQs given hold ``need`` of ``weight``.

``rank_rows`` scores the grasps of the chosen SQs (translation + ``w`` x the rotation angle,
the minimum over the grasp and its 180-degree roll twin) and returns the ``k`` best, ties by
row.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from ._jit import kernel

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


@kernel
def _pnorm2(u: float, v: float, p: float) -> float:
    """(u^p + v^p)^(1/p) for u, v >= 0 without overflow (``sq_distance._pnorm2``)."""
    hi = max(u, v)
    lo = min(u, v)
    safe = hi if hi > 0.0 else 1.0
    norm: float = hi * (1.0 + (lo / safe) ** p) ** (1.0 / p)
    return norm


@kernel
def _inside(
    i: int,
    px: float,
    py: float,
    pz: float,
    rotation: FloatArray,
    origin: FloatArray,
    inv_scale: FloatArray,
    p_inner: FloatArray,
    p_outer: FloatArray,
    bound_sq: FloatArray,
) -> bool:
    """Is the point strictly inside SQ i (``SuperquadricDistance.inside``)?"""
    dx, dy, dz = px - origin[i, 0], py - origin[i, 1], pz - origin[i, 2]
    if dx * dx + dy * dy + dz * dz >= bound_sq[i]:
        return False
    r = rotation[i]
    lx = abs(r[0, 0] * dx + r[1, 0] * dy + r[2, 0] * dz) * inv_scale[i, 0]
    ly = abs(r[0, 1] * dx + r[1, 1] * dy + r[2, 1] * dz) * inv_scale[i, 1]
    lz = abs(r[0, 2] * dx + r[1, 2] * dy + r[2, 2] * dz) * inv_scale[i, 2]
    return _pnorm2(_pnorm2(lx, ly, p_inner[i]), lz, p_outer[i]) < 1.0


@kernel
def _sample_distance(
    i: int, px: float, py: float, pz: float, samples: FloatArray, start: IntArray
) -> float:
    """Distance [m] from the point to the nearest sample of SQ i."""
    best = math.inf
    for j in range(start[i], start[i + 1]):
        dx, dy, dz = samples[j, 0] - px, samples[j, 1] - py, samples[j, 2] - pz
        d2 = dx * dx + dy * dy + dz * dz
        if d2 < best:
            best = d2
    return math.sqrt(best)


@kernel
def surface_order(
    point: FloatArray,
    rotation: FloatArray,
    origin: FloatArray,
    inv_scale: FloatArray,
    p_inner: FloatArray,
    p_outer: FloatArray,
    bound_sq: FloatArray,
    bound: FloatArray,
    samples: FloatArray,
    start: IntArray,
    candidates: NDArray[np.bool_],
    weight: IntArray,
    need: int,
) -> tuple[IntArray, FloatArray]:
    """SQ indices (m,) nearest surface first and their signed sample distances (m,) [m].

    Only ``candidates`` are visited; stops once the yielded SQs' ``weight`` sums to ``need``
    (``need`` larger than the total: every candidate).
    """
    n = origin.shape[0]
    px, py, pz = point[0], point[1], point[2]
    order = np.zeros(n, dtype=np.int64)
    dist = np.zeros(n)
    m = 0
    total = 0
    # Inside first, deepest first (ties by index).
    depth = np.full(n, math.inf)
    inside_ids = np.zeros(n, dtype=np.int64)
    n_in = 0
    for i in range(n):
        if candidates[i] and _inside(
            i, px, py, pz, rotation, origin, inv_scale, p_inner, p_outer, bound_sq
        ):
            depth[i] = -_sample_distance(i, px, py, pz, samples, start)
            inside_ids[n_in] = i
            n_in += 1
    done = np.zeros(n, dtype=np.bool_)
    for _ in range(n_in):
        best = -1
        for a in range(n_in):
            i = inside_ids[a]
            if not done[i] and (best < 0 or depth[i] < depth[best]):
                best = i
        done[best] = True
        order[m], dist[m] = best, depth[best]
        m += 1
        total += weight[best]
        if total >= need:
            return order[:m], dist[:m]
    # The others best-first by the lower bound of their sample distance.
    lower = np.zeros(n)
    exact = np.full(n, math.inf)
    measured = np.zeros(n, dtype=np.bool_)
    for i in range(n):
        if not candidates[i]:
            done[i] = True
        dx, dy, dz = px - origin[i, 0], py - origin[i, 1], pz - origin[i, 2]
        lower[i] = max(math.sqrt(dx * dx + dy * dy + dz * dz) - bound[i], 0.0)
    while True:
        # The nearest measured SQ (ties by index) and the smallest bound not yet measured.
        e = -1
        u = -1
        for i in range(n):
            if done[i]:
                continue
            if measured[i]:
                if e < 0 or exact[i] < exact[e]:
                    e = i
            elif u < 0 or lower[i] < lower[u]:
                u = i
        if e < 0 and u < 0:
            break
        # An unmeasured SQ could still be nearer (or as near with a smaller index).
        if u >= 0 and (e < 0 or lower[u] <= exact[e]):
            exact[u] = _sample_distance(u, px, py, pz, samples, start)
            measured[u] = True
            continue
        done[e] = True
        order[m], dist[m] = e, exact[e]
        m += 1
        total += weight[e]
        if total >= need:
            break
    return order[:m], dist[:m]


@kernel
def rank_rows(
    sq_ids: IntArray,
    start: IntArray,
    positions: FloatArray,
    rot_flat: FloatArray,
    twin_flat: FloatArray,
    point: FloatArray,
    rot: FloatArray,
    w: float,
    k: int,
) -> tuple[IntArray, FloatArray, FloatArray, FloatArray]:
    """The k best grasp rows of the SQs ``sq_ids`` (rows ``start[i]:start[i+1]`` of SQ i) for a
    gripper at ``point`` (3,) with rotation ``rot`` (9,) row-major: rows, translation [m],
    rotation [rad] and score, best first (ties by row)."""
    ids = np.sort(sq_ids)  # rows ascending, so a stable sort by score breaks ties by row
    count = 0
    for i in ids:
        count += start[i + 1] - start[i]
    rows = np.zeros(count, dtype=np.int64)
    trans = np.zeros(count)
    angle = np.zeros(count)
    score = np.zeros(count)
    c = 0
    for i in ids:
        for row in range(start[i], start[i + 1]):
            dx = positions[row, 0] - point[0]
            dy = positions[row, 1] - point[1]
            dz = positions[row, 2] - point[2]
            t = math.sqrt(dx * dx + dy * dy + dz * dz)
            c1 = 0.0
            c2 = 0.0
            for v in range(9):
                c1 += rot_flat[row, v] * rot[v]
                c2 += twin_flat[row, v] * rot[v]
            a = math.acos(min(max((max(c1, c2) - 1.0) * 0.5, -1.0), 1.0))
            rows[c], trans[c], angle[c], score[c] = row, t, a, t + w * a
            c += 1
    best = np.argsort(score, kind="mergesort")[:k]
    return rows[best], trans[best], angle[best], score[best]

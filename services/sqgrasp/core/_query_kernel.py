"""The nearest-grasp query's loops, compiled (numba).

Private to :mod:`sqgrasp.core.sq_distance` and :mod:`sqgrasp.core.grasp_query`. A query is a
few dozen tiny array operations; as numpy calls they cost 0.3 ms at the median on a 2-core
AMD EPYC (mostly call overhead), compiled one pass each.

``surface_order`` (``SuperquadricDistance.order``) orders SQs nearest surface first, exactly
as the brute force over all samples would (``SuperquadricDistance.distance`` then
``lexsort((index, d))``), without measuring most SQs: the SQs containing the point come
first, deepest first; then the others best-first by bounding spheres (an SQ's samples lie
within ``bound`` of its centre, so ``|p - centre| - bound`` bounds its sample distance from
below, and it is measured only once that bound is the smallest left). It stops once the SQs
given hold ``need`` of ``weight``.

``rank_nearest`` (the query) returns the ``k`` valid grasps of least score over every SQ
(translation + ``w`` x an angle, the minimum over the grasp and its 180-degree roll twin),
ties by row, scoring the SQs in the order of the distance to a box around their grasps and
stopping once no box left can hold a better grasp.
"""

from __future__ import annotations

import math
from typing import NamedTuple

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


class SQArrays(NamedTuple):
    """The superquadrics of a :class:`~sqgrasp.core.sq_distance.SuperquadricDistance`, s of
    them: rotation (s, 3, 3) canonical -> object, origin (s, 3) [m], inv_scale (s, 3) [1/m],
    the p-norm exponents p_inner (s,) of (|x|/ax, |y|/ay) and p_outer (s,) of (r, |z|/az),
    bound_sq (s,) and bound (s,) [m] (each SQ and its samples lie within ``bound`` of its
    centre), and the surface samples (N, 3) [m] of all SQs, SQ i's at rows
    ``start[i]:start[i+1]`` (start (s + 1,))."""

    rotation: FloatArray
    origin: FloatArray
    inv_scale: FloatArray
    p_inner: FloatArray
    p_outer: FloatArray
    bound_sq: FloatArray
    bound: FloatArray
    samples: FloatArray
    start: IntArray


@kernel
def _inside(i: int, px: float, py: float, pz: float, sq: SQArrays) -> bool:
    """Is the point strictly inside SQ i (``SuperquadricDistance.inside``)?"""
    origin, inv_scale = sq.origin, sq.inv_scale
    dx, dy, dz = px - origin[i, 0], py - origin[i, 1], pz - origin[i, 2]
    if dx * dx + dy * dy + dz * dz >= sq.bound_sq[i]:
        return False
    r = sq.rotation[i]
    lx = abs(r[0, 0] * dx + r[1, 0] * dy + r[2, 0] * dz) * inv_scale[i, 0]
    ly = abs(r[0, 1] * dx + r[1, 1] * dy + r[2, 1] * dz) * inv_scale[i, 1]
    lz = abs(r[0, 2] * dx + r[1, 2] * dy + r[2, 2] * dz) * inv_scale[i, 2]
    return _pnorm2(_pnorm2(lx, ly, sq.p_inner[i]), lz, sq.p_outer[i]) < 1.0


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
    point: FloatArray, sq: SQArrays, candidates: NDArray[np.bool_], weight: IntArray, need: int
) -> tuple[IntArray, FloatArray]:
    """SQ indices (m,) nearest surface first and their signed sample distances (m,) [m].

    Only ``candidates`` are visited; stops once the yielded SQs' ``weight`` sums to ``need``
    (``need`` larger than the total: every candidate).
    """
    origin, bound, samples, start = sq.origin, sq.bound, sq.samples, sq.start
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
        if candidates[i] and _inside(i, px, py, pz, sq):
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


#: Ranking modes of :func:`rank_nearest` (``core.ranking.RANKINGS`` names them).
POSE_DISTANCE = 0
ARM_MOTION = 1


@kernel
def _relative(g: FloatArray, row: int, rot: FloatArray) -> tuple[float, float, float, float, float]:
    """trace, R[0, 0], R[1, 1], R[2, 1] - R[1, 2], R[2, 2] of R = R_gripper^T R_grasp (``rot``
    (9,) and grasp ``row`` of ``g``, both row-major: R[i, j] = sum_m rot[m, i] g[m, j])."""
    r00 = g[row, 0] * rot[0] + g[row, 3] * rot[3] + g[row, 6] * rot[6]
    r11 = g[row, 1] * rot[1] + g[row, 4] * rot[4] + g[row, 7] * rot[7]
    r22 = g[row, 2] * rot[2] + g[row, 5] * rot[5] + g[row, 8] * rot[8]
    r21 = g[row, 1] * rot[2] + g[row, 4] * rot[5] + g[row, 7] * rot[8]
    r12 = g[row, 2] * rot[1] + g[row, 5] * rot[4] + g[row, 8] * rot[7]
    return r00 + r11 + r22, r00, r11, r21 - r12, r22


@kernel
def _geodesic(g: FloatArray, row: int, rot: FloatArray) -> float:
    """Geodesic angle [rad] from the gripper rotation ``rot`` to grasp ``row``, the minimum over
    the grasp and its roll twin (R Rx(pi) negates R's columns 1 and 2: trace r00 - r11 - r22)."""
    tr, r00, r11, _, r22 = _relative(g, row, rot)
    return math.acos(min(max((max(tr, r00 - r11 - r22) - 1.0) * 0.5, -1.0), 1.0))


@kernel
def _wrist_turn(g: FloatArray, row: int, rot: FloatArray) -> float:
    """Wrist turn [rad] from the gripper rotation ``rot`` to grasp ``row``: the tilt of the
    approach axis, acos(R[0, 0]), plus the roll about it, phi = 2 atan2(R[2, 1] - R[1, 2],
    1 + trace R) (the swing-twist split about x), folded to min(|phi|, pi - |phi|) by the roll
    twin (which adds pi to phi and keeps the tilt)."""
    tr, r00, _, skew, _ = _relative(g, row, rot)
    tilt = math.acos(min(max(r00, -1.0), 1.0))
    phi = abs(2.0 * math.atan2(skew, 1.0 + tr))
    return tilt + min(phi, math.pi - phi)


@kernel
def _box_distance(point: FloatArray, lo: FloatArray, hi: FloatArray, i: int) -> float:
    """Distance [m] from the point to box i (corners ``lo[i]``, ``hi[i]``), 0 inside."""
    d2 = 0.0
    for a in range(3):
        gap = max(lo[i, a] - point[a], point[a] - hi[i, a], 0.0)
        d2 += gap * gap
    return math.sqrt(d2)


@kernel
def rank_nearest(
    lo: FloatArray,
    hi: FloatArray,
    start: IntArray,
    positions: FloatArray,
    rot_flat: FloatArray,
    point: FloatArray,
    rot: FloatArray,
    w: float,
    k: int,
    mode: int,
) -> tuple[IntArray, FloatArray, FloatArray, FloatArray, FloatArray, IntArray]:
    """The k valid grasps of least score over every SQ, exactly, for a gripper at ``point`` (3,)
    with rotation ``rot`` (9,) row-major.

    Score: translation + ``w`` x (the geodesic angle for ``POSE_DISTANCE``, the wrist turn for
    ``ARM_MOTION``), ties by row. SQ i's grasps (rows ``start[i]:start[i+1]``) lie in the box
    ``lo[i]``-``hi[i]``, whose distance bounds their scores from below: SQs are scored in that
    order until the bound exceeds the k-th best score.

    Returns rows, translation [m], geodesic angle [rad], wrist turn [rad], score (k or fewer,
    best first) and the SQs scored, in the order they were.
    """
    n = lo.shape[0]
    lower = np.zeros(n)
    for i in range(n):
        lower[i] = _box_distance(point, lo, hi, i)
    by_bound = np.argsort(lower, kind="mergesort")
    rows = np.full(k, -1, dtype=np.int64)
    trans = np.zeros(k)
    score = np.full(k, math.inf)
    tried = np.zeros(n, dtype=np.int64)
    filled = 0
    m = 0
    for i in by_bound:
        if start[i + 1] == start[i]:
            continue
        if filled == k and lower[i] > score[k - 1]:
            break
        tried[m] = i
        m += 1
        for row in range(start[i], start[i + 1]):
            dx = positions[row, 0] - point[0]
            dy = positions[row, 1] - point[1]
            dz = positions[row, 2] - point[2]
            t = math.sqrt(dx * dx + dy * dy + dz * dz)
            if filled == k and t > score[k - 1]:
                continue  # the rotation term only adds
            if mode == ARM_MOTION:
                s = t + w * _wrist_turn(rot_flat, row, rot)
            else:
                s = t + w * _geodesic(rot_flat, row, rot)
            # Insert (s, row) into the sorted top k; ties by row.
            j = filled if filled < k else k - 1
            if filled == k and (s > score[j] or (s == score[j] and row > rows[j])):
                continue
            while j > 0 and (score[j - 1] > s or (score[j - 1] == s and rows[j - 1] > row)):
                rows[j], trans[j], score[j] = rows[j - 1], trans[j - 1], score[j - 1]
                j -= 1
            rows[j], trans[j], score[j] = row, t, s
            if filled < k:
                filled += 1
    angle = np.zeros(filled)
    turn = np.zeros(filled)
    for j in range(filled):
        angle[j] = _geodesic(rot_flat, rows[j], rot)
        turn[j] = _wrist_turn(rot_flat, rows[j], rot)
    return rows[:filled], trans[:filled], angle, turn, score[:filled], tried[:m]

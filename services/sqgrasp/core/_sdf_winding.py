"""Fast generalised winding numbers of a triangle soup (numba), for the SDF's hole fallback.

Private helpers of :mod:`sqgrasp.core.sdf`. The generalised winding number (Jacobson et
al. 2013) of a point ``p`` is the signed solid angle the triangles subtend at ``p`` over
``4 pi``: 1 inside a closed, outward-wound surface, 0 outside, and a smooth harmonic
function across a hole or an open boundary (about 1/2 on a missing face), so thresholding
``|w|`` at 1/2 closes holes about where a missing patch would be.

Evaluation is Barnes-Hut as in Barill et al. 2018 ("Fast winding numbers for soups and
clouds"), first order: the triangles are sorted into the leaves of a dense octree over
their bounding cube (leaf = the centroid's cell); every node keeps its area vector ``N =
sum a_t`` (``a_t`` = half the cross product, by the triangle's winding), its area-weighted
centroid ``c`` and the radius ``r`` of a ball about ``c`` holding all its triangles'
corners. A node with ``|p - c| > beta * r`` contributes its dipole ``N . (c - p) / (4 pi
|c - p|^3)``; leaves nearer than that are summed exactly (van Oosterom and Strackee's
solid angle of a triangle). With ``beta = 2`` the far-field error on a 5k-face sphere is
0.001 (median) and 0.032 (max) of a unit winding, well below the margin of the thresholds
(1/2 and 0.6) the SDF uses.

Each point's traversal order is fixed and points are split into fixed chunks, so results
are bit-for-bit the same for any number of threads.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from ._jit import kernel
from ._sdf_triangles import run_chunks

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

# Octree depth: leaves 1/64 of the triangles' bounding cube at most (~1.2 voxels at 100^3).
_MAX_DEPTH = 6
# Far-field acceptance |p - c| > beta * r (Barill et al. use 2).
BETA = 2.0
_TASK_POINTS = 2048
_SIX = ndimage.generate_binary_structure(3, 1)
# Octree leaves of about this many SDF voxels.
LEAF_VOXELS = 1.0
# Leak fallback (:func:`leaked_interior`): candidates see out along at most this many axis
# directions; a probe leaks at this |w| (the shared chairs' exterior reaches 0.17).
MAX_CLEAR_RAYS = 2
LEAK_WINDING = 0.6
_FOUR_PI = 4.0 * math.pi


@dataclass(frozen=True)
class WindingTree:
    """Dense octree of a triangle soup for :func:`winding_numbers`.

    Attributes
    ----------
    tri : (f, 3, 3) float [m], the triangles.
    order : (f,) int, triangle indices sorted by leaf.
    leaf_start : (8**depth + 1,) int, leaf ``l`` holds ``tri[order[leaf_start[l]:leaf_start[l + 1]]]``.
    level_offset : (depth + 2,) int, nodes of level ``d`` are ``level_offset[d] + (i * m + j) * m + k``
        with ``m = 2**d``.
    node : (nodes, 7) float, per node the area vector (3) [m^2], area-weighted centroid (3) [m]
        and radius [m] (0 area and radius for an empty node).
    depth : leaf level.
    """

    tri: FloatArray
    order: IntArray
    leaf_start: IntArray
    level_offset: IntArray
    node: FloatArray
    depth: int


def build_winding_tree(
    tri: FloatArray, lo: FloatArray, extent: float, leaf_size: float
) -> WindingTree:
    """Octree over (f, 3, 3) triangles [m] inside the cube ``lo + [0, extent]^3`` [m], with
    leaves about ``leaf_size`` [m] or larger (depth at most 6)."""
    tri = np.ascontiguousarray(tri, dtype=np.float64)
    lo = np.ascontiguousarray(lo, dtype=np.float64)
    if not (extent > 0 and leaf_size > 0):
        raise ValueError(f"winding tree: extent {extent} and leaf size {leaf_size} must be > 0")
    # A surface fills ~4^depth leaves: no deeper than a few triangles per occupied leaf.
    by_faces = math.ceil(0.5 * math.log2(max(len(tri), 1))) + 1
    depth = int(min(_MAX_DEPTH, by_faces, max(0, math.ceil(math.log2(extent / leaf_size)))))
    m = 2**depth
    # Triangles stay where they are (permuting 70 MB costs more than the indirection).
    order, leaf_start = _sort_by_leaf(tri, lo, extent / m, m)
    level_offset = np.zeros(depth + 2, dtype=np.int64)
    level_offset[1:] = np.cumsum(8 ** np.arange(depth + 1))
    node = np.zeros((int(level_offset[-1]), 7))
    _fill_nodes(tri, order, leaf_start, level_offset, depth, node)
    return WindingTree(tri, order, leaf_start, level_offset, node, depth)


@kernel
def _sort_by_leaf(
    tri: FloatArray, lo: FloatArray, cell: float, m: int
) -> tuple[IntArray, IntArray]:
    """Triangle indices in (leaf of the centroid, index) order and each leaf's start (counting sort)."""
    f = tri.shape[0]
    leaf = np.zeros(f, dtype=np.int64)
    start = np.zeros(m**3 + 1, dtype=np.int64)
    for t in range(f):
        q = 0
        for d in range(3):
            g = int(math.floor(((tri[t, 0, d] + tri[t, 1, d] + tri[t, 2, d]) / 3.0 - lo[d]) / cell))
            q = q * m + min(max(g, 0), m - 1)
        leaf[t] = q
        start[q + 1] += 1
    for q in range(m**3):
        start[q + 1] += start[q]
    fill = start[:-1].copy()
    order = np.zeros(f, dtype=np.int64)
    for t in range(f):
        order[fill[leaf[t]]] = t
        fill[leaf[t]] += 1
    return order, start


@kernel
def _fill_nodes(
    tri: FloatArray,
    order: IntArray,
    leaf_start: IntArray,
    level_offset: IntArray,
    depth: int,
    node: FloatArray,
) -> None:
    """Area vectors, centroids and radii of every node (in place).

    Leaves from their triangles (radius: farthest corner); a parent's radius is the
    enclosing bound ``max(|c_child - c| + r_child)``, conservative for the far-field test.
    """
    m = 1 << depth
    base = level_offset[depth]
    area = np.zeros(node.shape[0])
    for leaf in range(m**3):
        q = base + leaf
        for e in range(leaf_start[leaf], leaf_start[leaf + 1]):
            t = order[e]
            ux, uy, uz = (
                tri[t, 1, 0] - tri[t, 0, 0],
                tri[t, 1, 1] - tri[t, 0, 1],
                tri[t, 1, 2] - tri[t, 0, 2],
            )
            vx, vy, vz = (
                tri[t, 2, 0] - tri[t, 0, 0],
                tri[t, 2, 1] - tri[t, 0, 1],
                tri[t, 2, 2] - tri[t, 0, 2],
            )
            ax, ay, az = (
                0.5 * (uy * vz - uz * vy),
                0.5 * (uz * vx - ux * vz),
                0.5 * (ux * vy - uy * vx),
            )
            a = math.sqrt(ax * ax + ay * ay + az * az)
            node[q, 0] += ax
            node[q, 1] += ay
            node[q, 2] += az
            for d in range(3):
                node[q, 3 + d] += a * (tri[t, 0, d] + tri[t, 1, d] + tri[t, 2, d]) / 3.0
            area[q] += a
        if area[q] > 0:
            for d in range(3):
                node[q, 3 + d] /= area[q]
        r = 0.0
        for e in range(leaf_start[leaf], leaf_start[leaf + 1]):
            t = order[e]
            for c in range(3):
                dx, dy, dz = (
                    tri[t, c, 0] - node[q, 3],
                    tri[t, c, 1] - node[q, 4],
                    tri[t, c, 2] - node[q, 5],
                )
                r = max(r, math.sqrt(dx * dx + dy * dy + dz * dz))
        node[q, 6] = r
    for d in range(depth - 1, -1, -1):
        mc, mp = 1 << (d + 1), 1 << d
        for i in range(mp):
            for j in range(mp):
                for k in range(mp):
                    q = level_offset[d] + (i * mp + j) * mp + k
                    first = level_offset[d + 1] + (2 * i * mc + 2 * j) * mc + 2 * k
                    for c in range(8):
                        ch = first + ((c >> 2) * mc + ((c >> 1) & 1)) * mc + (c & 1)
                        for e in range(3):
                            node[q, e] += node[ch, e]
                            node[q, 3 + e] += area[ch] * node[ch, 3 + e]
                        area[q] += area[ch]
                    if area[q] > 0:
                        for e in range(3):
                            node[q, 3 + e] /= area[q]
                    r = 0.0
                    for c in range(8):
                        ch = first + ((c >> 2) * mc + ((c >> 1) & 1)) * mc + (c & 1)
                        if node[ch, 6] > 0:
                            dx, dy, dz = (
                                node[ch, 3] - node[q, 3],
                                node[ch, 4] - node[q, 4],
                                node[ch, 5] - node[q, 5],
                            )
                            r = max(r, math.sqrt(dx * dx + dy * dy + dz * dz) + node[ch, 6])
                    node[q, 6] = r


@kernel
def _solid_angle(tri: FloatArray, t: int, px: float, py: float, pz: float) -> float:
    """Signed solid angle [sr] of triangle t at p (van Oosterom and Strackee 1983)."""
    ax, ay, az = tri[t, 0, 0] - px, tri[t, 0, 1] - py, tri[t, 0, 2] - pz
    bx, by, bz = tri[t, 1, 0] - px, tri[t, 1, 1] - py, tri[t, 1, 2] - pz
    cx, cy, cz = tri[t, 2, 0] - px, tri[t, 2, 1] - py, tri[t, 2, 2] - pz
    la = math.sqrt(ax * ax + ay * ay + az * az)
    lb = math.sqrt(bx * bx + by * by + bz * bz)
    lc = math.sqrt(cx * cx + cy * cy + cz * cz)
    det = ax * (by * cz - bz * cy) - ay * (bx * cz - bz * cx) + az * (bx * cy - by * cx)
    den = (
        la * lb * lc
        + (ax * bx + ay * by + az * bz) * lc
        + (bx * cx + by * cy + bz * cz) * la
        + (cx * ax + cy * ay + cz * az) * lb
    )
    return 2.0 * math.atan2(det, den)


@kernel
def _winding_chunk(
    points: FloatArray,
    s0: int,
    s1: int,
    tri: FloatArray,
    order: IntArray,
    leaf_start: IntArray,
    level_offset: IntArray,
    node: FloatArray,
    depth: int,
    beta: float,
    out: FloatArray,
) -> None:
    stack = np.zeros((8 * (depth + 1) + 1, 4), dtype=np.int64)
    for p in range(s0, s1):
        px, py, pz = points[p, 0], points[p, 1], points[p, 2]
        w = 0.0
        stack[0, 0], stack[0, 1], stack[0, 2], stack[0, 3] = 0, 0, 0, 0
        top = 1
        while top > 0:
            top -= 1
            d, i, j, k = stack[top, 0], stack[top, 1], stack[top, 2], stack[top, 3]
            m = 1 << d
            q = level_offset[d] + (i * m + j) * m + k
            r = node[q, 6]
            if r == 0.0:
                continue  # empty: a node with a (non-degenerate) triangle has a radius
            dx, dy, dz = node[q, 3] - px, node[q, 4] - py, node[q, 5] - pz
            dd = dx * dx + dy * dy + dz * dz
            if dd > beta * beta * r * r:
                w += (node[q, 0] * dx + node[q, 1] * dy + node[q, 2] * dz) / (dd * math.sqrt(dd))
            elif d == depth:
                leaf = (i * m + j) * m + k
                for e in range(leaf_start[leaf], leaf_start[leaf + 1]):
                    w += _solid_angle(tri, order[e], px, py, pz)
            else:
                for c in range(8):
                    stack[top, 0] = d + 1
                    stack[top, 1] = 2 * i + (c >> 2)
                    stack[top, 2] = 2 * j + ((c >> 1) & 1)
                    stack[top, 3] = 2 * k + (c & 1)
                    top += 1
        out[p] = w


def grid_winding_tree(tri: FloatArray, origin: FloatArray, spacing: float, n: int) -> WindingTree:
    """The winding tree of (f, 3, 3) triangles [m] over an n^3 grid's cells (leaves a voxel)."""
    return build_winding_tree(tri, origin - 0.5 * spacing, spacing * n, LEAF_VOXELS * spacing)


def winding_numbers(
    tree: WindingTree, points: FloatArray, beta: float = BETA, workers: int | None = None
) -> FloatArray:
    """(p,) generalised winding numbers of the tree's triangles at (p, 3) points [m].

    Exact up to the first-order far-field error (see the module docstring); by the
    triangles' own winding, so a part wound inward counts -1 inside.
    """
    points = np.ascontiguousarray(points, dtype=np.float64)
    out = np.zeros(len(points))

    def run(s: int) -> None:
        _winding_chunk(
            points,
            s,
            min(s + _TASK_POINTS, len(points)),
            tree.tri,
            tree.order,
            tree.leaf_start,
            tree.level_offset,
            tree.node,
            tree.depth,
            beta,
            out,
        )

    run_chunks(run, len(points), _TASK_POINTS, workers)
    # The solid angles (leaves, 2 atan2) and dipoles (N . d / |d|^3) are both 4 pi w.
    return out / _FOUR_PI


def _clear_rays(blocked: NDArray[np.bool_]) -> NDArray[np.int8]:
    """(n, n, n) count of the 6 axis directions in which a grid point sees the grid border
    through grid points that are all unblocked (itself included)."""
    count = np.zeros(blocked.shape, dtype=np.int8)
    for axis in range(3):
        b = np.moveaxis(blocked, axis, 0)
        m = b.shape[0]
        idx = np.arange(m).reshape(-1, 1, 1)
        any_b = b.any(axis=0)
        first = np.where(any_b, np.argmax(b, axis=0), m)  # first blocked index per line
        last = np.where(any_b, m - 1 - np.argmax(b[::-1], axis=0), -1)
        np.moveaxis(count, axis, 0)[...] += (idx < first).view(np.int8) + (idx > last).view(np.int8)
    return count


def leaked_interior(
    exterior: NDArray[np.bool_],
    blocked: NDArray[np.bool_],
    tri: FloatArray,
    origin: FloatArray,
    spacing: float,
    box: tuple[NDArray[np.int64], NDArray[np.int64]],
    tree_of: Callable[[FloatArray], WindingTree] | None = None,
) -> tuple[NDArray[np.bool_], dict[str, int]]:
    """Exterior grid points that a hole or open boundary let the flood fill reach.

    1. *Candidates*: exterior points inside the triangles' bounding box (``box``, grid
       index corners, inclusive) that see the grid border along at most
       ``MAX_CLEAR_RAYS`` of the 6 axis directions without meeting a blocked point (a
       point within half a voxel of the surface: such a ray crosses no surface). An
       interior reached through one hole or open side sees out about one way; the
       exterior around a shape mostly sees out three or more ways, so most of it is
       never evaluated.
    2. *Leak test*: the winding number at the candidates with an even ``i + j + k`` (a
       checkerboard: every 6-connected pair holds one, so a part one voxel thick is
       probed); none with ``|w| >= LEAK_WINDING`` means no leak, and nothing else is done.
    3. Otherwise every candidate is evaluated; the 6-connected components of those with
       ``|w| >= 1/2`` that hold a leaking probe are returned: the volume the surface
       encloses, closed about where the missing patch would be.

    Parameters
    ----------
    exterior : (n, n, n) bool, the flood fill's exterior (points farther than half a voxel
    from the surface); blocked : (n, n, n) bool, the points within half a voxel. tri : (f, 3, 3) triangles [m];
    origin : (3,) m; spacing : m. tree_of : the winding tree of a set of triangles
    (default :func:`grid_winding_tree`), so that a caller builds it once for several uses.

    Returns
    -------
    inside : (n, n, n) bool, the leaked exterior points to relabel interior, and counts.
    """
    n = exterior.shape[0]
    counts = {
        "winding_candidates": 0,
        "winding_probes": 0,
        "winding_leaks": 0,
        "winding_filled_points": 0,
    }
    inside = np.zeros(exterior.shape, dtype=bool)
    lo, hi = np.maximum(box[0], 0), np.minimum(box[1], n - 1)
    if np.any(hi < lo):
        return inside, counts
    # Work on the box grown by one point: blocked points lie within half a voxel of the
    # surface, so inside it; a ray that leaves it is clear.
    c0, c1 = np.maximum(lo - 1, 0), np.minimum(hi + 1, n - 1)
    crop = tuple(slice(int(c0[d]), int(c1[d]) + 1) for d in range(3))
    shape = tuple(int(c1[d] - c0[d] + 1) for d in range(3))
    cand = np.zeros(shape, dtype=bool)
    inner = tuple(slice(int(lo[d] - c0[d]), int(hi[d] - c0[d]) + 1) for d in range(3))
    cand[inner] = exterior[crop][inner]
    if not cand.any():
        return inside, counts
    cand &= _clear_rays(blocked[crop]) <= MAX_CLEAR_RAYS
    g = [np.arange(c0[d], c1[d] + 1) for d in range(3)]
    probe = cand & ((g[0][:, None, None] + g[1][None, :, None] + g[2][None, None, :]) % 2 == 0)
    counts["winding_candidates"], counts["winding_probes"] = int(cand.sum()), int(probe.sum())
    if not probe.any():
        return inside, counts
    tree = tree_of(tri) if tree_of else grid_winding_tree(tri, origin, spacing, n)
    corner = origin + spacing * c0

    def winding_at(flat: IntArray) -> FloatArray:
        return np.abs(
            winding_numbers(
                tree, corner + spacing * np.stack(np.unravel_index(flat, shape), axis=1)
            )
        )

    probe_flat = np.flatnonzero(probe)
    w_probe = winding_at(probe_flat)
    leaks = probe_flat[w_probe >= LEAK_WINDING]
    counts["winding_leaks"] = int(len(leaks))
    if not len(leaks):
        return inside, counts
    rest = np.flatnonzero(cand & ~probe)
    w_rest = winding_at(rest)
    enclosed = np.zeros(cand.size, dtype=bool)
    enclosed[probe_flat[w_probe >= 0.5]] = True
    enclosed[rest[w_rest >= 0.5]] = True
    labels, _ = ndimage.label(enclosed.reshape(shape), structure=_SIX)
    keep = np.unique(labels.ravel()[leaks])
    inside[crop] = np.isin(labels, keep[keep > 0])
    counts["winding_filled_points"] = int(inside.sum())
    return inside, counts

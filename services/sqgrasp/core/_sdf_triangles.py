"""Triangle preparation and exact point-to-triangle distances for the SDF builder.

Private helpers of :mod:`sqgrasp.core.sdf`. Everything is vectorised over points and
candidate triangles; the closest-point test is Ericson's (Real-Time Collision Detection,
5.1.5) written with per-triangle precomputed dot products so a (point, triangle) pair costs
two dot products plus the region selection.
"""

from __future__ import annotations

import itertools
import os
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from ._jit import kernel

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

# Rows of the per-triangle table gathered for every candidate pair (see TriangleTable).
_AX, _AY, _AZ, _BX, _BY, _BZ, _CX, _CY, _CZ, _AA, _AC_AB, _CC, _INV_DEN = range(13)
_N_COLS = 13

# Points per work chunk: (chunk x k) pairs of 13 gathered floats stay within a few MB, so
# the temporaries live in cache and fresh-page faults (slow on small VMs) are rare.
_CHUNK_POINTS = 8192


@dataclass(frozen=True)
class TriangleTable:
    """Unique, non-degenerate triangles and the quantities the distance test needs.

    Attributes
    ----------
    vertices : (f, 3, 3) float, metres, the triangles' corners a, b, c.
    normals : (f, 3) float, unit normals by the (arbitrary) winding, (b - a) x (c - a).
    cols : (13, f + 1) float, column-major table gathered per pair: a (3), ab (3), ac (3),
        ab.ab, ab.ac, ac.ac, 1 / |ab x ac|^2. The extra last column is a sentinel triangle
        far away, used for missing candidates.
    """

    vertices: FloatArray
    normals: FloatArray
    cols: FloatArray

    @property
    def n_faces(self) -> int:
        return int(self.vertices.shape[0])

    @property
    def sentinel(self) -> int:
        return self.n_faces


def unique_triangles(vertices: FloatArray, faces: IntArray, length_scale: float) -> FloatArray:
    """(f, 3, 3) corners of the mesh's distinct, non-degenerate triangles, in face order.

    Duplicate faces (same corners in any order, e.g. double-sided copies with reversed
    winding, which the shared chairs are full of) change no distance, would count twice
    in any crossing parity, and zero-area faces bound no volume; dropping both halves the
    work on typical downloaded models. The first of each set of duplicates is kept.

    Parameters
    ----------
    vertices : (v, 3) float, metres.
    faces : (f, 3) int.
    length_scale : metres; corners closer than ``1e-9 * length_scale`` count as equal
        (positions are compared after rounding to that quantum, exactly, not by hash).
    """
    vertices = np.ascontiguousarray(vertices, dtype=np.float64)
    faces = np.ascontiguousarray(faces, dtype=np.int64)
    if len(faces) == 0:
        return np.zeros((0, 3, 3))
    q = np.rint(vertices / (1e-9 * length_scale)).astype(np.int64)
    keep = _distinct_faces(_first_ids(q)[faces], vertices, faces, (1e-12 * length_scale**2) ** 2)
    return vertices[faces[keep]]


@kernel
def _slot(a: int, b: int, c: int, mask: int) -> np.int64:
    """Start slot of the open-addressing tables for the key (a, b, c)."""
    h = (
        (np.uint64(a) * np.uint64(0x9E3779B97F4A7C15))
        ^ (np.uint64(b) * np.uint64(0xC2B2AE3D27D4EB4F))
        ^ (np.uint64(c) * np.uint64(0x165667B19E3779F9))
    )
    h ^= h >> np.uint64(29)
    return np.int64(h & np.uint64(mask))


@kernel
def _hash_table(count: int) -> IntArray:
    """An empty (-1) open-addressing table for ``count`` keys: a power of two >= 2 count."""
    size = 1
    while size < 2 * count:
        size *= 2
    return np.full(size, -1, dtype=np.int64)


@kernel
def _first_ids(q: IntArray) -> IntArray:
    """(v,) id of each row of q (v, 3): equal rows get equal ids, numbered by first occurrence."""
    v = q.shape[0]
    table = _hash_table(v)
    size = table.shape[0]
    ids = np.zeros(v, dtype=np.int64)
    for i in range(v):
        s = _slot(q[i, 0], q[i, 1], q[i, 2], size - 1)
        while True:
            j = table[s]
            if j < 0:
                table[s] = i
                ids[i] = i
                break
            if q[j, 0] == q[i, 0] and q[j, 1] == q[i, 1] and q[j, 2] == q[i, 2]:
                ids[i] = ids[j]
                break
            s = (s + 1) & (size - 1)
    return ids


@kernel
def _distinct_faces(
    f: IntArray, vertices: FloatArray, faces: IntArray, min_area2: float
) -> IntArray:
    """Indices of the first face of each distinct corner-id set f (m, 3) (any order), where
    that face's |ab x ac|^2 exceeds min_area2 [m^4]; repeated corner ids are zero area."""
    m = f.shape[0]
    table = _hash_table(m)
    size = table.shape[0]
    keep = np.zeros(m, dtype=np.int64)
    n_keep = 0
    for i in range(m):
        a, b, c = _sort3(f[i, 0], f[i, 1], f[i, 2])
        if a == b or b == c:
            continue
        s = _slot(a, b, c, size - 1)
        while True:
            j = table[s]
            if j < 0:
                table[s] = i
                if _area2(vertices, faces[i, 0], faces[i, 1], faces[i, 2]) > min_area2:
                    keep[n_keep] = i
                    n_keep += 1
                break
            x, y, z = _sort3(f[j, 0], f[j, 1], f[j, 2])
            if x == a and y == b and z == c:
                break
            s = (s + 1) & (size - 1)
    return keep[:n_keep]


@kernel
def _sort3(a: int, b: int, c: int) -> tuple[int, int, int]:
    """The three values in increasing order."""
    if a > b:
        a, b = b, a
    if b > c:
        b, c = c, b
    if a > b:
        a, b = b, a
    return a, b, c


@kernel
def _area2(v: FloatArray, i: int, j: int, k: int) -> float:
    """|(v_j - v_i) x (v_k - v_i)|^2 [m^4]."""
    ux, uy, uz = v[j, 0] - v[i, 0], v[j, 1] - v[i, 1], v[j, 2] - v[i, 2]
    wx, wy, wz = v[k, 0] - v[i, 0], v[k, 1] - v[i, 1], v[k, 2] - v[i, 2]
    cx, cy, cz = uy * wz - uz * wy, uz * wx - ux * wz, ux * wy - uy * wx
    area2: float = cx * cx + cy * cy + cz * cz
    return area2


def triangle_table(tri: FloatArray, far: float) -> TriangleTable:
    """Precompute the per-triangle columns of the distance test.

    Parameters
    ----------
    tri : (f, 3, 3) float, non-degenerate triangles [m].
    far : metres; the sentinel triangle is placed this far from the origin.
    """
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    ab, ac = b - a, c - a
    cross = np.cross(ab, ac)
    den = np.einsum("ij,ij->i", cross, cross)
    cols = np.zeros((_N_COLS, len(tri) + 1))
    cols[0:3, :-1] = a.T
    cols[3:6, :-1] = ab.T
    cols[6:9, :-1] = ac.T
    cols[_AA, :-1] = np.einsum("ij,ij->i", ab, ab)
    cols[_AC_AB, :-1] = np.einsum("ij,ij->i", ab, ac)
    cols[_CC, :-1] = np.einsum("ij,ij->i", ac, ac)
    cols[_INV_DEN, :-1] = 1.0 / den
    # Sentinel: a small right triangle at distance ~far, so a missing candidate never wins.
    cols[0:3, -1] = far
    cols[3, -1] = cols[7, -1] = 1.0
    cols[_AA, -1] = cols[_CC, -1] = cols[_INV_DEN, -1] = 1.0
    normals = cross / np.sqrt(den)[:, None]
    return TriangleTable(vertices=tri, normals=normals, cols=cols)


def bisect_to_size(tri: FloatArray, max_edge: float) -> tuple[FloatArray, IntArray]:
    """Split triangles at the midpoint of their longest edge until every edge <= max_edge.

    Longest-edge bisection makes about ``area / max_edge**2 + perimeter / max_edge`` pieces,
    so long slivers cost pieces along their length only (uniform n x n subdivision would
    cost n**2). The pieces are used only as search samples; distances are always taken to
    the parent triangle.

    Parameters
    ----------
    tri : (f, 3, 3) float [m].
    max_edge : metres, > 0.

    Returns
    -------
    pieces : (m, 3, 3) float [m], parent : (m,) int index into ``tri``.
    """
    done_t: list[FloatArray] = []
    done_p: list[IntArray] = []
    cur, parent = tri, np.arange(len(tri))
    limit = max_edge * max_edge
    while len(cur):
        # Squared length of the edge opposite each corner i: |c[i+1] - c[i+2]|^2 (slices,
        # not fancy indexing: this runs on every face of 600k-face meshes).
        e = np.stack(
            [_sq_norm(cur[:, (i + 1) % 3] - cur[:, (i + 2) % 3]) for i in range(3)], axis=1
        )
        longest = np.argmax(e, axis=1)  # index of the corner opposite the longest edge
        small = np.take_along_axis(e, longest[:, None], axis=1)[:, 0] <= limit
        if small.all():
            if not done_t:  # nothing was split (fine meshes): no copy
                return cur, parent
            done_t.append(cur)
            done_p.append(parent)
            break
        done_t.append(cur[small])
        done_p.append(parent[small])
        cur, parent, longest = cur[~small], parent[~small], longest[~small]
        # Rotate corners so corner 0 is opposite the longest edge (1-2), then split 1-2.
        idx = (longest[:, None] + np.arange(3)[None, :]) % 3
        r = np.take_along_axis(cur, idx[:, :, None], axis=1)
        mid = 0.5 * (r[:, 1] + r[:, 2])
        left = np.stack([r[:, 0], r[:, 1], mid], axis=1)
        right = np.stack([r[:, 0], mid, r[:, 2]], axis=1)
        cur = np.concatenate([left, right])
        parent = np.concatenate([parent, parent])
    return np.concatenate(done_t), np.concatenate(done_p)


def run_chunks(run: Callable[[int], None], p: int, chunk: int, workers: int | None = None) -> None:
    """Call ``run(s)`` for s = 0, chunk, 2 chunk, ... < p, on threads when there is more than
    one chunk (the callees release the GIL: numpy kernels or nogil numba). ``workers``
    defaults to the CPUs this process may run on. Chunks are fixed by ``chunk``, not by the
    thread count, so per-chunk results are the same for any number of workers."""
    n = workers or len(os.sched_getaffinity(0)) or 1
    starts = range(0, p, chunk)
    if n <= 1 or p <= chunk:
        for s in starts:
            run(s)
    else:
        with ThreadPoolExecutor(max_workers=n) as pool:
            list(pool.map(run, starts))


def _sq_norm(v: FloatArray) -> FloatArray:
    """(n,) squared lengths of (n, 3) vectors."""
    norm2: FloatArray = np.einsum("ij,ij->i", v, v)
    return norm2


def _closest_chunk(
    points: FloatArray, cols: FloatArray, cand: IntArray
) -> tuple[FloatArray, IntArray, FloatArray]:
    """Nearest of the candidate triangles for a chunk of points (Ericson 5.1.5)."""
    g = np.take(cols, cand, axis=1)  # (13, p, k)
    px, py, pz = (points[:, i : i + 1] for i in range(3))
    apx, apy, apz = px - g[_AX], py - g[_AY], pz - g[_AZ]
    abx, aby, abz, acx, acy, acz = g[_BX], g[_BY], g[_BZ], g[_CX], g[_CY], g[_CZ]
    d1 = abx * apx + aby * apy + abz * apz
    d2 = acx * apx + acy * apy + acz * apz
    aa, abac, cc = g[_AA], g[_AC_AB], g[_CC]
    d3, d4 = d1 - aa, d2 - abac  # ab.bp, ac.bp
    d5, d6 = d1 - abac, d2 - cc  # ab.cp, ac.cp
    vc = d1 * d4 - d3 * d2
    vb = d5 * d2 - d1 * d6
    va = d3 * d6 - d5 * d4
    # Interior first, then each Voronoi region overrides in increasing priority (Ericson
    # tests A, B, AB, C, AC, BC in that order and returns at the first match). The
    # denominators are squared edge lengths or the Gram determinant: never zero here.
    v = vb * g[_INV_DEN]
    w = vc * g[_INV_DEN]
    e43, e56 = d4 - d3, d5 - d6
    m = (va <= 0) & (e43 >= 0) & (e56 >= 0)
    wbc = e43 / (e43 + e56 + (e43 + e56 == 0))
    v = np.where(m, 1.0 - wbc, v)
    w = np.where(m, wbc, w)
    m = (vb <= 0) & (d2 >= 0) & (d6 <= 0)
    v = np.where(m, 0.0, v)
    w = np.where(m, d2 / cc, w)
    m = (d6 >= 0) & (d5 <= d6)
    v = np.where(m, 0.0, v)
    w = np.where(m, 1.0, w)
    m = (vc <= 0) & (d1 >= 0) & (d3 <= 0)
    v = np.where(m, d1 / aa, v)
    w = np.where(m, 0.0, w)
    m = (d3 >= 0) & (d4 <= d3)
    v = np.where(m, 1.0, v)
    w = np.where(m, 0.0, w)
    m = (d1 <= 0) & (d2 <= 0)
    v = np.where(m, 0.0, v)
    w = np.where(m, 0.0, w)
    dx = apx - v * abx - w * acx
    dy = apy - v * aby - w * acy
    dz = apz - v * abz - w * acz
    dist2 = dx * dx + dy * dy + dz * dz
    best = np.argmin(dist2, axis=1)  # first minimum: ties resolve by candidate order
    rows = np.arange(len(points))
    foot = points - np.stack([dx[rows, best], dy[rows, best], dz[rows, best]], axis=1)
    return dist2[rows, best], cand[rows, best], foot


def closest_on_candidates(
    points: FloatArray, table: TriangleTable, cand: IntArray, workers: int | None = None
) -> tuple[FloatArray, IntArray, FloatArray]:
    """Exact distance from each point to the nearest of its candidate triangles.

    Parameters
    ----------
    points : (p, 3) float [m].
    table : the triangles.
    cand : (p, k) int indices into the table; ``table.sentinel`` marks "no candidate".
    workers : threads (numpy releases the GIL in its kernels); default: the usable CPUs.

    Returns
    -------
    dist : (p,) float [m], face : (p,) int (the sentinel if no candidate), foot : (p, 3)
    float [m], the closest point on that face.
    """
    p = len(points)
    dist2 = np.zeros(p)
    face = np.zeros(p, dtype=np.int64)
    foot = np.zeros((p, 3))

    def run(s: int) -> None:
        e = min(s + _CHUNK_POINTS, p)
        dist2[s:e], face[s:e], foot[s:e] = _closest_chunk(points[s:e], table.cols, cand[s:e])

    run_chunks(run, p, _CHUNK_POINTS, workers)
    return np.sqrt(dist2), face, foot


def closest_in_ball(
    tree: cKDTree, parent: IntArray, table: TriangleTable, points: FloatArray, radius: FloatArray
) -> tuple[FloatArray, IntArray, FloatArray]:
    """Exact distance from each point to the nearest face with a search sample within ``radius``.

    Every face with a point within ``radius - cover`` of p has a sample within ``radius``
    (``cover``: the samples' covering radius), so with ``radius >= d + cover`` for a known
    upper bound d of p's distance the result is the exact distance to the whole mesh.

    Parameters
    ----------
    tree : k-d tree of the (m, 3) search samples [m]; parent : (m,) their faces.
    table : the faces.
    points : (p, 3) float [m]; radius : (p,) float [m].

    Returns
    -------
    dist : (p,) [m] (``inf``-like far value where no sample is within radius), face : (p,)
    int, foot : (p, 3) [m].
    """
    found = tree.query_ball_point(points, r=radius, workers=-1, return_sorted=False)
    counts = np.fromiter((len(x) for x in found), dtype=np.int64, count=len(found))
    faces = parent[
        np.fromiter(itertools.chain.from_iterable(found), dtype=np.int64, count=int(counts.sum()))
    ]
    starts = np.cumsum(counts) - counts
    dist = np.zeros(len(points))
    face = np.zeros(len(points), dtype=np.int64)
    foot = np.zeros((len(points), 3))
    # Rectangular blocks of similar candidate counts (padded with the far sentinel) keep
    # the vectorised test's padding waste below 8 candidates per point.
    width = np.maximum(8, -(-counts // 8) * 8)
    for w in np.unique(width):
        sel = np.flatnonzero(width == w)
        c = counts[sel]
        rows = np.repeat(np.arange(len(sel)), c)
        cols = np.arange(int(c.sum())) - np.repeat(np.cumsum(c) - c, c)
        cand = np.full((len(sel), int(w)), table.sentinel, dtype=np.int64)
        cand[rows, cols] = faces[np.repeat(starts[sel], c) + cols]
        dist[sel], face[sel], foot[sel] = closest_on_candidates(points[sel], table, cand)
    return dist, face, foot

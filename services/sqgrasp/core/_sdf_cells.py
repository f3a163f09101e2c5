"""Exact unsigned distances in the SDF band by a cell-bucketed triangle search (numba).

Private helpers of :mod:`sqgrasp.core.sdf`. Grid coordinates: grid point ``g = (i, j, k)``
lies at ``origin + spacing * g``. Cells are cubes of ``kc`` x ``kc`` x ``kc`` grid points:
cell ``c`` covers grid coordinates ``[c * kc - 1/2, (c + 1) * kc - 1/2)`` per axis, so with
``kc = 1`` every grid point is the centre of its own cell. Every triangle is listed in each
cell its axis-aligned box touches (large triangles only in the cells they can intersect).

A point's search visits cells in increasing order of a lower bound on the distance from
any grid point of its own cell to that cell, and stops once that bound reaches the best
distance found (or the search radius). Every triangle nearer than the result has a
point in some visited cell, so the distance is *exact* wherever it is below the radius,
and the radius is a certified lower bound elsewhere. Inside a cell each triangle is first
rejected by its bounding sphere (``|p - centre| - r >= best``), so few pairs reach the
exact closest-point test (Ericson, Real-Time Collision Detection 5.1.5, with the same
region priorities as :func:`._sdf_triangles.closest_on_candidates`).

Each point's visiting order is fixed and only a strictly smaller distance replaces the
best, so results are bit-for-bit the same for any thread count.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np
from numpy.typing import NDArray

from ._sdf_triangles import run_chunks

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

_JIT = {"nogil": True, "cache": True, "fastmath": False, "error_model": "numpy"}
# Columns of the per-triangle row: a, ab, ac, ab.ab, ab.ac, ac.ac, 1/|ab x ac|^2, then the
# bounding disk: centre (the centroid), unit normal, radius (the last _N_DISK columns).
_N_COLS = 20
_N_DISK = 7
# A disk bound prunes only when it beats the best squared distance by this factor, so
# rounding in the bound never rejects the nearest triangle (ties keep the first found).
_PRUNE = 1.0 + 1e-12
# Cells per axis at most (the dense cell index is (cells per axis)^3 int64).
_MAX_CELLS_PER_AXIS = 160
# Points per thread task: small enough to balance uneven work, large enough to amortise.
_TASK_POINTS = 4096


def cell_size(n: int) -> int:
    """Grid points per cell edge for an n^3 grid (1 up to 160 points per axis)."""
    return max(1, -(-n // _MAX_CELLS_PER_AXIS))


@nb.njit(**_JIT)
def triangle_rows(tri: FloatArray) -> FloatArray:
    """(f, 20) per-triangle rows of the distance test (see ``_N_COLS``) from (f, 3, 3) corners [m]."""
    rows = np.zeros((tri.shape[0], _N_COLS))
    for t in range(tri.shape[0]):
        for d in range(3):
            rows[t, d] = tri[t, 0, d]
            rows[t, 3 + d] = tri[t, 1, d] - tri[t, 0, d]
            rows[t, 6 + d] = tri[t, 2, d] - tri[t, 0, d]
            rows[t, 13 + d] = (tri[t, 0, d] + tri[t, 1, d] + tri[t, 2, d]) / 3.0
        abx, aby, abz, acx, acy, acz = rows[t, 3], rows[t, 4], rows[t, 5], rows[t, 6], rows[t, 7], rows[t, 8]
        rows[t, 9] = abx * abx + aby * aby + abz * abz
        rows[t, 10] = abx * acx + aby * acy + abz * acz
        rows[t, 11] = acx * acx + acy * acy + acz * acz
        cx, cy, cz = aby * acz - abz * acy, abz * acx - abx * acz, abx * acy - aby * acx
        den = cx * cx + cy * cy + cz * cz
        rows[t, 12] = 1.0 / den
        inv = 1.0 / math.sqrt(den)
        rows[t, 16], rows[t, 17], rows[t, 18] = cx * inv, cy * inv, cz * inv
        r2 = 0.0
        for i in range(3):
            ex = tri[t, i, 0] - rows[t, 13]
            ey = tri[t, i, 1] - rows[t, 14]
            ez = tri[t, i, 2] - rows[t, 15]
            r2 = max(r2, ex * ex + ey * ey + ez * ez)
        # A relative margin, so rounding never rejects the true nearest triangle.
        rows[t, 19] = math.sqrt(r2) * (1.0 + 1e-9)
    return rows


@nb.njit(**_JIT)
def _closest(rows: FloatArray, t: int, px: float, py: float, pz: float) -> tuple[float, float, float, float]:
    """Squared distance from p to triangle t and the closest point (Ericson 5.1.5)."""
    apx, apy, apz = px - rows[t, 0], py - rows[t, 1], pz - rows[t, 2]
    abx, aby, abz = rows[t, 3], rows[t, 4], rows[t, 5]
    acx, acy, acz = rows[t, 6], rows[t, 7], rows[t, 8]
    aa, abac, cc = rows[t, 9], rows[t, 10], rows[t, 11]
    d1 = abx * apx + aby * apy + abz * apz
    d2 = acx * apx + acy * apy + acz * apz
    d3, d4 = d1 - aa, d2 - abac
    d5, d6 = d1 - abac, d2 - cc
    if d1 <= 0 and d2 <= 0:  # vertex a
        v, w = 0.0, 0.0
    elif d3 >= 0 and d4 <= d3:  # vertex b
        v, w = 1.0, 0.0
    elif d1 * d4 - d3 * d2 <= 0 and d1 >= 0 and d3 <= 0:  # edge ab
        v, w = d1 / aa, 0.0
    elif d6 >= 0 and d5 <= d6:  # vertex c
        v, w = 0.0, 1.0
    elif d5 * d2 - d1 * d6 <= 0 and d2 >= 0 and d6 <= 0:  # edge ac
        v, w = 0.0, d2 / cc
    else:
        e43, e56 = d4 - d3, d5 - d6
        if d3 * d6 - d5 * d4 <= 0 and e43 >= 0 and e56 >= 0:  # edge bc
            s = e43 + e56
            w = e43 / (s if s != 0 else 1.0)
            v = 1.0 - w
        else:  # interior
            v = (d5 * d2 - d1 * d6) * rows[t, 12]
            w = (d1 * d4 - d3 * d2) * rows[t, 12]
    dx = apx - v * abx - w * acx
    dy = apy - v * aby - w * acy
    dz = apz - v * abz - w * acz
    return dx * dx + dy * dy + dz * dz, px - dx, py - dy, pz - dz


@nb.njit(**_JIT)
def _axis_box(tri: FloatArray, t: int, d: int, origin: FloatArray, spacing: float, kc: int,
              nc: int) -> tuple[float, float, int, int]:
    """Triangle t's bounding interval along axis d [grid units] and the cells [c0, c1] it touches."""
    lo = (min(tri[t, 0, d], tri[t, 1, d], tri[t, 2, d]) - origin[d]) / spacing
    hi = (max(tri[t, 0, d], tri[t, 1, d], tri[t, 2, d]) - origin[d]) / spacing
    c0 = int(math.floor((lo + 0.5) / kc))
    c1 = int(math.floor((hi + 0.5) / kc))
    return lo, hi, min(max(c0, 0), nc - 1), min(max(c1, 0), nc - 1)


@nb.njit(**_JIT)
def _touches(rows: FloatArray, t: int, ci: int, cj: int, ck: int, kc: int, origin: FloatArray,
             spacing: float) -> bool:
    """Conservative: can triangle t intersect cell (ci, cj, ck)? (centre within the half-diagonal)."""
    h = kc * spacing
    cx = origin[0] + (ci * kc - 0.5) * spacing + 0.5 * h
    cy = origin[1] + (cj * kc - 0.5) * spacing + 0.5 * h
    cz = origin[2] + (ck * kc - 0.5) * spacing + 0.5 * h
    d2, _, _, _ = _closest(rows, t, cx, cy, cz)
    r = 0.5 * math.sqrt(3.0) * h * (1.0 + 1e-9)
    return d2 <= r * r


@nb.njit(**_JIT)
def _bucket(rows: FloatArray, tri: FloatArray, origin: FloatArray, spacing: float, kc: int, nc: int,
            fill: bool, counts: IntArray, cell_index: IntArray, cursor: IntArray, entries: IntArray,
            disks: FloatArray, boxes: FloatArray) -> int:
    """Count the cell entries of every triangle (fill=False: into ``counts`` per cell) or
    write them (fill=True): triangle index, a copy of its bounding disk, and the union of
    the entries' bounding boxes clipped to the cell, per occupied cell."""
    total = 0
    for t in range(tri.shape[0]):
        xlo, xhi, i0, i1 = _axis_box(tri, t, 0, origin, spacing, kc, nc)
        ylo, yhi, j0, j1 = _axis_box(tri, t, 1, origin, spacing, kc, nc)
        zlo, zhi, k0, k1 = _axis_box(tri, t, 2, origin, spacing, kc, nc)
        big = (i1 - i0 + 1) * (j1 - j0 + 1) * (k1 - k0 + 1) > 8
        for ci in range(i0, i1 + 1):
            for cj in range(j0, j1 + 1):
                for ck in range(k0, k1 + 1):
                    if big and not _touches(rows, t, ci, cj, ck, kc, origin, spacing):
                        continue
                    c = (ci * nc + cj) * nc + ck
                    total += 1
                    if not fill:
                        counts[c] += 1
                        continue
                    k = cell_index[c]
                    e = cursor[k]
                    cursor[k] += 1
                    entries[e] = t
                    for i in range(_N_DISK):
                        disks[e, i] = rows[t, 13 + i]
                    for d, (lo, hi, cc) in enumerate(((xlo, xhi, ci), (ylo, yhi, cj), (zlo, zhi, ck))):
                        # Clipped to the cell and widened by a hair against rounding.
                        lo = max(lo, cc * kc - 0.5) - 1e-9
                        hi = min(hi, (cc + 1) * kc - 0.5) + 1e-9
                        boxes[k, d] = min(boxes[k, d], lo)
                        boxes[k, 3 + d] = max(boxes[k, 3 + d], hi)
    return total


def bucket_triangles(tri: FloatArray, rows: FloatArray, origin: FloatArray, spacing: float, kc: int,
                     nc: int) -> tuple[IntArray, IntArray, IntArray, FloatArray, FloatArray]:
    """Lists of the triangles touching each cell (compressed over the occupied cells).

    Returns
    -------
    cell_index : (nc**3,) int, the occupied-cell number of each cell, -1 if empty;
    start : (k + 1,) int, entries : (m,) int; occupied cell i holds ``entries[start[i]:start[i + 1]]``
    (triangle indices, increasing); disks : (m, 7) float, each entry's bounding disk
    (centre [m], unit normal, radius [m]), in entry order so a cell's rejection tests read
    consecutive memory; boxes : (k, 6) float, per occupied cell the box (lo, hi) [grid
    units] holding every listed triangle's part in that cell.
    """
    counts = np.zeros(nc**3, dtype=np.int64)
    empty_i, empty_f = np.zeros(0, dtype=np.int64), np.zeros((0, _N_DISK))
    total = _bucket(rows, tri, origin, spacing, kc, nc, False, counts, empty_i, empty_i, empty_i, empty_f,
                    np.zeros((0, 6)))
    occupied = np.flatnonzero(counts)
    cell_index = np.full(nc**3, -1, dtype=np.int64)
    cell_index[occupied] = np.arange(len(occupied))
    start = np.zeros(len(occupied) + 1, dtype=np.int64)
    np.cumsum(counts[occupied], out=start[1:])
    entries = np.zeros(total, dtype=np.int64)
    disks = np.zeros((total, _N_DISK))
    boxes = np.zeros((len(occupied), 6))
    boxes[:, :3], boxes[:, 3:] = np.inf, -np.inf
    _bucket(rows, tri, origin, spacing, kc, nc, True, counts, cell_index, start[:-1].copy(), entries, disks, boxes)
    return cell_index, start, entries, disks, boxes


def search_offsets(radius_voxels: float, kc: int) -> tuple[IntArray, FloatArray]:
    """Cell offsets to visit, sorted by the lower bound [grid units] on their distance.

    The bound per axis is ``max(0, (|o| - 1) * kc + 1/2)``, the nearest any grid point of
    a cell can be to the cell ``o`` away (0 for the cell itself). Offsets whose bound is
    at or beyond ``radius_voxels`` are left out.
    """
    r = int(math.ceil((radius_voxels - 0.5) / kc)) + 1
    o = np.stack(np.meshgrid(*(np.arange(-r, r + 1),) * 3, indexing="ij"), axis=-1).reshape(-1, 3)
    per_axis = np.maximum(0.0, (np.abs(o) - 1) * kc + 0.5) * (o != 0)
    bound = np.sqrt(np.sum(per_axis**2, axis=1))
    keep = bound < radius_voxels
    o, bound = o[keep], bound[keep]
    order = np.lexsort((o[:, 2], o[:, 1], o[:, 0], bound))
    return np.ascontiguousarray(o[order]), bound[order]


@nb.njit(**_JIT)
def _search(ijk: IntArray, s0: int, s1: int, rows: FloatArray, cell_index: IntArray, start: IntArray,
            entries: IntArray, disks: FloatArray, boxes: FloatArray, offsets: IntArray, bounds: FloatArray, origin: FloatArray, spacing: float, kc: int, nc: int,
            radius: float, dist: FloatArray, face: IntArray, foot: FloatArray) -> None:
    """Nearest triangle within ``radius`` [m] of grid points ``ijk[s0:s1]`` (outputs in place)."""
    for p in range(s0, s1):
        gi, gj, gk = ijk[p, 0], ijk[p, 1], ijk[p, 2]
        px = origin[0] + spacing * gi
        py = origin[1] + spacing * gj
        pz = origin[2] + spacing * gk
        # Cell c covers [c * kc - 1/2, (c + 1) * kc - 1/2): for integers that is g // kc.
        ci, cj, ck = gi // kc, gj // kc, gk // kc
        best = radius
        best2 = radius * radius
        best_t = -1
        fx, fy, fz = px, py, pz
        if p > s0 and face[p - 1] >= 0:
            # Seed with the previous point's nearest triangle (usually a grid neighbour's):
            # a near-exact upper bound from the start lets the disk bounds prune at once.
            d2, qx, qy, qz = _closest(rows, face[p - 1], px, py, pz)
            if d2 < best2:
                best2, best_t, fx, fy, fz = d2, face[p - 1], qx, qy, qz
                best = math.sqrt(d2)
        for o in range(offsets.shape[0]):
            if bounds[o] * spacing >= best:
                break
            a, b, c = ci + offsets[o, 0], cj + offsets[o, 1], ck + offsets[o, 2]
            if a < 0 or a >= nc or b < 0 or b >= nc or c < 0 or c >= nc:
                continue
            cell = cell_index[(a * nc + b) * nc + c]
            if cell < 0:
                continue
            # This point's own distance to the triangles' box in that cell [grid units].
            da = max(0.0, boxes[cell, 0] - gi, gi - boxes[cell, 3])
            db = max(0.0, boxes[cell, 1] - gj, gj - boxes[cell, 4])
            dc = max(0.0, boxes[cell, 2] - gk, gk - boxes[cell, 5])
            if (da * da + db * db + dc * dc) * spacing * spacing >= best2:
                continue
            e0, e1 = start[cell], start[cell + 1]
            for e in range(e0, e1):
                # Lower bound from the triangle's bounding disk (centre c, normal n, radius
                # r, in the triangle's plane): with h = n.(p - c) and s the in-plane
                # offset, |p - T| >= sqrt(h^2 + max(0, s - r)^2). Cheapest tests first.
                sx, sy, sz = px - disks[e, 0], py - disks[e, 1], pz - disks[e, 2]
                r = disks[e, 6]
                reach = best + r
                dd = sx * sx + sy * sy + sz * sz
                if dd >= reach * reach:
                    continue
                h = sx * disks[e, 3] + sy * disks[e, 4] + sz * disks[e, 5]
                h2 = h * h
                cut = best2 * _PRUNE
                if h2 >= cut:
                    continue
                off = math.sqrt(max(dd - h2, 0.0)) - r
                if off > 0.0 and h2 + off * off >= cut:
                    continue
                t = entries[e]
                d2, qx, qy, qz = _closest(rows, t, px, py, pz)
                if d2 < best2:
                    best2, best_t, fx, fy, fz = d2, t, qx, qy, qz
                    best = math.sqrt(d2)
        dist[p] = math.sqrt(best2) if best_t >= 0 else np.inf
        face[p] = best_t
        foot[p, 0], foot[p, 1], foot[p, 2] = fx, fy, fz


def nearest_triangles(ijk: IntArray, rows: FloatArray, buckets: tuple[IntArray, IntArray, IntArray, FloatArray,
                      FloatArray], origin: FloatArray,
                      spacing: float, kc: int, nc: int, radius: float,
                      workers: int | None = None) -> tuple[FloatArray, IntArray, FloatArray]:
    """Exact distance from grid points to the nearest triangle, where it is below ``radius``.

    Parameters
    ----------
    ijk : (p, 3) int grid indices; rows : (f, 20) from :func:`triangle_rows`; buckets : the
    result of :func:`bucket_triangles`; origin : (3,) m; spacing : m; kc : grid points per cell
    edge; nc : cells per axis; radius : m; workers : threads (default: the CPUs this process
    may run on).

    Returns
    -------
    dist : (p,) [m], ``inf`` where no triangle is within ``radius``; face : (p,) int, -1
    there; foot : (p, 3) [m], the closest point on that face (the point itself if none).
    """
    ijk = np.ascontiguousarray(ijk, dtype=np.int64)
    p = len(ijk)
    dist = np.zeros(p)
    face = np.zeros(p, dtype=np.int64)
    foot = np.zeros((p, 3))
    offsets, bounds = search_offsets(radius / spacing, kc)
    origin = np.ascontiguousarray(origin, dtype=np.float64)

    def run(s: int) -> None:
        _search(ijk, s, min(s + _TASK_POINTS, p), rows, *buckets, offsets, bounds, origin, spacing, kc, nc,
                radius, dist, face, foot)

    run_chunks(run, p, _TASK_POINTS, workers)
    return dist, face, foot

"""Exact unsigned distances in the SDF band by a cell-bucketed triangle search (numba).

Private helpers of :mod:`sqgrasp.core.sdf`. Grid coordinates: grid point ``g = (i, j, k)``
lies at ``origin + spacing * g``. Cells are cubes of ``kc`` x ``kc`` x ``kc`` grid points:
cell ``c`` covers grid coordinates ``[c * kc - 1/2, (c + 1) * kc - 1/2)`` per axis, so with
``kc = 1`` every grid point is the centre of its own cell. Every triangle is listed in each
cell its axis-aligned box touches (large triangles only in the cells they can intersect),
and each occupied cell keeps the box of its triangles' parts inside it.

A point's search visits cells in increasing order of a lower bound on the distance from
any grid point of its own cell to that cell, and stops once that bound reaches the best
distance found (or the search radius). Every triangle nearer than the result has a
point in some visited cell, so the distance is *exact* wherever it is below the radius,
and the radius is a certified lower bound elsewhere. A cell is skipped when its box is
no nearer than the best; inside a cell each triangle is first rejected by its bounding
disk (centroid, normal, radius: ``|p - T| >= sqrt(h^2 + max(0, s - r)^2)`` with ``h`` the
height over the disk's plane and ``s`` the in-plane offset), so few pairs reach the exact
closest-point test (Ericson, Real-Time Collision Detection 5.1.5). The search starts
from the previous point's nearest triangle, usually a grid neighbour's: a near-exact
bound from the start makes the rejections bite at once.

Memory traffic is what costs on small machines, so the per-entry disks are float32 in
grid units, with margins that keep every rejection conservative (``_disk_slack``).

Each point's visiting order is fixed, chunks of points are fixed, and only a strictly
smaller distance replaces the best, so results are bit-for-bit the same for any number
of threads.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from ._jit import kernel
from ._sdf_triangles import run_chunks

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
#: The cell lists of :func:`bucket_triangles`: (cell_index, start, entries), one argument
#: for the kernels that walk them (numba takes the tuple as it is).
CellLists = tuple[NDArray[np.int32], IntArray, NDArray[np.int32]]
#: (cell lists, disks, boxes) of :func:`bucket_triangles`.
Buckets = tuple[CellLists, NDArray[np.float32], FloatArray]

# Per-entry disk: centre (3), unit normal (3), radius, all in grid units (float32).
_N_DISK = 7
# float32 rounding unit, and the relative margin the disks carry against it.
_EPS32 = 2.0**-24
_MARGIN = 2.0**-20
# Cells per axis at most (the dense cell index is (cells per axis)^3 int32).
_MAX_CELLS_PER_AXIS = 160
# Points per thread task: small enough to balance uneven work, large enough to amortise.
_TASK_POINTS = 4096


def cell_size(n: int) -> int:
    """Grid points per cell edge for an n^3 grid (1 up to 160 points per axis)."""
    return max(1, -(-n // _MAX_CELLS_PER_AXIS))


@kernel
def _closest(
    tri: FloatArray, t: int, px: float, py: float, pz: float
) -> tuple[float, float, float, float]:
    """Squared distance [m^2] from p to triangle t and the closest point (Ericson 5.1.5).

    The denominators are squared edge lengths or the Gram determinant of a
    non-degenerate triangle, never zero.
    """
    ax, ay, az = tri[t, 0, 0], tri[t, 0, 1], tri[t, 0, 2]
    abx, aby, abz = tri[t, 1, 0] - ax, tri[t, 1, 1] - ay, tri[t, 1, 2] - az
    acx, acy, acz = tri[t, 2, 0] - ax, tri[t, 2, 1] - ay, tri[t, 2, 2] - az
    apx, apy, apz = px - ax, py - ay, pz - az
    d1 = abx * apx + aby * apy + abz * apz
    d2 = acx * apx + acy * apy + acz * apz
    bpx, bpy, bpz = apx - abx, apy - aby, apz - abz
    d3 = abx * bpx + aby * bpy + abz * bpz
    d4 = acx * bpx + acy * bpy + acz * bpz
    cpx, cpy, cpz = apx - acx, apy - acy, apz - acz
    d5 = abx * cpx + aby * cpy + abz * cpz
    d6 = acx * cpx + acy * cpy + acz * cpz
    vc = d1 * d4 - d3 * d2
    vb = d5 * d2 - d1 * d6
    va = d3 * d6 - d5 * d4
    if d1 <= 0 and d2 <= 0:  # vertex a
        v, w = 0.0, 0.0
    elif d3 >= 0 and d4 <= d3:  # vertex b
        v, w = 1.0, 0.0
    elif vc <= 0 and d1 >= 0 and d3 <= 0:  # edge ab
        v, w = d1 / (d1 - d3), 0.0
    elif d6 >= 0 and d5 <= d6:  # vertex c
        v, w = 0.0, 1.0
    elif vb <= 0 and d2 >= 0 and d6 <= 0:  # edge ac
        v, w = 0.0, d2 / (d2 - d6)
    elif va <= 0 and d4 - d3 >= 0 and d5 - d6 >= 0:  # edge bc
        w = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        v = 1.0 - w
    else:  # interior
        den = 1.0 / (va + vb + vc)
        v, w = vb * den, vc * den
    qx = ax + v * abx + w * acx
    qy = ay + v * aby + w * acy
    qz = az + v * abz + w * acz
    dx, dy, dz = px - qx, py - qy, pz - qz
    return dx * dx + dy * dy + dz * dz, qx, qy, qz


@kernel
def _axis_box(
    tri: FloatArray, t: int, d: int, origin: FloatArray, spacing: float, kc: int, nc: int
) -> tuple[float, float, int, int]:
    """Triangle t's bounding interval along axis d [grid units] and the cells [c0, c1] it touches."""
    lo = (min(tri[t, 0, d], tri[t, 1, d], tri[t, 2, d]) - origin[d]) / spacing
    hi = (max(tri[t, 0, d], tri[t, 1, d], tri[t, 2, d]) - origin[d]) / spacing
    c0 = int(math.floor((lo + 0.5) / kc))
    c1 = int(math.floor((hi + 0.5) / kc))
    return lo, hi, min(max(c0, 0), nc - 1), min(max(c1, 0), nc - 1)


@kernel
def _touches(
    tri: FloatArray, t: int, ci: int, cj: int, ck: int, kc: int, origin: FloatArray, spacing: float
) -> bool:
    """Conservative: can triangle t intersect cell (ci, cj, ck)? (centre within the half-diagonal)."""
    h = kc * spacing
    cx = origin[0] + (ci * kc - 0.5) * spacing + 0.5 * h
    cy = origin[1] + (cj * kc - 0.5) * spacing + 0.5 * h
    cz = origin[2] + (ck * kc - 0.5) * spacing + 0.5 * h
    d2, _, _, _ = _closest(tri, t, cx, cy, cz)
    r = 0.5 * math.sqrt(3.0) * h * (1.0 + 1e-9)
    return d2 <= r * r


@kernel
def _disk(tri: FloatArray, t: int, origin: FloatArray, spacing: float, n: int) -> tuple[float, ...]:
    """Bounding disk of triangle t in grid units: centroid (3), unit normal (3), radius.

    The radius is widened by ``_MARGIN`` (relative, and times n absolute) so that after
    float32 rounding of the centre and radius every corner is still within it.
    """
    cx = ((tri[t, 0, 0] + tri[t, 1, 0] + tri[t, 2, 0]) / 3.0 - origin[0]) / spacing
    cy = ((tri[t, 0, 1] + tri[t, 1, 1] + tri[t, 2, 1]) / 3.0 - origin[1]) / spacing
    cz = ((tri[t, 0, 2] + tri[t, 1, 2] + tri[t, 2, 2]) / 3.0 - origin[2]) / spacing
    r2 = 0.0
    for i in range(3):
        ex = (tri[t, i, 0] - origin[0]) / spacing - cx
        ey = (tri[t, i, 1] - origin[1]) / spacing - cy
        ez = (tri[t, i, 2] - origin[2]) / spacing - cz
        r2 = max(r2, ex * ex + ey * ey + ez * ez)
    ux, uy, uz = (
        tri[t, 1, 0] - tri[t, 0, 0],
        tri[t, 1, 1] - tri[t, 0, 1],
        tri[t, 1, 2] - tri[t, 0, 2],
    )
    wx, wy, wz = (
        tri[t, 2, 0] - tri[t, 0, 0],
        tri[t, 2, 1] - tri[t, 0, 1],
        tri[t, 2, 2] - tri[t, 0, 2],
    )
    nx, ny, nz = uy * wz - uz * wy, uz * wx - ux * wz, ux * wy - uy * wx
    inv = 1.0 / math.sqrt(nx * nx + ny * ny + nz * nz)
    r = math.sqrt(r2) * (1.0 + _MARGIN) + _MARGIN * n
    return cx, cy, cz, nx * inv, ny * inv, nz * inv, r


@kernel
def _bucket(
    tri: FloatArray,
    origin: FloatArray,
    spacing: float,
    n: int,
    kc: int,
    nc: int,
    fill: bool,
    counts: NDArray[np.int32],
    cell_index: NDArray[np.int32],
    cursor: IntArray,
    entries: NDArray[np.int32],
    disks: NDArray[np.float32],
    boxes: FloatArray,
) -> int:
    """Count the cell entries of every triangle (fill=False: into ``counts`` per cell) or
    write them (fill=True): triangle index, its bounding disk, and the union of the
    entries' bounding boxes clipped to the cell, per occupied cell."""
    total = 0
    for t in range(tri.shape[0]):
        xlo, xhi, i0, i1 = _axis_box(tri, t, 0, origin, spacing, kc, nc)
        ylo, yhi, j0, j1 = _axis_box(tri, t, 1, origin, spacing, kc, nc)
        zlo, zhi, k0, k1 = _axis_box(tri, t, 2, origin, spacing, kc, nc)
        big = (i1 - i0 + 1) * (j1 - j0 + 1) * (k1 - k0 + 1) > 8
        if fill:
            disk = _disk(tri, t, origin, spacing, n)
        for ci in range(i0, i1 + 1):
            for cj in range(j0, j1 + 1):
                for ck in range(k0, k1 + 1):
                    if big and not _touches(tri, t, ci, cj, ck, kc, origin, spacing):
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
                        disks[e, i] = disk[i]
                    # The box, clipped to the cell and widened by a hair against rounding.
                    boxes[k, 0] = min(boxes[k, 0], max(xlo, ci * kc - 0.5) - 1e-9)
                    boxes[k, 1] = min(boxes[k, 1], max(ylo, cj * kc - 0.5) - 1e-9)
                    boxes[k, 2] = min(boxes[k, 2], max(zlo, ck * kc - 0.5) - 1e-9)
                    boxes[k, 3] = max(boxes[k, 3], min(xhi, (ci + 1) * kc - 0.5) + 1e-9)
                    boxes[k, 4] = max(boxes[k, 4], min(yhi, (cj + 1) * kc - 0.5) + 1e-9)
                    boxes[k, 5] = max(boxes[k, 5], min(zhi, (ck + 1) * kc - 0.5) + 1e-9)
    return total


def bucket_triangles(
    tri: FloatArray, origin: FloatArray, spacing: float, n: int, kc: int
) -> Buckets:
    """Lists of the triangles touching each cell (compressed over the occupied cells).

    Parameters
    ----------
    tri : (f, 3, 3) float, non-degenerate triangles [m]; origin : (3,) m; spacing : m;
    n : grid points per axis; kc : grid points per cell edge (:func:`cell_size`).

    Returns
    -------
    ((cell_index, start, entries), disks, boxes): the cell lists, then per entry and per cell.
    cell_index : (nc**3,) int32, the occupied-cell number of each cell (nc = ceil(n / kc)),
    -1 if empty; start : (k + 1,) int, entries : (m,) int32; occupied cell i holds
    ``entries[start[i]:start[i + 1]]`` (triangle indices, increasing); disks : (m, 7)
    float32, each entry's bounding disk (centre, unit normal, radius; grid units) in entry
    order, so a cell's rejection tests read consecutive memory; boxes : (k, 6) float,
    per occupied cell a box (lo, hi) [grid units] holding its triangles' parts in it.
    """
    nc = -(-n // kc)
    tri = np.ascontiguousarray(tri, dtype=np.float64)
    origin = np.ascontiguousarray(origin, dtype=np.float64)
    counts = np.zeros(nc**3, dtype=np.int32)
    none_i, none_e = np.zeros(0, dtype=np.int32), np.zeros(0, dtype=np.int64)
    total = _bucket(
        tri,
        origin,
        spacing,
        n,
        kc,
        nc,
        False,
        counts,
        none_i,
        none_e,
        none_i,
        np.zeros((0, _N_DISK), dtype=np.float32),
        np.zeros((0, 6)),
    )
    if total >= 2**31:
        raise MemoryError(f"SDF: {total} cell entries exceed the int32 index")
    occupied = np.flatnonzero(counts)
    cell_index = np.full(nc**3, -1, dtype=np.int32)
    cell_index[occupied] = np.arange(len(occupied), dtype=np.int32)
    start = np.zeros(len(occupied) + 1, dtype=np.int64)
    np.cumsum(counts[occupied], out=start[1:])
    entries = np.zeros(total, dtype=np.int32)
    disks = np.zeros((total, _N_DISK), dtype=np.float32)
    boxes = np.zeros((len(occupied), 6))
    boxes[:, :3], boxes[:, 3:] = np.inf, -np.inf
    _bucket(
        tri,
        origin,
        spacing,
        n,
        kc,
        nc,
        True,
        counts,
        cell_index,
        start[:-1].copy(),
        entries,
        disks,
        boxes,
    )
    return (cell_index, start, entries), disks, boxes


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


@kernel
def _disk_rejects(
    disks: NDArray[np.float32], e: int, gi: int, gj: int, gk: int, best_g: float, n: int
) -> bool:
    """Is entry e's triangle certainly no nearer than ``best_g`` [grid units] to grid point g?

    ``slack`` covers the float32 rounding of the normal (a triangle point may sit up to
    ``|dn| * r`` off the disk's plane, and ``|n| != 1`` scales h and s, which are below
    ``best_g + r`` once past the sphere test) and of the centre.
    """
    r = float(disks[e, 6])
    slack = 4.0 * _EPS32 * (r + best_g) + _MARGIN * n
    cut = best_g + slack
    sx, sy, sz = gi - float(disks[e, 0]), gj - float(disks[e, 1]), gk - float(disks[e, 2])
    dd = sx * sx + sy * sy + sz * sz
    reach = cut + r
    if dd >= reach * reach:  # bounding sphere
        return True
    h = sx * float(disks[e, 3]) + sy * float(disks[e, 4]) + sz * float(disks[e, 5])
    h2 = h * h
    cut2 = cut * cut
    if h2 >= cut2:  # the disk's plane
        return True
    off = math.sqrt(max(dd - h2, 0.0)) - r
    return off > 0.0 and h2 + off * off >= cut2


@kernel
def _search(
    ijk: IntArray,
    s0: int,
    s1: int,
    tri: FloatArray,
    cells: CellLists,
    disks: NDArray[np.float32],
    boxes: FloatArray,
    offsets: IntArray,
    bounds: FloatArray,
    origin: FloatArray,
    spacing: float,
    n: int,
    kc: int,
    nc: int,
    radius: float,
    dist: FloatArray,
    face: IntArray,
    foot: FloatArray,
) -> None:
    """Nearest triangle within ``radius`` [m] of grid points ``ijk[s0:s1]`` (outputs in place)."""
    cell_index, start, entries = cells
    for p in range(s0, s1):
        gi, gj, gk = ijk[p, 0], ijk[p, 1], ijk[p, 2]
        px = origin[0] + spacing * gi
        py = origin[1] + spacing * gj
        pz = origin[2] + spacing * gk
        # Cell c covers [c * kc - 1/2, (c + 1) * kc - 1/2): for integers that is g // kc.
        ci, cj, ck = gi // kc, gj // kc, gk // kc
        best2 = radius * radius
        best_t = -1
        fx, fy, fz = px, py, pz
        if p > s0 and face[p - 1] >= 0:
            # Seed with the previous point's nearest triangle (usually a grid neighbour's).
            d2, qx, qy, qz = _closest(tri, face[p - 1], px, py, pz)
            if d2 < best2:
                best2, best_t, fx, fy, fz = d2, face[p - 1], qx, qy, qz
        best_g = math.sqrt(best2) / spacing
        for o in range(offsets.shape[0]):
            if bounds[o] >= best_g:
                break
            a, b, c = ci + offsets[o, 0], cj + offsets[o, 1], ck + offsets[o, 2]
            if a < 0 or a >= nc or b < 0 or b >= nc or c < 0 or c >= nc:
                continue
            cell = cell_index[(a * nc + b) * nc + c]
            if cell < 0:
                continue
            # This point's own distance to the box of the cell's triangles [grid units].
            da = max(0.0, boxes[cell, 0] - gi, gi - boxes[cell, 3])
            db = max(0.0, boxes[cell, 1] - gj, gj - boxes[cell, 4])
            dc = max(0.0, boxes[cell, 2] - gk, gk - boxes[cell, 5])
            if da * da + db * db + dc * dc >= best_g * best_g:
                continue
            for e in range(start[cell], start[cell + 1]):
                if _disk_rejects(disks, e, gi, gj, gk, best_g, n):
                    continue
                t = entries[e]
                d2, qx, qy, qz = _closest(tri, t, px, py, pz)
                if d2 < best2:
                    best2, best_t, fx, fy, fz = d2, t, qx, qy, qz
                    best_g = math.sqrt(d2) / spacing
        dist[p] = math.sqrt(best2) if best_t >= 0 else np.inf
        face[p] = best_t
        foot[p, 0], foot[p, 1], foot[p, 2] = fx, fy, fz


def nearest_triangles(
    ijk: IntArray,
    tri: FloatArray,
    buckets: Buckets,
    origin: FloatArray,
    spacing: float,
    n: int,
    kc: int,
    radius: float,
    workers: int | None = None,
) -> tuple[FloatArray, IntArray, FloatArray]:
    """Exact distance from grid points to the nearest triangle, where it is below ``radius``.

    Parameters
    ----------
    ijk : (p, 3) int grid indices; tri : (f, 3, 3) float triangles [m]; buckets : the result
    of :func:`bucket_triangles` for them; origin : (3,) m; spacing : m; n : grid points
    per axis; kc : grid points per cell edge; radius : m; workers : threads (default: the
    CPUs this process may run on).

    Returns
    -------
    dist : (p,) [m], ``inf`` where no triangle is within ``radius``; face : (p,) int, -1
    there; foot : (p, 3) [m], the closest point on that face (the point itself if none).
    """
    ijk = np.ascontiguousarray(ijk, dtype=np.int64)
    tri = np.ascontiguousarray(tri, dtype=np.float64)
    origin = np.ascontiguousarray(origin, dtype=np.float64)
    nc = -(-n // kc)
    p = len(ijk)
    dist = np.zeros(p)
    face = np.zeros(p, dtype=np.int64)
    foot = np.zeros((p, 3))
    offsets, bounds = search_offsets(radius / spacing, kc)

    def run(s: int) -> None:
        _search(
            ijk,
            s,
            min(s + _TASK_POINTS, p),
            tri,
            *buckets,
            offsets,
            bounds,
            origin,
            spacing,
            n,
            kc,
            nc,
            radius,
            dist,
            face,
            foot,
        )

    run_chunks(run, p, _TASK_POINTS, workers)
    return dist, face, foot

"""How many triangles a short segment crosses (numba), for the SDF's thin-part signs.

Private helper of :mod:`sqgrasp.core._sdf_sign`. A grid point within half a voxel of the
surface with no certified neighbour takes its sign from a labelled grid point ``b`` a
little beyond its nearest face: the same label if the segment between them crosses the
surface an even number of times, the opposite if odd. Counting matters where the part or
gap is thinner than the probe distance: a point in the 4 mm gap of two boards meeting at
a crease, or just outside a 4 mm board, reaches its probe through the *whole* board (two
faces), which a rule of "one face, so the opposite label" got wrong (an A-frame sign had
570 such points marked inside).

The triangles come from the cell buckets of :mod:`._sdf_cells` (each triangle is listed
in every cell it touches); a crossing is counted once, in the cell holding the crossing
point. A crossing within ``_GRAZE`` (relative) of a triangle's edge, or a segment nearly
parallel to a crossed plane, is reported as *grazing*: the caller then tries another
probe, since an edge shared by two faces may be counted twice or not at all.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from ._jit import kernel
from ._sdf_cells import CellLists

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

_GRAZE = 1e-7  # barycentric margin (relative) within which a crossing counts as grazing


@kernel
def _crossing(
    tri: FloatArray,
    t: int,
    px: float,
    py: float,
    pz: float,
    dx: float,
    dy: float,
    dz: float,
) -> tuple[int, float]:
    """Does the segment p + s d, 0 < s < 1, cross triangle t (Moeller-Trumbore)?

    Returns (0 no, 1 yes, 2 grazing) and the segment parameter s of the crossing.
    """
    ax, ay, az = tri[t, 0, 0], tri[t, 0, 1], tri[t, 0, 2]
    e1x, e1y, e1z = tri[t, 1, 0] - ax, tri[t, 1, 1] - ay, tri[t, 1, 2] - az
    e2x, e2y, e2z = tri[t, 2, 0] - ax, tri[t, 2, 1] - ay, tri[t, 2, 2] - az
    hx, hy, hz = dy * e2z - dz * e2y, dz * e2x - dx * e2z, dx * e2y - dy * e2x
    det = e1x * hx + e1y * hy + e1z * hz
    # |det| = |d| |e1 x e2| |cos(angle of d to the normal)|
    nx, ny, nz = e1y * e2z - e1z * e2y, e1z * e2x - e1x * e2z, e1x * e2y - e1y * e2x
    scale = math.sqrt((dx * dx + dy * dy + dz * dz) * (nx * nx + ny * ny + nz * nz))
    if abs(det) <= 1e-9 * scale:
        # Parallel to the plane: a crossing is impossible unless the segment lies in it.
        sx, sy, sz = px - ax, py - ay, pz - az
        if abs(sx * nx + sy * ny + sz * nz) <= 1e-9 * scale:
            return 2, 0.0
        return 0, 0.0
    inv = 1.0 / det
    sx, sy, sz = px - ax, py - ay, pz - az
    u = (sx * hx + sy * hy + sz * hz) * inv
    if u < -_GRAZE or u > 1.0 + _GRAZE:
        return 0, 0.0
    qx, qy, qz = sy * e1z - sz * e1y, sz * e1x - sx * e1z, sx * e1y - sy * e1x
    v = (dx * qx + dy * qy + dz * qz) * inv
    if v < -_GRAZE or u + v > 1.0 + _GRAZE:
        return 0, 0.0
    s = (e2x * qx + e2y * qy + e2z * qz) * inv
    if s <= 0.0 or s >= 1.0:
        return 0, s
    if u < _GRAZE or v < _GRAZE or u + v > 1.0 - _GRAZE:
        return 2, s
    return 1, s


@kernel
def segment_crossings(
    a: FloatArray,
    b: FloatArray,
    tri: FloatArray,
    cells: CellLists,
    origin: FloatArray,
    spacing: float,
    n: int,
    kc: int,
) -> tuple[NDArray[np.int32], NDArray[np.bool_]]:
    """Crossings of the segments a[i] -> b[i] with the bucketed triangles.

    Parameters
    ----------
    a, b : (m, 3) float, segment ends [m]; tri : (f, 3, 3) float triangles [m];
    cells : (cell_index, start, entries), the cell lists of :func:`._sdf_cells.bucket_triangles`
    for ``tri`` on the grid (origin (3,) m, spacing m, n points per axis, kc points per
    cell edge).

    Returns
    -------
    count : (m,) int32, the triangles each segment crosses strictly between its ends;
    grazing : (m,) bool, True where a crossing was at an edge or in the triangle's plane
    (the count is then not to be trusted).
    """
    cell_index, start, entries = cells
    m = a.shape[0]
    nc = -(-n // kc)
    count = np.zeros(m, dtype=np.int32)
    grazing = np.zeros(m, dtype=np.bool_)
    lo = np.zeros(3, dtype=np.int64)
    hi = np.zeros(3, dtype=np.int64)
    for i in range(m):
        px, py, pz = a[i, 0], a[i, 1], a[i, 2]
        dx, dy, dz = b[i, 0] - px, b[i, 1] - py, b[i, 2] - pz
        for d in range(3):
            ga = (a[i, d] - origin[d]) / spacing
            gb = (b[i, d] - origin[d]) / spacing
            c0 = int(math.floor((min(ga, gb) + 0.5) / kc))
            c1 = int(math.floor((max(ga, gb) + 0.5) / kc))
            lo[d] = min(max(c0, 0), nc - 1)
            hi[d] = min(max(c1, 0), nc - 1)
        hits = 0
        for ci in range(lo[0], hi[0] + 1):
            for cj in range(lo[1], hi[1] + 1):
                for ck in range(lo[2], hi[2] + 1):
                    c = cell_index[(ci * nc + cj) * nc + ck]
                    if c < 0:
                        continue
                    for e in range(start[c], start[c + 1]):
                        kind, s = _crossing(tri, entries[e], px, py, pz, dx, dy, dz)
                        if kind == 0:
                            continue
                        if kind == 2:  # may be counted in no cell or several: flag it
                            grazing[i] = True
                            continue
                        # Count a crossing once: in the cell that holds its point.
                        x = px + s * dx
                        y = py + s * dy
                        z = pz + s * dz
                        hx = min(
                            max(int(math.floor(((x - origin[0]) / spacing + 0.5) / kc)), 0), nc - 1
                        )
                        hy = min(
                            max(int(math.floor(((y - origin[1]) / spacing + 0.5) / kc)), 0), nc - 1
                        )
                        hz = min(
                            max(int(math.floor(((z - origin[2]) / spacing + 0.5) / kc)), 0), nc - 1
                        )
                        if hx != ci or hy != cj or hz != ck:
                            continue
                        hits += 1
        count[i] = hits
    return count, grazing

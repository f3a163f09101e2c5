"""The previous distance stage of the SDF builder (k-d tree on face pieces), kept for comparison.

Private to :mod:`sqgrasp.core.sdf`; ``bench/bench_sdf.py`` times it against the cell
search of :mod:`._sdf_cells` (same signs stage, same grid). Method: faces are cut by
longest-edge bisection into pieces with edges <= one voxel, whose centroids are search
samples (every surface point within ``cover`` <= 0.66 voxel of one). Grid points that can be
within the band take the faces of their 8 nearest samples as candidates; faces that were
no candidate are at least ``d_8 - cover`` away, a certified lower bound ``lb``. Points with
``lb`` < 0.6 voxel then check every face with a sample within ``d + cover`` (exact); the
other band points try their 6 grid neighbours' nearest faces for two sweeps (upper bounds).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree

from ._sdf_triangles import (
    bisect_to_size,
    closest_in_ball,
    closest_on_candidates,
    triangle_table,
)

# Search samples: face pieces with edges <= this many voxels (covering radius <= 0.58 voxel).
SAMPLE_EDGE_VOXELS = 1.0
# Nearest samples whose faces give the first pass's distance.
K_NEAREST = 8
# Points whose lower bound is within this many voxels get exact distances (pass 2).
EXACT_VOXELS = 0.6


def kdtree_distances(
    tri: np.ndarray, origin: np.ndarray, spacing: float, n: int, band_voxels: float
) -> dict[str, Any]:
    """Unsigned distances on the grid points that can be within the band (the previous method).

    Arguments and result as :func:`sqgrasp.core.sdf.cell_distances`, except that ``dist`` is
    an upper bound where ``exact`` is False and ``lb`` is the k-d tree's lower bound.
    """
    trunc = float(band_voxels) * spacing
    table = triangle_table(tri, far=1e6 * spacing * n)
    pieces, parent = bisect_to_size(tri, SAMPLE_EDGE_VOXELS * spacing)
    samples = (pieces[:, 0] + pieces[:, 1] + pieces[:, 2]) / 3.0
    cover = float(
        np.sqrt(
            max(
                np.max(np.einsum("ij,ij->i", d, d))
                for d in (pieces[:, i] - samples for i in range(3))
            )
        )
    )
    # Grid points that can be within the band: a cube dilation of the sample voxels.
    ijk = np.clip(np.rint((samples - origin) / spacing).astype(np.int64), 0, n - 1)
    mark = np.zeros((n, n, n), dtype=np.uint8)
    mark[ijk[:, 0], ijk[:, 1], ijk[:, 2]] = 1
    radius = int(np.floor(band_voxels + cover / spacing + 0.5))
    near_mask = ndimage.maximum_filter(mark, size=2 * radius + 1, mode="constant")
    flat = np.flatnonzero(near_mask)
    points = origin + spacing * np.stack(np.unravel_index(flat, (n, n, n)), axis=1)
    tree = cKDTree(samples, balanced_tree=False, compact_nodes=False)
    bound = trunc + cover + 1e-9 * spacing
    dist, face, foot, lb = _search(tree, parent, table, points, bound, cover, K_NEAREST)
    exact = (lb >= dist) | (lb >= trunc)
    todo = np.flatnonzero(~exact & (lb < EXACT_VOXELS * spacing))
    if len(todo):
        # A face nearer than min(d, cap) has a sample within that + cover: the result is
        # exact where it is below the cap, and a lower bound >= cap elsewhere.
        cap = EXACT_VOXELS * spacing
        radius = np.minimum(dist[todo], cap) + cover + 1e-9 * spacing
        d2, f2, q2 = closest_in_ball(tree, parent, table, points[todo], radius)
        better = d2 < dist[todo]
        j = todo[better]
        dist[j], face[j], foot[j] = d2[better], f2[better], q2[better]
        lb[todo] = np.minimum(dist[todo], cap)
        exact[todo] = dist[todo] <= cap
    _sweep_neighbour_faces(flat, n, table, points, dist, face, foot, ~exact)
    normal = table.normals[np.minimum(face, table.n_faces - 1)]
    return {
        "flat": flat,
        "points": points,
        "dist": dist,
        "lb": lb,
        "exact": exact,
        "foot": foot,
        "normal": normal,
        "info": {"search_samples": int(len(samples))},
    }


def _search(
    tree: cKDTree,
    parent: np.ndarray,
    table: Any,
    points: np.ndarray,
    bound: float,
    cover: float,
    k: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Nearest face among the faces of the k nearest samples, and a lower bound on the distance.

    A face none of whose samples is among the k nearest has all its samples at least the
    k-th distance away (or beyond ``bound`` when fewer than k are within it), so all its
    points at least that minus ``cover``. The lower bound is the smaller of that and the
    distance found; where the two are equal the distance is exact.

    Returns
    -------
    dist (p,) [m], face (p,) int, foot (p, 3) [m], lb (p,) [m].
    """
    k = min(k, tree.n)
    dd, ii = tree.query(points, k=k, distance_upper_bound=bound, workers=-1)
    dd, ii = dd.reshape(len(points), k), ii.reshape(len(points), k)
    cand = np.where(ii < tree.n, parent[np.minimum(ii, tree.n - 1)], table.sentinel)
    dist, face, foot = closest_on_candidates(points, table, cand)
    kth = np.where(np.isfinite(dd[:, -1]), dd[:, -1], bound)
    if k == tree.n:  # every sample was a candidate: only faces beyond the bound were not
        kth = np.where(np.isfinite(dd[:, -1]), np.inf, bound)
    return dist, face, foot, np.minimum(dist, kth - cover)


def _sweep_neighbour_faces(
    flat: np.ndarray,
    n: int,
    table: Any,
    points: np.ndarray,
    dist: np.ndarray,
    face: np.ndarray,
    foot: np.ndarray,
    which: np.ndarray,
    sweeps: int = 2,
) -> None:
    """Let the ``which`` points also try their 6 grid neighbours' nearest faces (in place).

    ``flat`` (p,) are the points' flat grid indices (sorted), ``dist``, ``face``, ``foot``
    their current nearest-face results; neighbours outside ``flat`` offer nothing.
    """
    idx = np.flatnonzero(which)
    if not len(idx):
        return
    nbr = np.full((len(idx), 6), -1, dtype=np.int64)
    i, j, k = flat[idx] // (n * n), (flat[idx] // n) % n, flat[idx] % n
    col = 0
    for axis, c in enumerate((i, j, k)):
        for step in (-1, 1):
            ok = (c + step >= 0) & (c + step < n)
            g = flat[idx] + step * (n * n, n, 1)[axis]
            pos = np.searchsorted(flat, g)
            pos = np.minimum(pos, len(flat) - 1)
            nbr[:, col] = np.where(ok & (flat[pos] == g), pos, -1)
            col += 1
    for _ in range(sweeps):
        cand = np.where(nbr >= 0, face[np.maximum(nbr, 0)], table.sentinel)
        cand = np.concatenate([face[idx, None], cand], axis=1)
        d, f, q = closest_on_candidates(points[idx], table, cand)
        better = d < dist[idx]
        if not better.any():
            break
        j2 = idx[better]
        dist[j2], face[j2], foot[j2] = d[better], f[better], q[better]

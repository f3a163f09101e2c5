"""Truncated signed distance field of a triangle mesh on a regular grid.

``compute_sdf(mesh)`` samples a cubic grid fitted to the mesh: ``resolution`` points per
axis, centred on the bounding-box centre, side ``max_extent * (1 + 2 * padding)``, spacing
``side / (resolution - 1)``; sample ``(i, j, k)`` lies exactly at ``origin + spacing * (i,
j, k)`` and that is what the returned :class:`SDFGrid` stores (no 1% stretch as in the
reference's CSV header). Values are metres, negative inside, point-to-triangle distances
within the band ``|d| <= band_voxels * spacing`` and clipped to ``+-truncation =
+-band_voxels * spacing`` beyond it.

Method (fill + exact distance)
------------------------------
Winding and watertightness are never trusted: downloaded models are soups of intersecting,
open, inconsistently wound parts with double-sided duplicates, and NeRF marching-cubes
meshes have holes.

1. *Unsigned distance in the band.* Duplicate and zero-area faces are dropped. Faces are
   cut by longest-edge bisection into pieces with edges <= one voxel, whose centroids are
   search samples (every surface point is within ``cover`` <= 0.66 voxel of one). Grid
   points that can be within the band (a cube dilation of the sample voxels) take the
   faces of their 8 nearest samples (k-d tree) as candidates and get the exact distance
   to the nearest candidate (Ericson's closest point on a triangle). Faces that were no
   candidate are at least ``d_8 - cover`` away, a certified *lower bound* ``lb``. Points
   with ``lb`` < 0.6 voxel (where signs are decided) then check every face with a sample
   within ``d + cover``: their distance is exact. The other band points try their 6 grid
   neighbours' nearest faces for two sweeps (SDFGen's fast-sweeping idea); their values
   are upper bounds, ``info`` reports how many and the bound on their error.
2. *Inside/outside by certified segments* (:mod:`._sdf_sign`). The open ball of radius
   ``lb`` around a grid point holds no surface, so two grid points with ``lb_a + lb_b >
   |a - b|`` are joined by a segment that crosses nothing. Points with ``lb`` > half a
   voxel are 6-connected that way; components touching the grid border are exterior, the
   rest interior. Points nearer the surface take the label of a grid point within 2 voxels
   they have a certified segment to. So a closed surface cannot leak whatever its winding,
   a sheet is outside from both sides, a face buried inside another part is inside, and
   intersecting or nested parts need no special case.
3. *Holes.* At the coarser scale ``lb > 1.5 voxels`` a hole up to ~3 voxels across is
   closed; interior found there but exterior at the fine scale (a leak) is split off again
   by growing both labels through the leaked region at equal speed.
4. *Thin parts.* A near point with no certified neighbour is in a part (or gap) thinner
   than ~a voxel; it takes the opposite label of a labelled grid point just beyond its
   nearest face (one surface crossed): inside a thin plate, outside in a thin gap.

Limits
------
- Holes wider than ~3 voxels leak: the enclosed volume reads as outside.
- An exterior pocket wider than 3 voxels reached only through an opening narrower than ~3
  voxels reads as inside (indistinguishable from a hole at this resolution).
- Rule 4 is parity, not a certificate: an internal face of an intersecting soup inside a
  part thinner than ~a voxel flips the sign of the points next to it.

Accuracy (measured with ``bench/bench_sdf.py``): a 20,480-face icosphere (r = 0.3 m) at
48^3 against the analytic sphere: max |error| 0.0054 voxel over 26,960 band points (the
mesh's own chord error is ~0.003 voxel), no wrong sign on the whole grid. Against a
brute-force generalised winding number on the shared chairs at 100^3: every sign agrees
on grid points >= 1 voxel from the surface; within 1 voxel chair6 differs on 8 of 13,642
points and chair2 on ~700 of 20,108 (chair2 has inconsistently wound, intersecting parts
where the winding number itself is unreliable).
"""

from __future__ import annotations

import logging
import time
from typing import Any

import numpy as np
import trimesh
from scipy import ndimage
from scipy.spatial import cKDTree

from ._sdf_sign import free_states, near_signs
from ._sdf_triangles import (
    bisect_to_size,
    closest_in_ball,
    closest_on_candidates,
    triangle_table,
    unique_triangles,
)
from .errors import InvalidInput
from .sdf_grid import SDFGrid

log = logging.getLogger(__name__)

MIN_RESOLUTION, MAX_RESOLUTION = 8, 512
# Search samples: face pieces with edges <= this many voxels (covering radius <= 0.58 voxel).
SAMPLE_EDGE_VOXELS = 1.0
# Nearest samples whose faces give the first pass's distance.
K_NEAREST = 8
# Points whose lower bound is within this many voxels get exact distances (pass 2).
EXACT_VOXELS = 0.6
# Holes up to about twice this many voxels across are closed (see the module docstring).
HOLE_VOXELS = 1.5


def _check_args(mesh: trimesh.Trimesh, resolution: int, padding: float, band_voxels: float) -> None:
    if isinstance(resolution, bool) or not isinstance(resolution, (int, np.integer)):
        raise InvalidInput(f"SDF resolution must be an integer, got {resolution!r}")
    if not MIN_RESOLUTION <= int(resolution) <= MAX_RESOLUTION:
        raise InvalidInput(f"SDF resolution must be in [{MIN_RESOLUTION}, {MAX_RESOLUTION}], got {resolution}")
    if not (np.isfinite(padding) and 0.0 <= padding <= 10.0):
        raise InvalidInput(f"SDF padding must be in [0, 10] (fraction of the extent), got {padding!r}")
    if not (np.isfinite(band_voxels) and 1.0 <= band_voxels <= 50.0):
        raise InvalidInput(f"SDF band_voxels must be in [1, 50], got {band_voxels!r}")
    if mesh is None or len(getattr(mesh, "faces", ())) == 0 or len(getattr(mesh, "vertices", ())) == 0:
        raise InvalidInput("SDF of an empty mesh: it has no faces")
    if not np.all(np.isfinite(mesh.vertices)):
        raise InvalidInput("SDF of a mesh with non-finite vertices")


def grid_frame(bounds: np.ndarray, resolution: int, padding: float) -> tuple[np.ndarray, float]:
    """Origin (3,) [m] and spacing [m] of the cubic grid fitted to (2, 3) bounds [m]."""
    lo, hi = np.asarray(bounds[0], dtype=np.float64), np.asarray(bounds[1], dtype=np.float64)
    extent = float(np.max(hi - lo))
    if not extent > 0:
        raise InvalidInput(f"SDF of a mesh with zero extent (bounds {lo} .. {hi})")
    side = extent * (1.0 + 2.0 * padding)
    return 0.5 * (lo + hi) - 0.5 * side, side / (resolution - 1)


def compute_sdf(mesh: trimesh.Trimesh, resolution: int = 100, padding: float = 0.125,
                band_voxels: float = 3.0) -> SDFGrid:
    """Truncated signed distance field of a mesh (any winding, soups, holes up to ~3 voxels).

    Parameters
    ----------
    mesh : triangle mesh [m]; need not be watertight, consistently wound or one part.
    resolution : samples per axis, in [8, 512].
    padding : grid margin on each side as a fraction of the largest extent (0.125 gives a
        cube 1.25x the largest extent, like the reference).
    band_voxels : distance band and truncation, in voxels.

    Returns
    -------
    SDFGrid with values (resolution,) * 3 [m], negative inside, ``truncation =
    band_voxels * spacing``; ``info`` holds the method, seconds per stage, face counts, the
    certified fraction and error bound, and how the signs were decided.

    Raises
    ------
    InvalidInput for a bad resolution, padding or band, or an empty mesh.
    """
    _check_args(mesh, resolution, padding, band_voxels)
    n = int(resolution)
    t0, c0 = time.perf_counter(), time.process_time()
    seconds: dict[str, float] = {}
    cpu: dict[str, float] = {}

    def lap(name: str) -> None:
        nonlocal t0, c0
        t, c = time.perf_counter(), time.process_time()
        seconds[name], cpu[name] = t - t0, c - c0
        t0, c0 = t, c

    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    faces = np.asarray(mesh.faces, dtype=np.int64)
    origin, spacing = grid_frame(np.array([vertices.min(0), vertices.max(0)]), n, padding)
    trunc = float(band_voxels) * spacing
    tri = unique_triangles(vertices, faces, spacing * (n - 1))
    if len(tri) == 0:
        raise InvalidInput(f"SDF of a mesh whose {len(faces)} faces all have zero area")
    lap("unique")
    table = triangle_table(tri, far=1e6 * spacing * n)
    pieces, parent = bisect_to_size(tri, SAMPLE_EDGE_VOXELS * spacing)
    samples = (pieces[:, 0] + pieces[:, 1] + pieces[:, 2]) / 3.0
    cover = float(np.sqrt(max(np.max(np.einsum("ij,ij->i", d, d)) for d in (pieces[:, i] - samples for i in range(3)))))
    lap("prepare")

    # Grid points that can be within the band: a cube dilation of the sample voxels.
    ijk = np.clip(np.rint((samples - origin) / spacing).astype(np.int64), 0, n - 1)
    mark = np.zeros((n, n, n), dtype=np.uint8)
    mark[ijk[:, 0], ijk[:, 1], ijk[:, 2]] = 1
    radius = int(np.floor(band_voxels + cover / spacing + 0.5))
    near_mask = ndimage.maximum_filter(mark, size=2 * radius + 1, mode="constant")
    flat = np.flatnonzero(near_mask)
    points = origin + spacing * np.stack(np.unravel_index(flat, (n, n, n)), axis=1)
    lap("band")

    tree = cKDTree(samples, balanced_tree=False, compact_nodes=False)
    bound = trunc + cover + 1e-9 * spacing
    lap("tree")
    # Pass 1: the faces of the k nearest samples give a distance d and a lower bound lb.
    # Pass 2: points within EXACT_VOXELS of the surface (where signs are decided) check
    # every face with a sample within d + cover, which makes their distance exact.
    # Pass 3: two sweeps in which every other band point also tries its 6 neighbours'
    # nearest faces (the fast-sweeping idea of SDFGen), which removes most misses.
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
    lap("distance")

    lb_grid = np.full(n**3, np.inf)
    lb_grid[flat] = lb
    near = lb <= 0.5 * spacing * (1.0 + 1e-9)
    states, sign_counts = free_states(lb_grid, n, spacing, flat[near], HOLE_VOXELS)
    sign = states.reshape(-1)[flat]
    nsign, near_counts = near_signs(states, lb_grid, spacing, origin, flat[near], points[near], foot[near],
                                    table.normals[np.minimum(face[near], table.n_faces - 1)])
    sign[near] = nsign
    values = np.where(states.reshape(-1) == -1, -trunc, trunc)
    values[flat] = sign * np.minimum(dist, trunc)
    lap("sign")

    in_band = dist <= trunc
    uncertified = in_band & ~exact
    info: dict[str, Any] = {
        "method": "exact point-triangle distance in band (k-d tree on face pieces) + certified-segment fill sign",
        "seconds": {**seconds, "total": float(sum(seconds.values()))},
        "cpu_seconds": {**cpu, "total": float(sum(cpu.values()))},
        "faces": int(len(faces)),
        "unique_faces": int(len(tri)),
        "search_samples": int(len(samples)),
        "band_points": int(in_band.sum()),
        "searched_points": int(len(flat)),
        "uncertified_points": int(uncertified.sum()),
        "max_error_bound": float(np.max(dist[uncertified] - lb[uncertified], initial=0.0)),
        "near_points": int(near.sum()),
        "sign_decided": {**sign_counts, **near_counts},
        "interior_points": int(np.count_nonzero(values < 0)),
    }
    log.debug("compute_sdf %s", info)
    return SDFGrid(values=values.reshape(n, n, n), origin=origin, spacing=spacing, truncation=trunc, info=info)


def _search(tree: cKDTree, parent: np.ndarray, table: Any, points: np.ndarray, bound: float, cover: float,
            k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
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


def _sweep_neighbour_faces(flat: np.ndarray, n: int, table: Any, points: np.ndarray, dist: np.ndarray,
                           face: np.ndarray, foot: np.ndarray, which: np.ndarray, sweeps: int = 2) -> None:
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

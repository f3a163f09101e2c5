"""Truncated signed distance field of a triangle mesh on a regular grid.

``compute_sdf(mesh)`` samples a cubic grid fitted to the mesh: ``resolution`` points per
axis, centred on the bounding-box centre, side ``max_extent * (1 + 2 * padding)``, spacing
``side / (resolution - 1)``; sample ``(i, j, k)`` lies exactly at ``origin + spacing * (i,
j, k)`` and that is what the returned :class:`SDFGrid` stores (no 1% stretch as in the
reference's CSV header). Values are metres, negative inside, point-to-triangle distances
within the band ``|d| <= band_voxels * spacing`` and clipped to ``+-truncation =
+-band_voxels * spacing`` beyond it.

Method (fill + exact distance, winding-number fallback for large holes)
----------------------------------------------------------------------
Winding and watertightness are never trusted: downloaded models are soups of intersecting,
open, inconsistently wound parts with double-sided duplicates, and NeRF marching-cubes
meshes have holes.

1. *Unsigned distance in the band* (:mod:`._sdf_cells`, compiled with numba). Duplicate
   and zero-area faces are dropped (exact comparison of quantised corners). Every face is
   listed in the grid cells (one per grid point, or k^3 points above 160 per axis) its
   bounding box touches. Each grid point within reach of an occupied cell visits cells
   in increasing order of their distance, skips cells whose triangles' box is no nearer
   than the best face found, rejects most faces by a bounding disk before Ericson's exact
   closest point on a triangle, and stops when the next cell is farther than the best
   face or than the search radius ``max(band, 2.5)`` voxels. So every distance in the
   band is *exact* (not a bound), and ``lb = min(d, radius)`` is a certified lower bound
   everywhere. Threads share fixed chunks of points; the result does not depend on their
   number. (The previous k-d tree stage, :mod:`._sdf_kdtree`, whose values beyond 0.6
   voxel were partly upper bounds, is kept for ``bench/bench_sdf.py`` to compare against.)
2. *Inside/outside by certified segments* (:mod:`._sdf_sign`). The open ball of radius
   ``lb`` around a grid point holds no surface, so two grid points with ``lb_a + lb_b >
   |a - b|`` are joined by a segment that crosses nothing. Points with ``lb`` > half a
   voxel are 6-connected that way; components touching the grid border are exterior, the
   rest interior. Points nearer the surface take the label of a grid point within 2 voxels
   they have a certified segment to. So a closed surface cannot leak whatever its winding,
   a sheet is outside from both sides, a face buried inside another part is inside, and
   intersecting or nested parts need no special case.
3. *Small holes.* At the coarser scale ``lb > 1.5 voxels`` a hole up to ~3 voxels across
   is closed; interior found there but exterior at the fine scale (a leak) is split off
   again by growing both labels through the leaked region at equal speed.
4. *Large holes and open boundaries: generalised winding number fallback*
   (:mod:`._sdf_winding`). A wider hole, or a NeRF mesh of an object on the ground with no
   bottom at all, lets the fill reach the whole inside. The winding number ``w`` (signed
   solid angle of the faces over 4 pi) is 1 inside a closed surface, 0 outside, and
   harmonic across a hole (~1/2 on the missing patch), so ``|w| >= 1/2`` closes the hole
   about where the missing faces would be; ``|w|`` rather than ``w`` because the winding
   of a part may be inward. It is evaluated fast (Barnes-Hut over a dense octree of
   the faces, first-order dipoles with beta = 2, as in Barill et al. 2018, numba), and only
   where needed: *candidates* are exterior points inside the mesh's bounding box that
   see the grid border along at most 2 of the 6 axis directions through surface-free grid
   points (an interior reached through one opening sees out about one way; the real
   exterior mostly three or more ways). ``w`` at the candidates on a checkerboard decides
   whether anything leaked (some ``|w| >= 0.6``); only then are all candidates evaluated
   and the 6-connected groups with ``|w| >= 1/2`` holding such a probe become interior.
   The fill keeps every sign where it did not leak, so intersecting, inconsistently
   wound soups (where a plain winding number is wrong inside overlaps of parts wound
   oppositely) keep their signs: on the shared chairs the exterior's ``|w|`` stays below
   0.17, no probe leaks, and no sign changes.
5. *Thin parts.* A near point with no certified neighbour is in a part (or gap) thinner
   than ~a voxel; it takes the label of a labelled grid point just beyond its nearest
   face, flipped once per triangle the segment between them crosses (exact segment-
   triangle tests, ``_sdf_crossings``): inside a thin plate, outside in a thin gap, and
   outside just beside a plate thinner than the probe distance, which the segment crosses
   whole. (Taking "one face crossed, so the opposite label" put the 4 mm gap at the crease
   of an A-frame sign's boards, and grid points within 0.1 mm outside its boards, inside:
   572 wrong points, and a spurious SQ in the crease.)

Limits
------
- A leaked region is recovered only through the winding number: where overlapping parts
  of a soup are wound oppositely *and* leak, ``|w|`` can cancel to ~0 there and the region
  stays outside; a leaked region whose points all see out along 3 or more axis directions
  (e.g. a box missing three faces around a corner) is not a candidate and stays outside
  (both are ambiguous shapes anyway).
- The closure of a hole follows ``|w| = 1/2``: a smooth cap over the opening, not the
  missing surface itself (flat for a planar opening such as an open box bottom; a
  curved opening, a sphere's cap, is closed flatter than the sphere).
- An exterior pocket wider than 3 voxels reached only through an opening narrower than ~3
  voxels reads as inside (indistinguishable from a hole at this resolution).
- Rule 5 is parity, not a certificate: an internal face of an intersecting soup inside a
  part thinner than ~a voxel flips the sign of the points next to it.

Holes (measured by ``tests/unit/core/test_sdf.py`` and ``bench/bench_sdf.py``; occupancy
IoU against the true solid): a box (0.6 x 0.4 x 0.5 m) with its bottom removed at 64^3:
1.0 (0.0 by the fill alone); the box with a hole 6 voxels across in its top: 1.0; the
sphere with a cap 6 / 16 / 24 voxels across removed: 0.9996 / 0.998 / 0.988; the
NeRF-like degraded box (``evaluation.degrade``, hole radius 3 voxels) at 100^3: 0.983
(was 0.0008), and with its bottom cut away: 0.983; chair2 with the faces within 10 cm of
its centre removed: 0.949 against the intact chair's SDF (0.658 by the fill alone).
Cost: candidates and probes on every mesh (50-150 ms at 100^3 on 2 cores: chair6, chair2,
the 657k-face chair), the full evaluation only on leaking meshes.

Accuracy (measured with ``bench/bench_sdf.py``): a 20,480-face icosphere (r = 0.3 m) at
48^3 against the analytic sphere: max |error| 0.0054 voxel over 26,960 band points (the
mesh's own chord error is ~0.003 voxel), no wrong sign on the whole grid. Against a
brute-force generalised winding number (of the distinct faces) on the shared chairs at
100^3: every sign agrees on grid points >= 1 voxel from the surface (all band points and
30,000 random others checked); within 1 voxel chair6 agrees on all 13,642 points and chair2
differs on 354 of 20,108 (chair2 has inconsistently wound, intersecting parts where the
winding number itself is unreliable; the previous k-d tree stage, whose weaker lower
bounds left more points to the parity rule, differed on 8 and 692).
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import trimesh
from scipy import ndimage

from ._sdf_cells import bucket_triangles, cell_size, nearest_triangles
from ._sdf_crossings import segment_crossings
from ._sdf_orient import orient_consistently
from ._sdf_sign import EXTERIOR, INTERIOR, UNKNOWN, free_states, near_signs
from ._sdf_triangles import unique_triangles
from ._sdf_winding import WindingTree, grid_winding_tree, leaked_interior, winding_numbers
from .constants import DEFAULT_RESOLUTION
from .errors import InvalidInput
from .sdf_grid import SDFGrid

log = logging.getLogger(__name__)

MIN_RESOLUTION, MAX_RESOLUTION = 8, 512
# Holes up to about twice this many voxels across are closed (see the module docstring).
HOLE_VOXELS = 1.5
# Distances are searched to at least this many voxels whatever the band: the sign stage's
# certificates need lower bounds up to ~2.3 voxels (segments to grid points 2 voxels away).
MIN_SEARCH_VOXELS = 2.5

Distances = Callable[[np.ndarray, np.ndarray, float, int, float], dict[str, Any]]


def _check_args(mesh: trimesh.Trimesh, resolution: int, padding: float, band_voxels: float) -> None:
    if isinstance(resolution, bool) or not isinstance(resolution, (int, np.integer)):
        raise InvalidInput(f"SDF resolution must be an integer, got {resolution!r}")
    if not MIN_RESOLUTION <= int(resolution) <= MAX_RESOLUTION:
        raise InvalidInput(
            f"SDF resolution must be in [{MIN_RESOLUTION}, {MAX_RESOLUTION}], got {resolution}"
        )
    if not (np.isfinite(padding) and 0.0 <= padding <= 10.0):
        raise InvalidInput(
            f"SDF padding must be in [0, 10] (fraction of the extent), got {padding!r}"
        )
    if not (np.isfinite(band_voxels) and 1.0 <= band_voxels <= 50.0):
        raise InvalidInput(f"SDF band_voxels must be in [1, 50], got {band_voxels!r}")
    if (
        mesh is None
        or len(getattr(mesh, "faces", ())) == 0
        or len(getattr(mesh, "vertices", ())) == 0
    ):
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


def compute_sdf(
    mesh: trimesh.Trimesh,
    resolution: int = DEFAULT_RESOLUTION,
    padding: float = 0.125,
    band_voxels: float = 3.0,
    sign_hint: SDFGrid | None = None,
) -> SDFGrid:
    """Truncated signed distance field of a mesh (any winding, soups, holes, open boundaries).

    Parameters
    ----------
    mesh : triangle mesh [m]; need not be watertight, consistently wound or one part.
    resolution : samples per axis, in [8, 512].
    padding : grid margin on each side as a fraction of the largest extent (0.125 gives a
        cube 1.25x the largest extent, like the reference).
    band_voxels : distance band and truncation, in voxels.
    sign_hint : a coarser SDF of the same mesh and padding (the same cube). Grid points it
        puts clearly off the surface (:func:`hinted_states`) take its sign, and only the
        rest go through the flood fill's leak test: an open thin-walled object's cavity
        (millions of winding numbers at 256^3) is then skipped. Exact as far as the hint's
        signs are: those points lie more than 0.77 of its voxels from the surface.

    Returns
    -------
    SDFGrid with values (resolution,) * 3 [m], negative inside, ``truncation =
    band_voxels * spacing``; ``info`` holds the method, seconds per stage, face counts, the
    certified fraction and error bound, and how the signs were decided.

    Raises
    ------
    InvalidInput for a bad resolution, padding or band, or an empty mesh.
    """
    return build_sdf(mesh, resolution, padding, band_voxels, cell_distances, sign_hint=sign_hint)


# A point whose trilinear hint value is beyond this many hint voxels is clearly off the
# surface: the SDF is 1-Lipschitz, so the true distance there exceeds it less the farthest
# cell corner, (HINT_VOXELS - sqrt(3)) = 0.77 hint voxels, and all 8 corners share a sign.
# Below the hint's truncation (3 voxels), so saturated values still count.
HINT_VOXELS = 2.5


def hinted_states(hint: SDFGrid, origin: np.ndarray, spacing: float, n: int) -> np.ndarray:
    """(n, n, n) int8: EXTERIOR / INTERIOR where ``hint`` (trilinear) is beyond
    ``HINT_VOXELS`` of its voxels outside / inside, 0 elsewhere, on the grid ``origin +
    spacing * (i, j, k)`` [m]. Interpolated axis by axis (the same trilinear value as at
    each point, without an (n^3, 3) array of points); float32 is ample for a threshold."""
    if HINT_VOXELS * hint.spacing >= hint.truncation:
        raise InvalidInput(
            f"sign hint truncated at {hint.truncation / hint.spacing:g} voxels; "
            f"needs more than {HINT_VOXELS:g}"
        )
    lo, hi = origin, origin + spacing * (n - 1)
    tol = 1e-6 * hint.spacing
    if np.any(lo < hint.origin - tol) or np.any(hi > hint.upper() + tol):
        raise InvalidInput("sign hint does not cover the grid (another mesh or padding?)")
    v = np.asarray(hint.values, dtype=np.float32)
    for axis in range(3):
        x = (origin[axis] + spacing * np.arange(n) - hint.origin[axis]) / hint.spacing
        x = np.clip(x, 0.0, v.shape[axis] - 1.0)
        i0 = np.minimum(np.floor(x).astype(np.int64), v.shape[axis] - 2)
        w = (x - i0).astype(np.float32)
        shape = [1, 1, 1]
        shape[axis] = n
        a, b = np.take(v, i0, axis=axis), np.take(v, i0 + 1, axis=axis)
        v = a + (b - a) * w.reshape(shape)
    margin = np.float32(HINT_VOXELS * hint.spacing)
    out = np.zeros(v.shape, dtype=np.int8)
    out[v > margin] = EXTERIOR
    out[v < -margin] = INTERIOR
    return out


def build_sdf(
    mesh: trimesh.Trimesh,
    resolution: int,
    padding: float,
    band_voxels: float,
    distances: Distances,
    winding: bool = True,
    sign_hint: SDFGrid | None = None,
) -> SDFGrid:
    """:func:`compute_sdf` with a chosen unsigned-distance stage.

    ``distances(tri, origin, spacing, n, band_voxels)`` gets the (f, 3, 3) distinct
    triangles [m] and the grid and returns the dict described in
    :func:`cell_distances`; ``bench/bench_sdf.py`` passes the previous k-d tree stage
    (:func:`._sdf_kdtree.kdtree_distances`) to compare against. ``winding=False`` skips
    the winding-number fallback (step 4), for the bench's fill-only baseline.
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
    res = distances(tri, origin, spacing, n, float(band_voxels))
    flat, points, dist, lb, exact, foot = (
        res[k] for k in ("flat", "points", "dist", "lb", "exact", "foot")
    )
    lap("distance")

    lb_grid = np.full(n**3, np.inf)
    lb_grid[flat] = lb
    near_grid = lb_grid <= 0.5 * spacing * (1.0 + 1e-9)
    near = near_grid[flat]
    states, sign_counts = free_states(lb_grid, n, spacing, flat[near], HOLE_VOXELS)
    hinted = None if sign_hint is None else hinted_states(sign_hint, origin, spacing, n)
    unsure = (hinted == 0) if hinted is not None else True
    box = (
        np.ceil((vertices.min(0) - origin) / spacing).astype(np.int64),
        np.floor((vertices.max(0) - origin) / spacing).astype(np.int64),
    )
    winding_counts: dict[str, int] = {}
    wound = tri  # the triangles the winding number is taken of (consistently wound if needed)
    trees: dict[int, WindingTree] = {}

    def tree_of(t: np.ndarray) -> WindingTree:  # built once per triangle set, when needed
        if id(t) not in trees:
            trees[id(t)] = grid_winding_tree(t, origin, spacing, n)
        return trees[id(t)]

    if winding:
        candidates, blocked = (states == EXTERIOR) & unsure, near_grid.reshape(n, n, n)

        def leaked_of(t: np.ndarray) -> tuple[np.ndarray, dict[str, int]]:
            return leaked_interior(candidates, blocked, t, origin, spacing, box, tree_of)

        leaked, winding_counts = leaked_of(tri)
        if winding_counts.get("winding_leaks", 0) > 0:
            # A leak may be flipped faces (a soup), not a hole: the winding number is
            # only meaningful on consistently wound patches (``_sdf_orient``).
            oriented, flipped = orient_consistently(tri, spacing * (n - 1))
            winding_counts["winding_faces_flipped"] = flipped
            if flipped:
                wound = oriented
                leaked, counts = leaked_of(oriented)
                winding_counts.update(counts)
        states[leaked] = INTERIOR
    if hinted is not None:
        # Only free points: the hint's clear points lie over a fine voxel off the surface.
        take = (hinted != 0) & (states != UNKNOWN)
        winding_counts["hint_sign_points"] = int(np.count_nonzero(take))
        winding_counts["hint_sign_changed"] = int(np.count_nonzero(states[take] != hinted[take]))
        states[take] = hinted[take]
    lap("winding")
    sign = states.reshape(-1)[flat]
    kc = cell_size(n)
    cells = res.get("buckets") or bucket_triangles(tri, origin, spacing, n, kc)[0]

    def crossings(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return segment_crossings(a, b, tri, cells, origin, spacing, n, kc)

    def winding_at(p: np.ndarray) -> np.ndarray:
        return np.abs(winding_numbers(tree_of(wound), p))

    nsign, near_counts = near_signs(
        states,
        lb_grid,
        spacing,
        origin,
        flat[near],
        points[near],
        foot[near],
        res["normal"][near],
        crossings,
        winding_at,
    )
    sign[near] = nsign
    values = np.where(states.reshape(-1) == -1, -trunc, trunc)
    values[flat] = sign * np.minimum(dist, trunc)
    lap("sign")

    in_band = dist <= trunc
    uncertified = in_band & ~exact
    info: dict[str, Any] = {
        "method": res["info"].get("method", "exact point-triangle distance in band")
        + " + certified-segment fill sign",
        "seconds": {**seconds, "total": float(sum(seconds.values()))},
        "cpu_seconds": {**cpu, "total": float(sum(cpu.values()))},
        "faces": int(len(faces)),
        "unique_faces": int(len(tri)),
        **{k: v for k, v in res["info"].items() if k != "method"},
        "band_points": int(in_band.sum()),
        "searched_points": int(len(flat)),
        "uncertified_points": int(uncertified.sum()),
        "max_error_bound": float(np.max(dist[uncertified] - lb[uncertified], initial=0.0)),
        "near_points": int(near.sum()),
        "sign_decided": {**sign_counts, **winding_counts, **near_counts},
        "interior_points": int(np.count_nonzero(values < 0)),
    }
    log.debug("compute_sdf %s", info)
    return SDFGrid(
        values=values.reshape(n, n, n), origin=origin, spacing=spacing, truncation=trunc, info=info
    )


def cell_distances(
    tri: np.ndarray, origin: np.ndarray, spacing: float, n: int, band_voxels: float
) -> dict[str, Any]:
    """Exact unsigned distances on every grid point within the search radius of the surface.

    The search radius is ``max(band_voxels, MIN_SEARCH_VOXELS)`` voxels; the grid points
    searched are those whose cell is within that reach of a cell holding a triangle (the
    others are farther, ``lb = inf``).

    Parameters
    ----------
    tri : (f, 3, 3) distinct non-degenerate triangles [m]; origin : (3,) m; spacing : m;
    n : grid points per axis; band_voxels : band [voxels].

    Returns
    -------
    dict with ``flat`` (p,) sorted flat grid indices, ``points`` (p, 3) [m], ``dist`` (p,)
    [m] (exact below the radius, ``inf`` beyond), ``lb`` (p,) [m] = min(dist, radius),
    ``exact`` (p,) bool (all True), ``foot`` (p, 3) [m] the nearest surface points,
    ``normal`` (p, 3) unit normals of the nearest faces (any orientation), ``buckets`` the
    cell lists (cell_index, start, entries) of :func:`._sdf_cells.bucket_triangles`,
    ``info`` counts.
    """
    radius_vox = max(float(band_voxels), MIN_SEARCH_VOXELS)
    radius = radius_vox * spacing * (1.0 + 1e-12)
    kc = cell_size(n)
    nc = -(-n // kc)
    buckets = bucket_triangles(tri, origin, spacing, n, kc)
    # Grid points that can have a triangle within the radius: cells within reach of an
    # occupied cell (the offset bound (|o| - 1) * kc + 1/2 of _sdf_cells must be < radius).
    reach = int(math.ceil((radius_vox - 0.5) / kc))
    occupied = (buckets[0][0] >= 0).reshape(nc, nc, nc)
    cells = ndimage.maximum_filter(occupied.view(np.uint8), size=2 * reach + 1, mode="constant")
    if kc > 1:
        cells = np.repeat(np.repeat(np.repeat(cells, kc, 0), kc, 1), kc, 2)[:n, :n, :n]
    flat = np.flatnonzero(cells)
    ijk = np.stack(np.unravel_index(flat, (n, n, n)), axis=1)
    dist, face, foot = nearest_triangles(ijk, tri, buckets, origin, spacing, n, kc, radius)
    t = tri[np.maximum(face, 0)]
    normal = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    return {
        "flat": flat,
        "points": origin + spacing * ijk,
        "dist": dist,
        "lb": np.minimum(dist, radius),
        "exact": np.ones(len(flat), dtype=bool),
        "foot": foot,
        "normal": normal,
        "buckets": buckets[0],  # reused by the sign stage's segment crossings
        "info": {
            "method": "exact point-triangle distance in band (cell-bucketed triangle search)",
            "cell_entries": int(len(buckets[0][2])),
            "grid_points_per_cell_edge": kc,
        },
    }

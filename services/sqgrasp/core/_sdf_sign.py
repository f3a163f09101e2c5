"""Inside/outside for the SDF builder without trusting winding or watertightness.

Private helpers of :mod:`sqgrasp.core.sdf`. Everything here works on lower bounds ``lb``
of the unsigned distance at the grid points [m]. The one fact used throughout: the open
ball of radius ``lb[a]`` around grid point ``a`` holds no surface, so a straight segment
from ``a`` to ``b`` with ``lb[a] + lb[b] > |a - b|`` crosses no surface and ``a``, ``b``
are on the same side of everything. Labels built only from such certified segments cannot
leak through a closed surface, whatever its winding, and need no special case for
intersecting, nested or duplicated parts.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components, dijkstra

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
States = NDArray[np.int8]
Crossings = Callable[[FloatArray, FloatArray], tuple[NDArray[np.int32], NDArray[np.bool_]]]

EXTERIOR, UNKNOWN, INTERIOR = np.int8(1), np.int8(0), np.int8(-1)

# Relative margin on every certificate: distances are exact to ~1e-16 relative, and a
# surface exactly half-way between two grid points must not count as "not crossed".
_MARGIN = 1.0 + 1e-9
_SIX = ndimage.generate_binary_structure(3, 1)
# Probe distances beyond the nearest surface point for the crossings rule [voxels].
_CROSS_PROBES = (0.75, 1.25, 1.75, 2.5)
# Certificates for near points are looked for among grid points within this many voxels.
_CERTIFY_RADIUS = 2


def _neighbour(
    flat: IntArray, n: int, offset: tuple[int, int, int]
) -> tuple[IntArray, NDArray[np.bool_]]:
    """Flat index of ``flat + offset`` on an (n, n, n) C-order grid, and whether it is on the grid."""
    i, j, k = flat // (n * n), (flat // n) % n, flat % n
    a, b, c = i + offset[0], j + offset[1], k + offset[2]
    ok = (a >= 0) & (a < n) & (b >= 0) & (b < n) & (c >= 0) & (c < n)
    return (a * n + b) * n + c, ok


def _border_labels(labels: NDArray[np.integer]) -> NDArray[np.integer]:
    """The distinct labels on the six faces of an (n, n, n) label grid."""
    return np.unique(
        np.concatenate(
            [
                labels[0].ravel(),
                labels[-1].ravel(),
                labels[:, 0].ravel(),
                labels[:, -1].ravel(),
                labels[:, :, 0].ravel(),
                labels[:, :, -1].ravel(),
            ]
        )
    )


def free_states(
    lb: FloatArray, n: int, spacing: float, near: IntArray, hole_voxels: float
) -> tuple[States, dict[str, int]]:
    """EXTERIOR / INTERIOR for grid points farther than half a voxel from the surface.

    1. Free points (``lb > spacing / 2``) are 6-connected by certified unit segments;
       ``ndimage.label`` finds the components. A near point ``a`` with two free
       6-neighbours ``b``, ``c`` and ``lb[a] + lb[b] > spacing`` (and the same for c)
       certifies a path b - a - c, so such components are merged.
    2. Components touching the grid border are exterior, the others interior.
    3. Hole closing: a hole in the surface wider than a voxel connects the inside with
       the exterior. At the coarser scale ``lb > hole_voxels * spacing`` such a hole is
       closed; where that scale has interior points that step 2 called exterior, the
       exterior component is re-split by growing both scales' labels through it at equal
       speed (a geodesic Voronoi split), so the hole is closed about where it narrows.

    Parameters
    ----------
    lb : (n**3,) float, lower bounds of the unsigned distance [m] (C order).
    n : grid points per axis; spacing : m.
    near : (p,) int, flat indices of the grid points with ``lb <= spacing / 2``.
    hole_voxels : coarse scale of step 3 [voxels].

    Returns
    -------
    states : (n, n, n) int8, EXTERIOR / INTERIOR on free points, UNKNOWN on near points;
    counts : merges and the grid points re-labelled by hole closing.
    """
    free = (lb > 0.5 * spacing * _MARGIN).reshape(n, n, n)
    labels, n_lab = ndimage.label(free, structure=_SIX)
    flat_labels = labels.ravel()
    # Step 1: components bridged by a near point.
    rows, cols = [], []
    for axis in range(3):
        for step in (-1, 1):
            off = [0, 0, 0]
            off[axis] = step
            b, ok = _neighbour(near, n, (off[0], off[1], off[2]))
            b = np.where(ok, b, 0)
            hit = ok & (flat_labels[b] > 0) & (lb[near] + lb[b] > spacing * _MARGIN)
            rows.append(near[hit])
            cols.append(flat_labels[b[hit]])
    a_idx, lab = np.concatenate(rows), np.concatenate(cols)
    order = np.lexsort((lab, a_idx))
    a_idx, lab = a_idx[order], lab[order]
    same = (a_idx[1:] == a_idx[:-1]) & (lab[1:] != lab[:-1])
    merges = int(same.sum())
    if merges:
        graph = coo_matrix(
            (np.ones(merges), (lab[:-1][same], lab[1:][same])), shape=(n_lab + 1, n_lab + 1)
        )
        _, comp = connected_components(graph, directed=False)
        relabel = comp.astype(np.int64) + 1
        relabel[0] = 0  # label 0 (not free) has no edges, so its component is its own
        labels = relabel[labels]
        n_lab = int(relabel.max())
    # Step 2.
    lut = np.full(n_lab + 1, INTERIOR, dtype=np.int8)
    lut[_border_labels(labels)] = EXTERIOR
    lut[0] = UNKNOWN
    states = lut[labels]
    # Step 3.
    closed = _close_holes(states, (lb > hole_voxels * spacing * _MARGIN).reshape(n, n, n))
    return states, {"bridged_components": merges, "hole_closed_points": closed}


def _close_holes(states: States, coarse_free: NDArray[np.bool_]) -> int:
    """Re-split the fine exterior where the coarse scale finds an inside (in place)."""
    labels, n_lab = ndimage.label(coarse_free, structure=_SIX)
    if n_lab == 0:
        return 0
    outer = np.zeros(n_lab + 1, dtype=bool)
    outer[_border_labels(labels)] = True
    outer[0] = False
    coarse_out = outer[labels]
    leaked = coarse_free & ~coarse_out & (states == EXTERIOR)
    if not leaked.any():
        return 0
    region = states == EXTERIOR
    todo = region & ~coarse_out & ~leaked
    flip = leaked | _nearer_to_inside(todo, coarse_out, leaked)
    states[flip] = INTERIOR
    return int(flip.sum())


def _nearer_to_inside(
    todo: NDArray[np.bool_], outside: NDArray[np.bool_], inside: NDArray[np.bool_]
) -> NDArray[np.bool_]:
    """The points of ``todo`` whose 6-step geodesic distance through ``todo`` is strictly
    smaller from ``inside`` than from ``outside`` (a tie goes outside).

    This is both labels growing one 6-step per round through ``todo`` at equal speed (a
    point reached by both in the same round stays outside): the shortest path to a point
    won by one label runs through points that label also wins. Computed as two
    multi-source shortest paths on the graph of ``todo``'s points and the seeds next to
    them (seeds only start paths), not as rounds of whole-grid dilations: those cost a
    full grid per round, and the rounds number the region's geodesic depth (246 rounds,
    141 s, on an open bucket's 256^3 grid, where this takes ~2 s).

    ``todo``, ``outside``, ``inside`` : (n, n, n) bool, disjoint. Returns (n, n, n) bool.
    """
    out = np.zeros(todo.shape, dtype=bool)
    if not todo.any():
        return out
    near_todo = ndimage.binary_dilation(todo, structure=_SIX)
    seeds_in = np.flatnonzero(inside & near_todo)
    if not len(seeds_in):
        return out
    seeds_out = np.flatnonzero(outside & near_todo)
    cells = np.flatnonzero(todo)
    nodes = np.concatenate([cells, seeds_out, seeds_in])  # disjoint, so each index once
    order = np.argsort(nodes)
    sorted_nodes = nodes[order]
    is_cell = np.zeros(len(nodes), dtype=bool)
    is_cell[: len(cells)] = True
    src, dst = [], []
    shape = todo.shape
    coords = np.unravel_index(nodes, shape)
    strides = np.array(todo.strides) // todo.itemsize
    for axis in range(3):
        for step in (-1, 1):
            c = coords[axis] + step
            ok = (c >= 0) & (c < shape[axis])
            nb = nodes[ok] + step * strides[axis]
            pos = np.searchsorted(sorted_nodes, nb)
            pos = np.minimum(pos, len(nodes) - 1)
            found = sorted_nodes[pos] == nb
            a = np.flatnonzero(ok)[found]
            b = order[pos[found]]
            keep = is_cell[b]  # paths enter only points of todo; seeds only start them
            src.append(a[keep])
            dst.append(b[keep])
    a, b = np.concatenate(src), np.concatenate(dst)
    graph = coo_matrix((np.ones(len(a)), (a, b)), shape=(len(nodes), len(nodes))).tocsr()
    first_in = len(cells) + len(seeds_out)
    d_in = dijkstra(graph, indices=np.arange(first_in, len(nodes)), min_only=True)
    if len(seeds_out):
        d_out = dijkstra(graph, indices=np.arange(len(cells), first_in), min_only=True)
    else:
        d_out = np.full(len(nodes), np.inf)
    won = (d_in < d_out)[: len(cells)]
    out.ravel()[cells[won]] = True
    return out


def near_signs(
    states: States,
    lb: FloatArray,
    spacing: float,
    origin: FloatArray,
    near: IntArray,
    points: FloatArray,
    foot: FloatArray,
    normal: FloatArray,
    crossings: Crossings,
    winding: Callable[[FloatArray], FloatArray],
) -> tuple[NDArray[np.int8], dict[str, int]]:
    """Signs (+1 outside, -1 inside) of the grid points within half a voxel of the surface.

    1. *Certified*: the nearest grid point ``b`` within 2 voxels that already has a label
       and a certified segment (``lb[a] + lb[b] > |a - b|``) gives its label; decided
       near points serve as ``b`` for later ones.
    2. *Crossings*: a point with no certified neighbour is in a part or gap thinner
       than about a voxel. Its nearest surface point ``q`` is on a face it sees directly;
       a labelled grid point ``b`` just beyond that face (``q - t u``, ``u`` from ``q``
       toward the point, t = 0.75 .. 2.5 voxels) gives its label, flipped once per
       triangle the segment from the point to ``b`` crosses (``crossings``): inside a
       thin plate (one face to the outside), outside in a thin gap or just outside a
       plate thinner than ``t`` (the segment crosses the whole plate, two faces). A probe
       whose segment grazes an edge is skipped for the next ``t``. Parity is wrong where
       the segment passes an internal face of two intersecting parts of a soup, so an
       even count (>= 2, ``crossed_twice``) is settled by the winding number instead:
       0 in a gap or beside a plate, 1 or more inside overlapping parts. (Counted as
       ``crossed``.)
    3. Otherwise (every probe grazed an edge, or none was labelled) the winding number
       decides; counted as ``undecided``.

    Parameters
    ----------
    states : (n, n, n) int8 from :func:`free_states`; filled in for the near points.
    lb : (n**3,) float, lower bounds of the unsigned distance [m].
    spacing : m; origin : (3,) m.
    near : (p,) int, flat indices of the near points.
    points, foot : (p, 3) float [m], the near points and their nearest surface points.
    normal : (p, 3) float, unit normal of each nearest face (any orientation).
    crossings : ``crossings(a, b)`` of (k, 3) segment ends [m] -> (k,) counts of surface
        triangles crossed and (k,) bool grazing flags (:func:`._sdf_crossings.segment_crossings`).
    winding : ``winding(points)`` of (k, 3) points [m] -> (k,) ``|w|``, the generalised
        winding number of the (consistently wound) surface; asked only where a segment
        crossed an even number (>= 2) of faces, or where no probe decided.

    Returns
    -------
    sign : (p,) int8, and counts of how the signs were decided.
    """
    n = states.shape[0]
    flat_states = states.reshape(-1)
    todo = np.ones(len(near), dtype=bool)
    r = _CERTIFY_RADIUS
    offsets = [
        (i, j, k)
        for i in range(-r, r + 1)
        for j in range(-r, r + 1)
        for k in range(-r, r + 1)
        if 0 < i * i + j * j + k * k <= r * r + 1
    ]
    offsets.sort(key=lambda o: (o[0] ** 2 + o[1] ** 2 + o[2] ** 2, o))
    certified = 0
    for off in offsets:
        idx = np.flatnonzero(todo)
        if not len(idx):
            break
        b, ok = _neighbour(near[idx], n, off)
        b = np.where(ok, b, 0)
        length = spacing * float(np.sqrt(off[0] ** 2 + off[1] ** 2 + off[2] ** 2))
        s = flat_states[b]
        hit = ok & (s != UNKNOWN) & (lb[near[idx]] + lb[b] > length * _MARGIN)
        flat_states[near[idx[hit]]] = s[hit]
        todo[idx[hit]] = False
        certified += int(hit.sum())
    crossed = crossed_twice = winding_decided = 0
    if todo.any():
        idx = np.flatnonzero(todo)
        u = points[idx] - foot[idx]
        length = np.linalg.norm(u, axis=1)
        on_surface = length < 1e-9 * spacing
        u = np.where(
            on_surface[:, None], normal[idx], u / np.where(on_surface, 1.0, length)[:, None]
        )
        for t in _CROSS_PROBES:
            live = todo[idx]
            if not live.any():
                break
            j = idx[live]
            probe = foot[j] - (t * spacing) * u[live]
            ijk = np.rint((probe - origin) / spacing).astype(np.int64)
            ok = np.all((ijk >= 0) & (ijk < n), axis=1)
            ijk = np.where(ok[:, None], ijk, 0)
            b = (ijk[:, 0] * n + ijk[:, 1]) * n + ijk[:, 2]
            s = flat_states[b]
            cand = np.flatnonzero(ok & (s != UNKNOWN))
            count, grazing = crossings(points[j[cand]], origin + spacing * ijk[cand])
            hit, count = cand[~grazing], count[~grazing]
            label = np.where(count % 2 == 1, -s[hit], s[hit]).astype(np.int8)
            even = np.flatnonzero((count > 0) & (count % 2 == 0))
            if len(even):
                # Two or more faces crossed: a thin gap or beside a thin plate, unless the
                # segment passed an internal face of overlapping parts, where parity is
                # wrong and the winding number (inside: |w| >= 1/2) is right.
                inside = winding(points[j[hit[even]]]) >= 0.5
                label[even] = np.where(inside, INTERIOR, EXTERIOR)
                crossed_twice += len(even)
                winding_decided += int(np.count_nonzero(inside))
            flat_states[near[j[hit]]] = label
            todo[j[hit]] = False
            crossed += len(hit)
    undecided = int(todo.sum())
    if undecided:  # every probe's segment grazed an edge, or no probe was labelled
        inside = winding(points[todo]) >= 0.5
        flat_states[near[todo]] = np.where(inside, INTERIOR, EXTERIOR)
    return flat_states[near].copy(), {
        "certified": certified,
        "crossed": crossed,
        "crossed_twice": crossed_twice,
        "crossed_twice_inside": winding_decided,
        "undecided": undecided,
    }

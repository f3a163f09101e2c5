"""Consistent winding for the SDF's winding-number stage (polygon soups with flipped faces).

The generalised winding number sums each face's *signed* solid angle, so a closed part with
some faces flipped no longer reads 1 inside and 0 outside: with 30% of a tube rack's faces
flipped, ``|w|`` exceeded the leak threshold at 589 probes outside it and 1,247 exterior
grid points were filled as interior (grid occupancy IoU 0.99 -> 0.70). The flood fill does
not care about winding; only the fallback does.

:func:`orient_consistently` flips faces so that every edge-connected patch is wound
consistently: corners are merged by position (exactly, after rounding to a quantum), an
edge shared by exactly two faces joins them, and a breadth-first walk from one face of each
patch flips a face whenever it traverses the shared edge in the same direction as its
predecessor. Edges of three or more faces (parts touching along an edge) join nothing.
Each patch then faces outward (positive enclosed volume): the stage uses ``|w|``, which
for closed parts that overlap is 2 in the overlap only if both are wound the same way
(a patch wound inward would cancel the other to 0 there).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy import sparse
from scipy.sparse.csgraph import breadth_first_order, connected_components

FloatArray = NDArray[np.float64]


def _merged_corners(tri: FloatArray, length_scale: float) -> NDArray[np.int64]:
    """(f, 3) vertex ids: corners at the same position (to 1e-9 of the scale) share one id."""
    q = np.rint(tri.reshape(-1, 3) / (1e-9 * length_scale)).astype(np.int64)
    _, ids = np.unique(q, axis=0, return_inverse=True)
    return ids.reshape(-1, 3).astype(np.int64)


def _two_face_edges(
    corners: NDArray[np.int64],
) -> tuple[NDArray[np.int64], NDArray[np.bool_]]:
    """((e, 2) face pairs sharing an edge of exactly two faces, (e,) same-direction flags)."""
    f = len(corners)
    a = corners.reshape(-1)
    b = np.roll(corners, -1, axis=1).reshape(-1)
    face = np.repeat(np.arange(f, dtype=np.int64), 3)
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    forward = a < b
    order = np.lexsort((hi, lo))
    lo, hi, forward, face = lo[order], hi[order], forward[order], face[order]
    key_change = np.flatnonzero((np.diff(lo) != 0) | (np.diff(hi) != 0)) + 1
    starts = np.concatenate([[0], key_change])
    counts = np.diff(np.concatenate([starts, [len(lo)]]))
    two = starts[counts == 2]
    pairs = np.stack([face[two], face[two + 1]], axis=1)
    same = forward[two] == forward[two + 1]
    keep = pairs[:, 0] != pairs[:, 1]
    return pairs[keep], same[keep]


def orient_consistently(tri: FloatArray, length_scale: float) -> tuple[FloatArray, int]:
    """((f, 3, 3) the triangles with faces flipped so each edge-connected patch is
    consistent, the number of faces flipped).

    Parameters
    ----------
    tri : (f, 3, 3) float, triangle corners [m].
    length_scale : metres; corners closer than ``1e-9 * length_scale`` are the same corner.
    """
    tri = np.asarray(tri, dtype=np.float64)
    f = len(tri)
    if f == 0:
        return tri.copy(), 0
    pairs, same = _two_face_edges(_merged_corners(tri, length_scale))
    # Edge weights 1 (consistent) and 2 (one of the two must flip); a virtual root f joins
    # one face of every patch so one breadth-first walk visits them all.
    graph = sparse.coo_matrix(
        (np.where(same, 2.0, 1.0), (pairs[:, 0], pairs[:, 1])), shape=(f, f)
    ).tocsr()
    n_comp, label = connected_components(graph, directed=False)
    first = np.zeros(n_comp, dtype=np.int64)
    first[label[::-1]] = np.arange(f)[::-1]  # lowest face index of each patch
    rows = np.concatenate([pairs[:, 0], pairs[:, 1], np.full(n_comp, f)])
    cols = np.concatenate([pairs[:, 1], pairs[:, 0], first])
    data = np.concatenate([np.where(same, 2.0, 1.0)] * 2 + [np.ones(n_comp)])
    full = sparse.coo_matrix((data, (rows, cols)), shape=(f + 1, f + 1)).tocsr()
    _, pred = breadth_first_order(full, f, directed=True, return_predecessors=True)
    # Parity of each face relative to its patch's root face: the XOR of the "must flip"
    # flags along its tree path, by pointer jumping (log2(depth) vectorised steps).
    parent = pred[:f].astype(np.int64)
    key = np.minimum(pairs[:, 0], pairs[:, 1]) * f + np.maximum(pairs[:, 0], pairs[:, 1])
    order = np.argsort(key)
    tree = parent != f
    tkey = np.minimum(parent, np.arange(f)) * f + np.maximum(parent, np.arange(f))
    hit = order[np.searchsorted(key[order], tkey[tree])]
    flip = np.zeros(f + 1, dtype=bool)
    flip[:f][tree] = same[hit]
    up = np.append(parent, f)
    while np.any(up[:f] != f):
        flip[:f] ^= flip[up[:f]]
        up[:f] = up[up[:f]]
    out = tri.copy()
    out[flip[:f]] = out[flip[:f]][:, ::-1]
    # Each patch outward (positive enclosed volume, about its own centroid), so that
    # overlapping closed parts add up (winding 2 in an overlap) instead of cancelling.
    centre = np.zeros((n_comp, 3))
    np.add.at(centre, label, out.mean(axis=1))
    centre /= np.bincount(label, minlength=n_comp)[:, None]
    rel = out - centre[label][:, None, :]
    volume = np.zeros(n_comp)
    np.add.at(volume, label, np.einsum("ij,ij->i", rel[:, 0], np.cross(rel[:, 1], rel[:, 2])))
    inward = volume[label] < 0
    out[inward] = out[inward][:, ::-1]
    return out, int(np.count_nonzero(flip[:f] ^ inward))

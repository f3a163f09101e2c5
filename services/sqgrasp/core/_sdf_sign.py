"""Inside/outside for the SDF builder without trusting winding or watertightness.

Private helpers of :mod:`sqgrasp.core.sdf`. The exterior is flooded from the grid border
through grid points far enough from the surface that a 6-connected path cannot slip
through it; grid points near the surface take the side of their nearest surface point that
the flood labels say they are on.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

EXTERIOR, BLOCKED, INTERIOR = np.int8(1), np.int8(0), np.int8(-1)

# Probe distances along the foot -> point direction, in voxels. The first probe is 1.5
# voxels out: after rounding to a grid point it is still >= 0.63 voxel on the same side of
# the local surface, i.e. past the blocking threshold (0.6) and so labelled if nothing else
# is near; the later ones step over a second nearby surface.
_PROBES = (1.5, 2.5, 3.5)


def flood_states(blocked: NDArray[np.bool_]) -> NDArray[np.int8]:
    """Label each grid point EXTERIOR, INTERIOR or BLOCKED.

    Parameters
    ----------
    blocked : (nx, ny, nz) bool, grid points within the blocking distance of the surface.

    Returns
    -------
    (nx, ny, nz) int8: EXTERIOR where a 6-connected path of unblocked points reaches the
    grid border, INTERIOR for the other unblocked points, BLOCKED elsewhere.
    """
    free = ~blocked
    labels, n = ndimage.label(free, structure=ndimage.generate_binary_structure(3, 1))
    border = np.concatenate([labels[0].ravel(), labels[-1].ravel(), labels[:, 0].ravel(),
                             labels[:, -1].ravel(), labels[:, :, 0].ravel(), labels[:, :, -1].ravel()])
    lut = np.full(n + 1, INTERIOR, dtype=np.int8)
    lut[np.unique(border)] = EXTERIOR
    lut[0] = BLOCKED
    return lut[labels]


def _state_at(states: NDArray[np.int8], origin: FloatArray, spacing: float, x: FloatArray) -> NDArray[np.int8]:
    """State of the grid point nearest each of the (p, 3) points x [m]; EXTERIOR off the grid."""
    ijk = np.rint((x - origin) / spacing).astype(np.int64)
    shape = np.asarray(states.shape)
    inside = np.all((ijk >= 0) & (ijk < shape), axis=1)
    out = np.full(len(x), EXTERIOR, dtype=np.int8)
    i = ijk[inside]
    out[inside] = states[i[:, 0], i[:, 1], i[:, 2]]
    return out


def blocked_signs(states: NDArray[np.int8], origin: FloatArray, spacing: float, points: FloatArray,
                  foot: FloatArray, normal: FloatArray) -> tuple[NDArray[np.int8], dict[str, int]]:
    """Signs (+1 outside, -1 inside) of grid points near the surface.

    A point p near the surface lies on one side of its nearest surface point q. Probing
    the flood states along u = (p - q)/|p - q| (the face normal when p is on the surface)
    at q + t u, t in 1.5, 2.5, 3.5 voxels, gives p's side: the first labelled probe decides.
    A sheet seen from either side is therefore outside, a face buried inside a volume
    inside. If all probes on p's side are blocked, the first labelled probe on the other
    side decides with the opposite sign (a surface separates them); if none is labelled,
    the point is called outside (conservative for grasping) and counted.

    Parameters
    ----------
    states : grid labels from :func:`flood_states`.
    origin : (3,) m; spacing : m.
    points, foot : (p, 3) float [m], the grid points and their nearest surface points.
    normal : (p, 3) float, unit normal of the nearest face (any orientation).

    Returns
    -------
    sign : (p,) int8, and counts of how each sign was decided.
    """
    u = points - foot
    length = np.linalg.norm(u, axis=1)
    on_surface = length < 1e-6 * spacing
    u = np.where(on_surface[:, None], normal, u / np.where(on_surface, 1.0, length)[:, None])
    sign = np.zeros(len(points), dtype=np.int8)
    todo = np.ones(len(points), dtype=bool)
    counts: dict[str, int] = {}
    for direction, name in ((1.0, "same_side"), (-1.0, "other_side")):
        for t in _PROBES:
            idx = np.flatnonzero(todo)
            if not len(idx):
                break
            s = _state_at(states, origin, spacing, foot[idx] + (direction * t * spacing) * u[idx])
            hit = s != BLOCKED
            sign[idx[hit]] = np.int8(direction) * s[hit]
            todo[idx[hit]] = False
            counts[name] = counts.get(name, 0) + int(hit.sum())
    sign[todo] = EXTERIOR
    counts["undecided"] = int(todo.sum())
    return sign, counts

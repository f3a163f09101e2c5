"""The validator's contact count, compiled (numba): one pass over each candidate's samples.

Private to :mod:`sqgrasp.core.grasp_validation`. For each candidate it visits the sample
cells near its closing region (the k-d tree's ball query, done before), keeps the cells an
oriented-box separating-axis test cannot rule out, and for each sample in them: inside the
closing region (a box in the grasp frame), and facing one jaw (normal within the antipodal
cone of +z or of -z). It returns the two counts and the extreme z of each side. The numpy
form this replaces built every (candidate, sample) pair as rows of temporary arrays (about
60% of a plan's time on a chair): same tests, in the same arithmetic order.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ._jit import kernel

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


@kernel
def antipodal_contacts(
    rot: FloatArray,
    t: FloatArray,
    centre: FloatArray,
    near_start: IntArray,
    near_cell: IntArray,
    cell_centres: FloatArray,
    cell_start: IntArray,
    cell_count: IntArray,
    cell_size: float,
    points: FloatArray,
    normals: FloatArray,
    region_centre: FloatArray,
    region_half: FloatArray,
    cos_cone: float,
) -> tuple[IntArray, FloatArray]:
    """Contact counts (m, 2) and widths (m,) [m] (nan unless both sides have a contact).

    rot (m, 3, 3), t (m, 3): the grasps' axes (columns) and origins [m, object frame];
    centre (m, 3): the closing regions' centres; near_cell[near_start[i]:near_start[i + 1]]
    the cells near candidate i (cell_centres (C, 3), their samples
    points/normals[cell_start[c]:cell_start[c] + cell_count[c]]); region_centre,
    region_half (3,): the closing region in the grasp frame [m].
    """
    m = rot.shape[0]
    counts = np.zeros((m, 2), dtype=np.int64)
    width = np.full(m, np.nan)
    reach = np.zeros(3)
    for i in range(m):
        for k in range(3):
            s = 0.0
            for j in range(3):
                s += abs(rot[i, j, k])
            reach[k] = region_half[k] + 0.5 * cell_size * s
        n_pos = 0
        n_neg = 0
        top = -np.inf
        bottom = np.inf
        for q in range(near_start[i], near_start[i + 1]):
            c = near_cell[q]
            apart = False
            for k in range(3):
                d = (
                    (cell_centres[c, 0] - centre[i, 0]) * rot[i, 0, k]
                    + (cell_centres[c, 1] - centre[i, 1]) * rot[i, 1, k]
                    + (cell_centres[c, 2] - centre[i, 2]) * rot[i, 2, k]
                )
                if abs(d) > reach[k]:
                    apart = True
                    break
            if apart:
                continue
            for p in range(cell_start[c], cell_start[c] + cell_count[c]):
                x0 = points[p, 0] - t[i, 0]
                x1 = points[p, 1] - t[i, 1]
                x2 = points[p, 2] - t[i, 2]
                inside = True
                z = 0.0
                for k in range(3):
                    v = x0 * rot[i, 0, k] + x1 * rot[i, 1, k] + x2 * rot[i, 2, k]
                    if abs(v - region_centre[k]) > region_half[k]:
                        inside = False
                        break
                    if k == 2:
                        z = v
                if not inside:
                    continue
                nz = normals[p, 0] * rot[i, 0, 2] + normals[p, 1] * rot[i, 1, 2]
                nz = nz + normals[p, 2] * rot[i, 2, 2]
                if nz >= cos_cone:
                    n_pos += 1
                    top = max(top, z)
                if nz <= -cos_cone:
                    n_neg += 1
                    bottom = min(bottom, z)
        counts[i, 0] = n_pos
        counts[i, 1] = n_neg
        if n_pos > 0 and n_neg > 0:
            width[i] = top - bottom
    return counts, width

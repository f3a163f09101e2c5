"""Meshes small enough for a browser: vertex-clustering decimation for display only."""

from __future__ import annotations

import numpy as np
import trimesh
from numpy.typing import NDArray

from ..core.errors import InvalidInput

MAX_DISPLAY_FACES = 200_000


def display_mesh(
    mesh: trimesh.Trimesh, max_faces: int
) -> tuple[NDArray[np.float32], NDArray[np.int32], bool]:
    """Vertices (n, 3) float32 [m], faces (m, 3) int32 with m <= ``max_faces``, and whether
    the mesh was decimated.

    Decimation clusters vertices on a grid (each cell's vertices become their mean), drops
    the faces that collapse and the duplicates, and coarsens the grid until the faces fit.
    Shape-preserving enough to look at; the geometry core always uses the original mesh.
    """
    if not (isinstance(max_faces, int) and 100 <= max_faces <= MAX_DISPLAY_FACES):
        raise InvalidInput(
            f"max_faces must be an integer in [100, {MAX_DISPLAY_FACES}], got {max_faces!r}"
        )
    v = np.asarray(mesh.vertices, dtype=np.float64)
    f = np.asarray(mesh.faces, dtype=np.int64)
    if len(f) <= max_faces:
        return v.astype(np.float32), f.astype(np.int32), False
    lo, extent = v.min(axis=0), float(np.ptp(v, axis=0).max())
    cells = max(4, int(np.sqrt(max_faces / 2.0)))  # a surface of c^2 cells has ~2 c^2 faces
    while True:
        key = np.floor((v - lo) / (extent / cells)).astype(np.int64)
        _, cluster, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
        cluster = cluster.ravel()
        centres = np.zeros((len(counts), 3))
        np.add.at(centres, cluster, v)
        centres /= counts[:, None]
        g = cluster[f]
        keep = (g[:, 0] != g[:, 1]) & (g[:, 1] != g[:, 2]) & (g[:, 0] != g[:, 2])
        g = g[keep]
        _, first = np.unique(np.sort(g, axis=1), axis=0, return_index=True)
        g = g[np.sort(first)]
        if len(g) <= max_faces or cells <= 4:
            used, remap = np.unique(g[:max_faces], return_inverse=True)
            return centres[used].astype(np.float32), remap.reshape(-1, 3).astype(np.int32), True
        cells = max(4, int(cells * 0.8))

"""Floaters: small pieces of a mesh that touch nothing else, where no grasp should be planned.

Meshes reconstructed from images (NeRF + marching cubes, the paper's input) carry *floaters*:
small closed blobs in the free space around the object where the density field is noisy.
They are part of the mesh, so superquadrics get fitted to them and their grasps pass the
validation on that mesh, yet the real object has nothing there. On the evaluation's
reconstructed variant they were most of the SuperQ-GRASP grasps that fail on the ground
truth (every failing one had no ground-truth surface facing one jaw at all).

A piece here is a *cluster* of the mesh's connected components: components whose surfaces
come within ``touch_m`` of each other are one piece, so a polygon soup of touching or
interpenetrating parts (a chair of separate leg and seat boxes) is one piece, as its parts
hold together in the real object. A piece whose surface area is below ``area_fraction`` of
the whole mesh's is a floater (never the largest piece): a real part that small and touching
nothing would fall off.
The test is on the mesh alone (no ground truth); floaters stay in the mesh, so they still
count as obstacles in the collision check.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh
from numpy.typing import NDArray
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from .errors import InvalidInput

FloatArray = NDArray[np.float64]

#: Surface samples per m^2 used to find which components touch (spacing ~7 mm), at most
#: ``_MAX_SAMPLES`` (larger meshes get a sparser sampling and a larger touch distance).
_DENSITY = 20_000.0
_MAX_SAMPLES = 400_000


@dataclass(frozen=True)
class FloaterParams:
    """area_fraction: pieces with less than this fraction of the mesh's surface area are
    floaters (0 turns the test off); touch_m: components whose surfaces come this close [m]
    are one piece (raised to 1.5 sample spacings where the sampling is sparser)."""

    area_fraction: float = 0.01
    touch_m: float = 0.01

    def __post_init__(self) -> None:
        if not (np.isfinite(self.area_fraction) and 0.0 <= self.area_fraction < 0.5):
            raise InvalidInput(
                f"FloaterParams.area_fraction must be in [0, 0.5), got {self.area_fraction!r}"
            )
        if not (np.isfinite(self.touch_m) and self.touch_m > 0.0):
            raise InvalidInput(f"FloaterParams.touch_m must be > 0 m, got {self.touch_m!r}")


@dataclass(frozen=True)
class Pieces:
    """The mesh's pieces and a lookup of the piece nearest a point.

    area : (p,) surface area [m^2] of each piece; floater : (p,) bool.
    """

    area: FloatArray
    floater: NDArray[np.bool_]
    _tree: cKDTree
    _sample_piece: NDArray[np.int64]

    def on_floater(self, points: FloatArray) -> NDArray[np.bool_]:
        """(n,) bool: is the mesh surface nearest each of ``points`` (n, 3) [m] a floater's?"""
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        if len(pts) == 0 or not self.floater.any():
            return np.zeros(len(pts), dtype=bool)
        _, j = self._tree.query(pts)
        out: NDArray[np.bool_] = self.floater[self._sample_piece[j]]
        return out


def find_pieces(
    mesh: trimesh.Trimesh, params: FloaterParams = FloaterParams(), seed: int = 0
) -> Pieces:
    """The pieces of ``mesh`` (object frame, metres) and which are floaters (seeded)."""
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise InvalidInput(f"mesh must be a trimesh.Trimesh with faces, got {mesh!r}")
    faces = len(mesh.faces)
    label = trimesh.graph.connected_component_labels(mesh.face_adjacency, node_count=faces)
    n = int(label.max()) + 1
    face_area = np.asarray(mesh.area_faces, dtype=np.float64)
    total = float(face_area.sum())
    count = int(min(max(total * _DENSITY, 1000.0), _MAX_SAMPLES))
    spacing = float(np.sqrt(total / count)) if total > 0 else 0.0
    samples, face = trimesh.sample.sample_surface(mesh, count, seed=np.random.default_rng(seed))
    # The vertices too: a component too small to get a sample still has its corners.
    vertex_label = np.zeros(len(mesh.vertices), dtype=np.int64)
    vertex_label[mesh.faces.reshape(-1)] = np.repeat(label, 3)
    used = np.unique(mesh.faces.reshape(-1))
    points = np.concatenate([samples, np.asarray(mesh.vertices)[used]])
    sample_label = np.concatenate([label[face], vertex_label[used]])
    tree = cKDTree(points)
    touch = max(params.touch_m, 1.5 * spacing)
    pairs = tree.query_pairs(touch, output_type="ndarray")
    a, b = sample_label[pairs[:, 0]], sample_label[pairs[:, 1]]
    cross = a != b
    graph = coo_matrix((np.ones(int(cross.sum())), (a[cross], b[cross])), shape=(n, n))
    _, cluster = connected_components(graph, directed=False)
    piece_area = np.bincount(label, weights=face_area, minlength=n)
    area: FloatArray = np.bincount(cluster, weights=piece_area).astype(np.float64)
    floater = area < params.area_fraction * total
    floater[int(np.argmax(area))] = False  # the largest piece is the object, however split
    return Pieces(area, floater, tree, cluster[sample_label].astype(np.int64))

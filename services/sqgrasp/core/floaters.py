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
_FEW_SAMPLES = 4  # components with fewer samples than this are also seen by their corners
_CORNER_FACES = 16  # ... by the corners of at most this many of their faces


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


def _component_labels(mesh: trimesh.Trimesh) -> NDArray[np.int64]:
    """(f,) connected component of each face, faces joined where they share a corner
    *position*: a polygon soup whose faces each have their own vertices (as many files
    store them) is one component per part, not one per face."""
    _, same = trimesh.grouping.unique_rows(np.asarray(mesh.vertices, dtype=np.float64))
    faces = np.asarray(same)[np.asarray(mesh.faces)]
    n_vertices = int(same.max()) + 1
    f = np.arange(len(faces))
    # Faces and their corners in one graph: faces sharing a corner are connected.
    graph = coo_matrix(
        (np.ones(faces.size), (np.repeat(f, 3), len(faces) + faces.reshape(-1))),
        shape=(len(faces) + n_vertices,) * 2,
    )
    _, label = connected_components(graph, directed=False)
    out: NDArray[np.int64] = np.unique(label[: len(faces)], return_inverse=True)[1].astype(np.int64)
    return out


def find_pieces(
    mesh: trimesh.Trimesh, params: FloaterParams = FloaterParams(), seed: int = 0
) -> Pieces:
    """The pieces of ``mesh`` (object frame, metres) and which are floaters (seeded)."""
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise InvalidInput(f"mesh must be a trimesh.Trimesh with faces, got {mesh!r}")
    label = _component_labels(mesh)
    n = int(label.max()) + 1
    face_area = np.asarray(mesh.area_faces, dtype=np.float64)
    total = float(face_area.sum())
    count = int(min(max(total * _DENSITY, 1000.0), _MAX_SAMPLES))
    spacing = float(np.sqrt(total / count)) if total > 0 else 0.0
    samples, face = trimesh.sample.sample_surface(mesh, count, seed=np.random.default_rng(seed))
    # The corners of the components the samples (nearly) missed, so that a component too
    # small to get a sample is still seen; of at most _CORNER_FACES faces each, so that the
    # points stay about the samples' count (every corner of a 700k-face chair, 1.5 mm apart,
    # gave ~10^8 pairs within 1 cm: 21 GB).
    sampled = np.bincount(label[face], minlength=n)
    few = np.flatnonzero(sampled < _FEW_SAMPLES)
    corner_face = np.flatnonzero(np.isin(label, few))
    corner_label = label[corner_face]
    order = np.argsort(corner_label, kind="stable")
    corner_face, corner_label = corner_face[order], corner_label[order]
    rank = np.arange(len(corner_label)) - np.searchsorted(corner_label, corner_label)
    keep = rank < _CORNER_FACES
    corner_face, corner_label = corner_face[keep], corner_label[keep]
    corners = np.asarray(mesh.vertices)[mesh.faces[corner_face]].reshape(-1, 3)
    points = np.concatenate([samples, corners])
    sample_label = np.concatenate([label[face], np.repeat(corner_label, 3)])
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

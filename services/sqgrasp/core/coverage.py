"""How much of an object a superquadric set covers, and where it does not.

Every decomposition reports this (``pipeline.decompose``), so a part the SQs miss (and that
therefore gets no grasps) is shown, not hidden:

- **surface coverage**: the fraction of the mesh's surface area within ``tolerance`` of an
  SQ or inside one, estimated at area-uniform surface samples (seeded);
- **volume coverage**: the fraction of the SDF's inside samples (``sdf <= 0``) within
  ``tolerance`` of an SQ or inside one;
- **uncovered parts**: the uncovered surface samples grouped by proximity (components of
  the graph joining samples closer than ``link``), each with its bounding box and its share
  of the surface area, largest first.

"Within ``tolerance`` of an SQ" is tested as "inside the SQ with every semi-axis grown by
``tolerance``": exact on box faces and spheres, within a few per cent of the tolerance
elsewhere, and far cheaper than a surface distance (one inside-outside evaluation).
Surface samples work on polygon soups as they are: no inside/outside test of the mesh.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh
from numpy.typing import NDArray
from scipy import sparse
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from .errors import InvalidInput
from .sdf_grid import SDFGrid
from .superquadric import Superquadric, inside_outside_local

FloatArray = NDArray[np.float64]

DEFAULT_TOLERANCE = 0.01  # [m] a 1 cm band: about a voxel of a 0.9 m object at 100^3
DEFAULT_SAMPLES = 20_000
_CHUNK = 4096  # points per matrix product in ``within``
_MIN_PART_FRACTION = 0.002  # uncovered groups smaller than 0.2% of the area are not listed


@dataclass(frozen=True)
class UncoveredPart:
    """A group of uncovered surface: its axis-aligned box [m] and share of the surface area."""

    lower: tuple[float, float, float]
    upper: tuple[float, float, float]
    area_fraction: float

    def to_dict(self) -> dict[str, object]:
        return {
            "lower": list(self.lower),
            "upper": list(self.upper),
            "area_fraction": self.area_fraction,
        }


@dataclass(frozen=True)
class Coverage:
    surface: float  # fraction of the surface area within tolerance of an SQ, in [0, 1]
    volume: float  # fraction of the SDF's inside samples within tolerance of an SQ
    tolerance: float  # [m]
    uncovered: tuple[UncoveredPart, ...]

    def to_dict(self) -> dict[str, object]:
        return {
            "surface": self.surface,
            "volume": self.volume,
            "tolerance_m": self.tolerance,
            "uncovered_parts": [p.to_dict() for p in self.uncovered],
        }


def surface_samples(mesh: trimesh.Trimesh, n: int, seed: int = 0) -> tuple[FloatArray, FloatArray]:
    """((n, 3) area-uniform samples of the mesh surface [m], (n, 3) their faces' unit normals).

    Faces are taken as they come (a double-sided duplicate weighs twice, which only
    matters for a soup) and the normals' signs follow each face's winding, so use them
    only where the sign does not matter.
    """
    if len(mesh.faces) == 0:
        raise InvalidInput("mesh has no faces")
    tri = np.asarray(mesh.vertices, dtype=np.float64)[np.asarray(mesh.faces)]
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area = 0.5 * np.linalg.norm(cross, axis=1)
    if area.sum() <= 0:
        raise InvalidInput("mesh has zero surface area")
    rng = np.random.default_rng(seed)
    idx = rng.choice(len(tri), size=n, p=area / area.sum())
    u, v = rng.random(n), rng.random(n)
    flip = u + v > 1
    u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
    t = tri[idx]
    pts = t[:, 0] + u[:, None] * (t[:, 1] - t[:, 0]) + v[:, None] * (t[:, 2] - t[:, 0])
    normals = cross[idx] / (2.0 * area[idx])[:, None]
    return pts, normals


class GrownUnion:
    """The union of ``sqs`` [m, object frame] with every semi-axis grown by ``tolerance`` [m],
    prepared once for many ``contains`` queries (the thin-part pass asks thousands of times
    of a few hundred points against hundreds of SQs).

    Each SQ is tested only on the points inside its bounding sphere; the point-sphere pairs
    come from one matrix product per chunk of points, not one pass over the points per SQ.
    """

    def __init__(self, sqs: list[Superquadric], tolerance: float) -> None:
        self._sqs = list(sqs)
        n = len(self._sqs)
        self._centres = np.array([sq.object_from_sq[:3, 3] for sq in sqs]).reshape(n, 3)
        self._grown = np.array([sq.scale for sq in sqs], dtype=np.float64).reshape(n, 3)
        self._grown += tolerance
        # A little slack on the spheres: the expanded square distance below may round low.
        self._reach2 = np.einsum("ij,ij->i", self._grown, self._grown) * (1 + 1e-9) + 1e-12
        self._c2 = np.einsum("ij,ij->i", self._centres, self._centres)

    def contains(self, points: FloatArray) -> NDArray[np.bool_]:
        """(n,) bool: which of the (n, 3) points [m] lie in the grown union."""
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        hit = np.zeros(len(pts), dtype=bool)
        if not self._sqs or len(pts) == 0:
            return hit
        pairs_point, pairs_sq = [], []
        for start in range(0, len(pts), _CHUNK):
            p = pts[start : start + _CHUNK]
            d2 = np.einsum("ij,ij->i", p, p)[:, None] - 2.0 * (p @ self._centres.T) + self._c2
            near_point, near_sq = np.nonzero(d2 <= self._reach2)
            pairs_point.append(near_point + start)
            pairs_sq.append(near_sq)
        point_of, sq_of = np.concatenate(pairs_point), np.concatenate(pairs_sq)
        order = np.argsort(sq_of, kind="stable")
        point_of, sq_of = point_of[order], sq_of[order]
        bounds = np.searchsorted(sq_of, np.arange(len(self._sqs) + 1))
        for k in np.flatnonzero(np.diff(bounds)):
            cand = point_of[bounds[k] : bounds[k + 1]]
            cand = cand[~hit[cand]]
            if len(cand) == 0:
                continue
            sq = self._sqs[k]
            local = (pts[cand] - self._centres[k]) @ sq.object_from_sq[:3, :3]
            grown = (float(self._grown[k, 0]), float(self._grown[k, 1]), float(self._grown[k, 2]))
            hit[cand[inside_outside_local(local, sq.epsilon, grown) <= 1.0]] = True
        return hit


def within(sqs: list[Superquadric], points: FloatArray, tolerance: float) -> NDArray[np.bool_]:
    """(n,) bool: points [m] inside some SQ with its semi-axes grown by ``tolerance`` [m]."""
    return GrownUnion(sqs, tolerance).contains(points)


def uncovered_parts(
    points: FloatArray, covered: NDArray[np.bool_], link: float
) -> tuple[UncoveredPart, ...]:
    """Group the uncovered samples (components of the ``link``-radius graph), largest first."""
    miss = np.asarray(points)[~covered]
    if len(miss) == 0:
        return ()
    pairs = cKDTree(miss).query_pairs(link, output_type="ndarray")
    graph = sparse.coo_matrix(
        (np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(miss), len(miss))
    )
    n_comp, labels = connected_components(graph, directed=False)
    counts = np.bincount(labels, minlength=n_comp)
    parts = []
    for c in np.argsort(-counts, kind="stable"):
        frac = float(counts[c]) / len(points)
        if frac < _MIN_PART_FRACTION:
            break
        p = miss[labels == c]
        lo, hi = p.min(axis=0), p.max(axis=0)
        box_lo = (float(lo[0]), float(lo[1]), float(lo[2]))
        box_hi = (float(hi[0]), float(hi[1]), float(hi[2]))
        parts.append(UncoveredPart(box_lo, box_hi, frac))
    return tuple(parts)


def coverage(
    sqs: list[Superquadric],
    mesh: trimesh.Trimesh,
    sdf: SDFGrid,
    tolerance: float = DEFAULT_TOLERANCE,
    samples: int = DEFAULT_SAMPLES,
    seed: int = 0,
) -> Coverage:
    """Surface and volume coverage of ``mesh`` by ``sqs`` (see the module docstring)."""
    if not np.isfinite(tolerance) or tolerance < 0:
        raise InvalidInput(f"coverage tolerance must be a finite length >= 0, got {tolerance}")
    pts, _ = surface_samples(mesh, samples, seed)
    covered = within(sqs, pts, tolerance)
    inside = np.argwhere(np.asarray(sdf.values) <= 0.0)
    if len(inside):
        vol = float(np.mean(within(sqs, sdf.origin + sdf.spacing * inside, tolerance)))
    else:
        vol = 1.0
    link = max(2.0 * sdf.spacing, 2.0 * tolerance)
    return Coverage(
        surface=float(np.mean(covered)),
        volume=vol,
        tolerance=float(tolerance),
        uncovered=uncovered_parts(pts, covered, link),
    )

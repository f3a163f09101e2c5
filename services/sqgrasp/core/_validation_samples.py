"""Area-weighted surface samples with exterior normals, and their cell index (validation helper).

The antipodal test counts surface *samples*, not triangles, so its counts are a measure of
contact area and do not change when a mesh is subdivided: a mesh is sampled once at a fixed
density [samples / m^2]. Samples are grouped into cubic cells; a cKDTree over the cell centres
finds the cells near a closing region in one vectorised call, and the cells' samples are then
tested exactly. Querying cells instead of samples keeps the per-candidate Python lists short.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from itertools import chain

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from .constants import tol
from .sdf_grid import SDFGrid

log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


def unique_faces(faces: NDArray[np.int64]) -> IntArray:
    """Faces with exact duplicates removed (same vertex set, any order or winding).

    Downloaded soups often store double-sided faces twice; counting both would double the
    contact area there.
    """
    f = np.asarray(faces, dtype=np.int64)
    _, first = np.unique(np.sort(f, axis=1), axis=0, return_index=True)
    return f[np.sort(first)]


# The R2 low-discrepancy sequence (Roberts 2018): j * (1/g, 1/g^2) mod 1 with g the plastic
# number fills the unit square evenly for every prefix length j.
_PLASTIC = 1.324717957244746
_R2_STEP = np.array([1.0 / _PLASTIC, 1.0 / _PLASTIC**2])


def sample_surface(
    vertices: FloatArray, faces: IntArray, density: float, seed: int
) -> tuple[FloatArray, FloatArray]:
    """Seeded, stratified area-weighted samples on a triangle mesh.

    Systematic sampling along the cumulative face area: ``m = round(area * density)`` points at
    equal steps of area with one random offset, so every face gets its expected count within
    one sample. Inside a face the samples follow the R2 low-discrepancy sequence (from a
    random start per face, folded into the triangle), so any part of a face also holds its
    expected count within a few samples: a large face of a coarse mesh and the many small
    faces of its subdivision give the same counts in a closing region, where independent
    uniform points would scatter them by the square root of the count.

    Parameters
    ----------
    vertices : (nv, 3) float [m]
    faces : (nf, 3) int
    density : float
        Samples per square metre.
    seed : int

    Returns
    -------
    points : (m, 3) float [m]
    normals : (m, 3) float
        Unit normals from the faces' winding (not yet oriented). The positions do not depend
        on the winding.
    """
    tri = vertices[faces]
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    dbl_area = np.linalg.norm(cross, axis=1)
    total = 0.5 * float(dbl_area.sum())
    m = max(1, round(total * density))
    rng = np.random.default_rng(seed)
    cum = np.cumsum(0.5 * dbl_area)
    pos = (rng.random() + np.arange(m)) * (total / m)
    face = np.minimum(np.searchsorted(cum, pos, side="right"), len(faces) - 1)  # ascending
    # Rank of each sample within its face, for the face's own R2 sequence.
    first = np.flatnonzero(np.r_[True, face[1:] != face[:-1]])
    rank = np.arange(m) - np.repeat(first, np.diff(np.r_[first, m]))
    start = rng.random((len(faces), 2))[face]
    uv = np.mod(start + rank[:, None] * _R2_STEP, 1.0)
    fold = uv.sum(axis=1) > 1.0  # the square's upper triangle maps onto the lower one
    uv[fold] = 1.0 - uv[fold]
    # Positions from the faces' vertices in index order, so that flipping a face's winding
    # flips its sample normals but leaves the sample positions unchanged.
    t = vertices[np.sort(faces[face], axis=1)]
    points = t[:, 0] + uv[:, :1] * (t[:, 1] - t[:, 0]) + uv[:, 1:] * (t[:, 2] - t[:, 0])
    normals = cross[face] / np.maximum(dbl_area[face], tol.zero)[:, None]
    return points, normals


def orient_normals(
    points: FloatArray, normals: FloatArray, sdf: SDFGrid
) -> tuple[FloatArray, NDArray[np.bool_]]:
    """Flip normals to point to the exterior and flag samples on interior faces.

    The SDF is sampled one voxel along each side of the face: the exterior side has the larger
    value. This is the directional derivative of the SDF over a 2-voxel stencil, wider than
    ``SDFGrid.gradient``'s, so it is not fooled by the interpolation kink at the surface.
    Where both sides are negative the face lies inside the solid (the overlapping parts of a
    polygon soup) and is not a surface anything could touch.

    Parameters
    ----------
    points, normals : (m, 3) float
    sdf : SDFGrid

    Returns
    -------
    normals : (m, 3) float, oriented outward
    on_surface : (m,) bool, False for samples on interior faces
    """
    h = sdf.spacing
    d_plus = sdf.sample(points + h * normals)
    d_minus = sdf.sample(points - h * normals)
    flip = d_minus > d_plus
    out = np.where(flip[:, None], -normals, normals)
    on_surface = np.maximum(d_plus, d_minus) > 0.0
    log.debug(
        "oriented %d samples: %d flipped, %d on interior faces dropped",
        len(points),
        int(flip.sum()),
        int((~on_surface).sum()),
    )
    return out, on_surface


# Samples per slab of the neighbour search in ``smooth_normals``: bounds its pair arrays
# (~7 pairs per sample at the default density and a 15 mm radius).
_SMOOTH_BLOCK = 200_000


def smooth_normals(
    points: FloatArray, normals: FloatArray, radius: float, max_angle_deg: float = 45.0
) -> FloatArray:
    """Each sample's normal replaced by the mean of its neighbours' within ``radius``.

    Only neighbours whose normal lies within ``max_angle_deg`` of the sample's own enter its
    mean (the sample itself always does), so the two faces of a thin plate and the faces
    meeting at an edge sharper than that angle are not averaged together: a flat face keeps
    its normal, a bumpy one gets its mean normal, a cylinder keeps its radial normals.

    The pairs within ``radius`` come from one k-d tree pair search per slab of
    ``_SMOOTH_BLOCK`` samples along x (the slab's samples and those within ``radius`` of
    it); a pair is counted in the slab that holds its lower-index sample, so once.

    Parameters
    ----------
    points : (m, 3) float [m]
    normals : (m, 3) float, unit, oriented outward
    radius : float [m], > 0

    Returns
    -------
    (m, 3) float, unit normals
    """
    m = len(points)
    total = np.array(normals, dtype=np.float64)  # every sample is its own neighbour
    cos_max = float(np.cos(np.deg2rad(max_angle_deg)))
    order = np.argsort(points[:, 0], kind="stable")
    xs = points[order, 0]
    for s in range(0, m, _SMOOTH_BLOCK):
        core = order[s : s + _SMOOTH_BLOCK]
        lo = np.searchsorted(xs, xs[s] - radius, side="left")
        hi = np.searchsorted(xs, xs[min(s + _SMOOTH_BLOCK, m) - 1] + radius, side="right")
        near = order[lo:hi]
        pairs = cKDTree(points[near]).query_pairs(radius, output_type="ndarray")
        a, b = near[pairs[:, 0]], near[pairs[:, 1]]
        first = np.minimum(a, b)
        in_core = np.zeros(m, dtype=bool)
        in_core[core] = True
        keep = in_core[first] & (np.einsum("ij,ij->i", normals[a], normals[b]) >= cos_max)
        a, b = a[keep], b[keep]
        for k in range(3):
            total[:, k] += np.bincount(a, normals[b, k], m) + np.bincount(b, normals[a, k], m)
    norm = np.linalg.norm(total, axis=1, keepdims=True)
    # Zero only if coincident samples face exactly apart: keep the sample's own normal then.
    out: FloatArray = np.where(norm > tol.zero, total / np.maximum(norm, tol.zero), normals)
    return out


@dataclass(frozen=True)
class CellIndex:
    """Samples sorted by cubic cell, with a KD-tree over the occupied cells' centres.

    points, normals : (m, 3) float, sorted so each cell's samples are contiguous
    start, count : (nc,) int, the slice of each occupied cell
    cell_size : float [m]
    tree : cKDTree over the (nc, 3) cell centres
    """

    points: FloatArray
    normals: FloatArray
    start: IntArray
    count: IntArray
    cell_size: float
    tree: cKDTree

    @classmethod
    def build(cls, points: FloatArray, normals: FloatArray, cell_size: float) -> CellIndex:
        key3 = np.floor((points - points.min(axis=0)) / cell_size).astype(np.int64)
        dims = key3.max(axis=0) + 1
        key = (key3[:, 0] * dims[1] + key3[:, 1]) * dims[2] + key3[:, 2]
        order = np.argsort(key, kind="stable")
        key = key[order]
        uniq, start, count = np.unique(key, return_index=True, return_counts=True)
        k3 = np.stack(np.unravel_index(uniq, tuple(dims)), axis=1)
        centres = points.min(axis=0) + (k3 + 0.5) * cell_size
        return cls(
            points=points[order],
            normals=normals[order],
            start=start.astype(np.int64),
            count=count.astype(np.int64),
            cell_size=float(cell_size),
            tree=cKDTree(centres),
        )

    @property
    def centres(self) -> FloatArray:
        return np.asarray(self.tree.data)

    def near_cells(self, box_centre: FloatArray, half: FloatArray) -> tuple[IntArray, IntArray]:
        """The cells whose centre lies within reach of each box: (start (n + 1,), cell (q,)),
        box i's cells ``cell[start[i]:start[i + 1]]`` (a superset of those overlapping it:
        the reach is the box's half diagonal plus the cell's).

        box_centre : (n, 3) float [m], object frame; half : (3,) float [m] half extents.
        """
        radius = float(np.linalg.norm(half)) + 0.5 * np.sqrt(3.0) * self.cell_size
        near = self.tree.query_ball_point(box_centre, radius, return_sorted=False)
        n_near = np.fromiter((len(x) for x in near), dtype=np.int64, count=len(near))
        start = np.zeros(len(near) + 1, dtype=np.int64)
        np.cumsum(n_near, out=start[1:])
        cell = np.fromiter(chain.from_iterable(near), dtype=np.int64, count=int(start[-1]))
        return start, cell

"""How well a set of superquadrics explains a shape: voxel IoU and Chamfer distance."""

from __future__ import annotations

import numpy as np
import trimesh
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from .errors import InvalidInput
from .sdf_grid import SDFGrid
from .shapes import superquadric_mesh
from .superquadric import Superquadric, superquadrics_inside

FloatArray = NDArray[np.float64]


def superquadric_occupancy(sqs: list[Superquadric], sdf: SDFGrid) -> NDArray[np.bool_]:
    """(nx, ny, nz) bool: grid samples inside the union of the SQs (F <= 1).

    Each SQ is evaluated only on the grid block covering its oriented bounding box, outside
    which F > 1 everywhere.
    """
    occ = np.zeros(sdf.shape, dtype=bool)
    axes = sdf.axes()
    for sq in sqs:
        rot = sq.object_from_sq[:3, :3]
        centre = sq.object_from_sq[:3, 3]
        half = np.abs(rot) @ np.asarray(sq.scale)
        sl = []
        for d in range(3):
            i0 = max(0, int(np.ceil((centre[d] - half[d] - sdf.origin[d]) / sdf.spacing - 1e-9)))
            i1 = min(
                sdf.shape[d] - 1,
                int(np.floor((centre[d] + half[d] - sdf.origin[d]) / sdf.spacing + 1e-9)),
            )
            sl.append(slice(i0, i1 + 1))
        if any(s.stop <= s.start for s in sl):
            continue
        gx, gy, gz = np.meshgrid(axes[0][sl[0]], axes[1][sl[1]], axes[2][sl[2]], indexing="ij")
        pts = np.stack([gx.ravel(), gy.ravel(), gz.ravel()], axis=1)
        inside = (sq.inside_outside(pts) <= 1.0).reshape(gx.shape)
        occ[sl[0], sl[1], sl[2]] |= inside
    return occ


def volume_iou(sqs: list[Superquadric], sdf: SDFGrid) -> float:
    """Voxel IoU between the SQ union (F <= 1 at the grid samples) and the SDF occupancy (sdf <= 0).

    Returns 0 for an empty prediction, and 1 when both sets are empty.
    """
    target = np.asarray(sdf.values) <= 0.0
    pred = superquadric_occupancy(sqs, sdf)
    union = int(np.count_nonzero(pred | target))
    if union == 0:
        return 1.0
    return float(np.count_nonzero(pred & target)) / union


def sampled_volume_iou(
    sqs: list[Superquadric], occupancy: SDFGrid, n: int = 1_000_000, seed: int = 0
) -> float:
    """Volume IoU of the SQ union and the shape, estimated at ``n`` uniform random points.

    Unlike :func:`volume_iou` this does not depend on where the grid planes fall: a face only
    counts as right where it is right. The shape's occupancy at a point is the trilinear
    interpolation of ``occupancy`` (an SDF of the shape, best finer than the fitting grid;
    2x was within 0.003 of 3x on the shared chairs) being <= 0. The points are drawn in the
    box holding both the shape (its inside samples grown by one spacing) and every SQ's
    bounding box, clipped to the grid. Standard error about ``sqrt(iou (1 - iou) / m)``
    with m the points in the union (~0.001 at the default n on the shared chairs).
    """
    if n < 1000:
        raise InvalidInput(f"sampled_volume_iou needs at least 1000 points, got {n}")
    inside = np.argwhere(np.asarray(occupancy.values) <= 0.0)
    boxes = (
        []
        if len(inside) == 0
        else [
            (
                occupancy.origin + occupancy.spacing * (inside.min(axis=0) - 1),
                occupancy.origin + occupancy.spacing * (inside.max(axis=0) + 1),
            )
        ]
    )
    for sq in sqs:
        half = np.abs(sq.object_from_sq[:3, :3]) @ np.asarray(sq.scale)
        boxes.append((sq.object_from_sq[:3, 3] - half, sq.object_from_sq[:3, 3] + half))
    if not boxes:
        return 1.0
    lo = np.maximum(np.min([b[0] for b in boxes], axis=0), occupancy.origin)
    hi = np.minimum(np.max([b[1] for b in boxes], axis=0), occupancy.upper())
    pts = lo + np.random.default_rng(seed).random((n, 3)) * (hi - lo)
    shape = occupancy.sample(pts) <= 0.0
    pred = superquadrics_inside(sqs, pts) if sqs else np.zeros(n, dtype=bool)
    union = int(np.count_nonzero(shape | pred))
    return 1.0 if union == 0 else float(np.count_nonzero(shape & pred)) / union


def union_surface_samples(sqs: list[Superquadric], n: int, seed: int = 0) -> FloatArray:
    """(m, 3) area-uniform samples on the surface of the union of the SQs [m], m <= n.

    Samples on each SQ's surface (area-weighted over the set) that lie inside another SQ are
    dropped: they are not on the union's surface.
    """
    if not sqs:
        raise InvalidInput("no superquadrics to sample")
    meshes = [superquadric_mesh(sq, 48, 96) for sq in sqs]
    areas = np.array([m.area for m in meshes])
    counts = np.floor(n * areas / areas.sum()).astype(int)
    rng = np.random.default_rng(seed)
    parts = []
    for i, (m, c) in enumerate(zip(meshes, counts, strict=True)):
        if c == 0:
            continue
        pts, _ = trimesh.sample.sample_surface(m, int(c), seed=rng)
        keep = np.ones(len(pts), dtype=bool)
        for j, other in enumerate(sqs):
            if j != i:
                keep &= other.inside_outside(pts) > 1.0 - 1e-9
        parts.append(pts[keep])
    return np.concatenate(parts) if parts else np.zeros((0, 3))


def chamfer_distance(
    sqs: list[Superquadric], mesh: trimesh.Trimesh, n: int = 20000, seed: int = 0
) -> float:
    """Symmetric Chamfer distance [m] between the SQ union's surface and the mesh surface.

    ``0.5 * (mean_a min_b |a - b| + mean_b min_a |a - b|)`` over ``n`` area-uniform samples on
    each surface, with a fixed seed.
    """
    if n < 1:
        raise InvalidInput(f"n must be >= 1, got {n}")
    if len(mesh.faces) == 0:
        raise InvalidInput("mesh has no faces")
    rng = np.random.default_rng(seed)
    mesh_pts, _ = trimesh.sample.sample_surface(mesh, n, seed=rng)
    sq_pts = union_surface_samples(sqs, n, seed=int(rng.integers(2**31)))
    if len(sq_pts) == 0:
        raise InvalidInput("the superquadric union has no surface samples")
    d_ms, _ = cKDTree(sq_pts).query(mesh_pts)
    d_sm, _ = cKDTree(mesh_pts).query(sq_pts)
    return float(0.5 * (d_ms.mean() + d_sm.mean()))

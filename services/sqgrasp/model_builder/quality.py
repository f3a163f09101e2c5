"""How close a reconstructed mesh is to the true one: volume IoU on a shared grid."""

from __future__ import annotations

import numpy as np
import trimesh

from ..core.errors import InvalidInput
from ..core.sdf import compute_sdf
from .build import grid_centres


def mesh_volume_iou(a: trimesh.Trimesh, b: trimesh.Trimesh, resolution: int = 64) -> float:
    """Volume IoU in [0, 1] of two meshes [m] (any winding, soups allowed).

    Each mesh's inside is its SDF's negative region (``core.sdf.compute_sdf``, which handles
    open and multi-part meshes); both are sampled at the same ``resolution``^3 points over
    the union of their bounding boxes.
    """
    if len(a.faces) == 0 or len(b.faces) == 0:
        raise InvalidInput("mesh_volume_iou of an empty mesh")
    sa, sb = compute_sdf(a, resolution), compute_sdf(b, resolution)
    lo = np.minimum(a.bounds[0], b.bounds[0])
    hi = np.maximum(a.bounds[1], b.bounds[1])
    grid = grid_centres(lo, hi, resolution)
    in_a, in_b = sa.sample(grid) <= 0.0, sb.sample(grid) <= 0.0
    union = int((in_a | in_b).sum())
    return float((in_a & in_b).sum()) / union if union else 0.0


def mesh_chamfer(a: trimesh.Trimesh, b: trimesh.Trimesh, n: int = 100_000, seed: int = 0) -> float:
    """Symmetric Chamfer distance [m] of two mesh surfaces: ``0.5 * (mean_a min_b |a - b| +
    mean_b min_a |a - b|)`` over ``n`` area-uniform samples on each, seeded."""
    from scipy.spatial import cKDTree

    if len(a.faces) == 0 or len(b.faces) == 0:
        raise InvalidInput("mesh_chamfer of an empty mesh")
    rng = np.random.default_rng(seed)
    pa, _ = trimesh.sample.sample_surface(a, n, seed=rng)
    pb, _ = trimesh.sample.sample_surface(b, n, seed=rng)
    return float(0.5 * (cKDTree(pb).query(pa)[0].mean() + cKDTree(pa).query(pb)[0].mean()))

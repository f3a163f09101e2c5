"""Point clouds for the sampler baselines: from the full mesh, or a single-view ray-cast depth image.

A robot sensor gives points, not normals, so normals are estimated from the cloud (PCA of
the k nearest neighbours) and oriented: toward the camera for a depth cloud, by the mesh's
own face normals for a full-model cloud (which stands in for the several views that built
the model). Clouds are thinned on a voxel grid as GPD does before sampling.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from ..core.errors import InvalidInput
from ..model_builder.camera import SPOT_HAND_CAMERA, Intrinsics, camera_rays

# The reference cut depth at 2 m, which drops most of the 2.4 m outer views (notes 9.1 item 9);
# 4 m keeps every protocol view.
DEPTH_RANGE_M = (0.2, 4.0)


@dataclass(frozen=True)
class Cloud:
    """points, normals : (n, 3) float in the object frame [m]; normals unit length."""

    points: np.ndarray
    normals: np.ndarray


def voxel_downsample(points: np.ndarray, voxel: float) -> np.ndarray:
    """Indices (m,) of one point per occupied ``voxel`` [m] cell (the first, deterministic)."""
    keys = np.floor(points / voxel).astype(np.int64)
    _, first = np.unique(keys, axis=0, return_index=True)
    return np.sort(first)


def estimate_normals(points: np.ndarray, reference: np.ndarray, k: int = 12) -> np.ndarray:
    """PCA normals (n, 3): the least-variance direction of each point's k neighbours.

    ``reference`` (n, 3) gives the side each normal must face (positive dot product).
    """
    if len(points) < 3:
        return np.zeros_like(points)
    k = min(k, len(points))
    _, idx = cKDTree(points).query(points, k=k)
    nb = points[idx] - points[idx].mean(axis=1, keepdims=True)
    cov = np.einsum("nki,nkj->nij", nb, nb)
    _, vecs = np.linalg.eigh(cov)
    normals = vecs[:, :, 0]
    flip = np.einsum("ni,ni->n", normals, reference) < 0
    normals[flip] *= -1
    return normals


def mesh_cloud(
    mesh: trimesh.Trimesh, n_points: int = 100_000, voxel: float = 0.005, seed: int = 0
) -> Cloud:
    """Points sampled on the whole surface (the reference used 100k), thinned to ``voxel``."""
    pts, face = trimesh.sample.sample_surface(mesh, n_points, seed=seed)
    keep = voxel_downsample(pts, voxel)
    pts, ref = np.asarray(pts)[keep], np.asarray(mesh.face_normals)[face[keep]]
    return Cloud(pts, estimate_normals(pts, ref))


def depth_image(
    mesh: trimesh.Trimesh, object_from_camera: np.ndarray, camera: Intrinsics = SPOT_HAND_CAMERA
) -> np.ndarray:
    """Ray-cast z-depth (height, width) [m] of ``mesh`` seen from an OpenCV camera; 0 = no hit."""
    origins, dirs = camera_rays(camera, object_from_camera)
    locs, ray_idx, _ = mesh.ray.intersects_location(origins, dirs, multiple_hits=False)
    depth = np.zeros(camera.width * camera.height)
    # z-depth along the optical axis
    depth[ray_idx] = (locs - object_from_camera[:3, 3]) @ object_from_camera[:3, 2]
    return depth.reshape(camera.height, camera.width)


def depth_cloud(
    mesh: trimesh.Trimesh,
    object_from_camera: np.ndarray,
    camera: Intrinsics = SPOT_HAND_CAMERA,
    depth_range: tuple[float, float] = DEPTH_RANGE_M,
    voxel: float = 0.005,
) -> Cloud:
    """The single-view cloud: depth image -> points in the object frame, normals toward the camera."""
    if not depth_range[0] < depth_range[1]:
        raise InvalidInput(f"depth range must be (near, far) with near < far, got {depth_range}")
    depth = depth_image(mesh, object_from_camera, camera)
    v, u = np.nonzero((depth > depth_range[0]) & (depth < depth_range[1]))
    z = depth[v, u]
    pts_cam = np.stack(
        [(u + 0.5 - camera.cx) / camera.fx * z, (v + 0.5 - camera.cy) / camera.fy * z, z], 1
    )
    pts = pts_cam @ object_from_camera[:3, :3].T + object_from_camera[:3, 3]
    if len(pts) == 0:
        return Cloud(np.zeros((0, 3)), np.zeros((0, 3)))
    pts = pts[voxel_downsample(pts, voxel)]
    return Cloud(pts, estimate_normals(pts, object_from_camera[:3, 3] - pts))

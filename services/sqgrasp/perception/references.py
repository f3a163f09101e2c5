"""The references of object pose estimation for a stored object, made once per object.

A :class:`ReferenceSet` is what locating the object in an image needs of its model: views
with their poses, reduced to the SIFT keypoints that lie on the model and their points in
the object frame (:class:`~.object_pose.LiftedView`), and points with normals sampled on
the mesh for the depth refinement. It is stored as an artifact (``references:sha256:...``,
keyed by the mesh id, the parameters and ``REFERENCES_VERSION``; ``store.codecs``).

Where the views come from:

- a model built from images: those images, with the poses the build recovered (the object
  as the camera saw it);
- an uploaded mesh: views rendered from the mesh (``model_builder.render``) at
  ``n_views`` viewpoints spread over a sphere around it (``camera.sphere_poses``), and
  ``n_views * NEAR_SHARE`` nearer ones on the band a hand camera looks from, showing
  the file's own colours when it has them (vertex or face colours, or a texture sampled
  at the vertices: kept by ``core.mesh_io`` and the store), else the renderer's procedural
  texture. A mesh's colours match photos of the object as far as they are its real colours;
  the procedural texture matches only images made by the same renderer (the simulated hand
  camera of ``sqgrasp robot --sim --camera``, tests, the benchmark) — for a real object
  without colours, build the model from photos.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np
import trimesh
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from ..core.errors import InvalidInput
from ..model_builder.camera import SPOT_HAND_CAMERA, Intrinsics, sphere_poses
from ..model_builder.render import render
from .object_pose import (
    LiftedView,
    ReferenceView,
    StackedDescriptors,
    lift,
    references_from_views,
)

FloatArray = NDArray[np.float64]

# 2: the log-grey SIFT (object_pose.LOG_EPS) and the near views; 3: colour channels' SIFT
REFERENCES_VERSION = "3"
N_VIEWS = 80  # rendered views: ~18 deg apart on the band of the sphere (Settings.reference_views)
# And n_views * NEAR_SHARE views nearer, at NEAR_DISTANCE of the reference distance (a 1.1 m
# table: 1.5 m), on the band a hand camera looks from: a near view's perspective (the near
# edge larger than the far one) is what the far references lack (table, low views at
# 1.2-1.8 m: 17/24 found with the far ones alone, 24/24 with both).
NEAR_SHARE = 0.5
NEAR_DISTANCE = 0.55
NEAR_ELEVATIONS_DEG = (-10.0, 60.0)
SURFACE_SAMPLES = 20_000  # mesh points with normals for the depth refinement
# Texture cubes per largest extent of the object: ~3 cm on a chair, 7 px at 2.5 m.
TEXTURE_CELLS = 24
# The object fills about this share of the image height in a rendered reference.
REFERENCE_FILL = 0.6


def texture_cell(mesh: trimesh.Trimesh) -> float:
    """Side [m] of the procedural texture's cubes on ``mesh``: the rendered references and
    any image meant to match them (the simulated camera) use this one value."""
    return float(mesh.extents.max()) / TEXTURE_CELLS


def reference_distance(mesh: trimesh.Trimesh, intr: Intrinsics = SPOT_HAND_CAMERA) -> float:
    """Camera distance [m] at which the object spans ``REFERENCE_FILL`` of the image height."""
    return float(np.linalg.norm(mesh.extents)) * intr.fy / (REFERENCE_FILL * intr.height)


@dataclass(frozen=True)
class ReferenceSet:
    """Views (keypoints on the model, object frame) and the mesh's surface samples.

    Attributes
    ----------
    views : the lifted reference views.
    surface_points, surface_normals : (m, 3) float [m] / unit, object frame.
    centre : (3,) the centre of the mesh's bounding box; radius: half its diagonal [m].
    source : "rendered" (from the mesh) or "model views" (the images of a built model).
    """

    views: tuple[LiftedView, ...]
    surface_points: FloatArray
    surface_normals: FloatArray
    centre: FloatArray
    radius: float
    source: str

    def __post_init__(self) -> None:
        if not self.views:
            raise InvalidInput("a reference set needs at least one view")
        if self.surface_points.shape != self.surface_normals.shape or self.surface_points.ndim != 2:
            raise InvalidInput("surface points and normals must be two (m, 3) arrays")

    @cached_property
    def surface_tree(self) -> cKDTree:
        """k-d tree of ``surface_points`` (built on first use, kept with the set)."""
        return cKDTree(self.surface_points)

    @cached_property
    def stacked(self) -> StackedDescriptors:
        """The views' descriptors in one matrix (made on first use, kept with the set)."""
        return StackedDescriptors.of(self.views)

    @property
    def keypoints(self) -> int:
        return sum(len(v.points) for v in self.views)


def _surface(mesh: trimesh.Trimesh) -> tuple[FloatArray, FloatArray]:
    points, faces = trimesh.sample.sample_surface(mesh, SURFACE_SAMPLES, seed=0)
    return np.asarray(points, dtype=np.float64), np.asarray(mesh.face_normals[faces], np.float64)


def _assemble(mesh: trimesh.Trimesh, views: list[ReferenceView], source: str) -> ReferenceSet:
    points, normals = _surface(mesh)
    lo, hi = mesh.bounds
    return ReferenceSet(
        tuple(lift(v) for v in views),
        points,
        normals,
        0.5 * (lo + hi),
        0.5 * float(np.linalg.norm(hi - lo)),
        source,
    )


def rendered_references(
    mesh: trimesh.Trimesh,
    intr: Intrinsics = SPOT_HAND_CAMERA,
    n_views: int = N_VIEWS,
    progress: Any = None,
) -> ReferenceSet:
    """References of an uploaded mesh (object frame, metres): ``n_views`` renders with its
    own colours, or the procedural texture of :func:`texture_cell` when it has none, from
    :func:`reference_distance`, then ``n_views * NEAR_SHARE`` from ``NEAR_DISTANCE`` of it."""
    centre = mesh.bounds.mean(axis=0)
    cell = texture_cell(mesh)
    views = []
    far = reference_distance(mesh, intr)
    poses = sphere_poses(n_views, far, target=centre)
    n_far = len(poses)
    near = int(n_views * NEAR_SHARE)
    if near:
        poses += sphere_poses(near, NEAR_DISTANCE * far, centre, NEAR_ELEVATIONS_DEG)
    for i, pose in enumerate(poses):
        rgb, depth = render(mesh, intr, pose, cell=cell)
        # Far views: upsampled SIFT (references are made once, and their finer keypoints are
        # what far, small views of the object match); near views: the object is large.
        views.append(ReferenceView(rgb, depth, pose, intr, upsample=i < n_far))
        if progress is not None:
            progress((i + 1) / len(poses), f"reference view {i + 1}/{len(poses)}")
    return _assemble(mesh, views, "rendered")


def model_view_references(mesh: trimesh.Trimesh, model_views: Any) -> ReferenceSet:
    """References of a model built from images: its own views (``Engine.model_views``)."""
    views = references_from_views(
        mesh,
        model_views.names,
        model_views.data,
        model_views.object_from_camera,
        Intrinsics(**model_views.intrinsics),
    )
    return _assemble(mesh, views, "model views")

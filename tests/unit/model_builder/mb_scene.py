"""Constants and helpers of the model-builder tests' synthetic scenes (a module with a
unique name: ``from conftest import ...`` would pick up whichever conftest was imported
first)."""

from __future__ import annotations

import numpy as np
import trimesh

from sqgrasp.model_builder.camera import Intrinsics, camera_rays
from sqgrasp.model_builder.coarse_to_fine import TrainingViews
from sqgrasp.model_builder.render import render

BOX_EXTENTS = (0.4, 0.3, 0.2)
# 96 x 72 px with a 70-degree horizontal field of view.
SMALL = Intrinsics(96, 72, 68.0, 68.0, 48.0, 36.0)
# Rings below and above: without low views the underside is never seen and stays solid.
ELEVATIONS = (-35.0, 5.0, 45.0)


def true_depth_views(
    mesh: trimesh.Trimesh, poses: list[np.ndarray], held_out: tuple[int, ...] = ()
) -> tuple[TrainingViews, list[np.ndarray]]:
    """``mesh`` rendered at ``SMALL`` from each world_from_camera (4, 4) of ``poses``: the
    training views (images, masks, poses) and per view the true ray distances (72, 96) [m]
    to the surface (inf off the object)."""
    ims, masks, depths = [], [], []
    for pose in poses:
        rgb, z = render(mesh, SMALL, pose)
        _, d = camera_rays(SMALL, pose)
        along_axis = (d @ pose[:3, :3])[:, 2].reshape(z.shape)  # z-depth per unit distance
        ims.append(rgb)
        masks.append(z > 0)
        depths.append(np.where(z > 0, z / along_axis, np.inf))
    return TrainingViews(ims, masks, poses, SMALL, held_out), depths

"""Synthetic scenes and views for tests, benches and the evaluation harness.

``views`` renders a mesh from given poses and encodes each view as PNG, ready for
``build.build_model``; ``on_textured_ground`` puts an object on a textured floor slab, the
kind of scene SIFT (and so pycolmap) can match across views, unlike an object alone on a
plain background.
"""

from __future__ import annotations

import io

import numpy as np
import trimesh
from numpy.typing import NDArray
from PIL import Image

from .build import ImageInput
from .camera import Intrinsics
from .render import render


def encode_png(rgb: NDArray[np.uint8]) -> bytes:
    """(h, w, 3) uint8 -> PNG bytes."""
    buf = io.BytesIO()
    Image.fromarray(rgb).save(buf, format="PNG")
    return buf.getvalue()


def views(
    mesh: trimesh.Trimesh,
    intr: Intrinsics,
    poses: list[NDArray[np.float64]],
    with_poses: bool = True,
    background: float = 1.0,
    cell: float | None = None,
) -> list[ImageInput]:
    """One PNG ``ImageInput`` per world_from_camera (4, 4) pose; ``cell``: texture period [m]."""
    out = []
    for i, pose in enumerate(poses):
        rgb, _ = render(mesh, intr, pose, background=background, cell=cell)
        out.append(ImageInput(f"view{i:03d}.png", encode_png(rgb), pose if with_poses else None))
    return out


def on_textured_ground(
    mesh: trimesh.Trimesh, size: float, thickness: float = 0.01
) -> trimesh.Trimesh:
    """``mesh`` with a square floor slab of side ``size`` [m] whose top is at the mesh's lowest z."""
    ground = trimesh.creation.box((size, size, thickness))
    centre = mesh.bounds.mean(axis=0)
    ground.apply_translation([centre[0], centre[1], mesh.bounds[0, 2] - 0.5 * thickness])
    return trimesh.util.concatenate([mesh, ground])

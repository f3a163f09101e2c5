"""Synthetic scenes and views for tests, benches and the evaluation harness.

``views`` renders a mesh from given poses and encodes each view as PNG, ready for
``build.build_model``; ``room_capture`` renders a whole capture of an object standing in a
textured room (floor and walls, a seeded light), with the true poses and object masks: the
kind of scene SIFT (and so pycolmap) can match across views, unlike an object alone on a
plain background.
"""

from __future__ import annotations

import io
from dataclasses import dataclass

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


@dataclass(frozen=True)
class Capture:
    """A synthetic capture of an object standing in a textured room.

    images : one PNG ``ImageInput`` per view (poses attached when asked for). poses :
    world_from_camera (4, 4) [m, OpenCV axes] of each view, the truth. masks : (h, w) bool
    per view, the object's pixels. light : the unit direction towards the light (3,).
    world_from_object : (4, 4) [m] where the object's own frame (the mesh as given) stands
    in the room's (a translation: the object is moved to stand on the floor at the origin).
    """

    images: list[ImageInput]
    poses: list[NDArray[np.float64]]
    masks: list[NDArray[np.bool_]]
    light: NDArray[np.float64]
    world_from_object: NDArray[np.float64]


def textured_room(
    mesh: trimesh.Trimesh, room: float = 6.0, height: float = 2.6, plain: bool = False
) -> tuple[trimesh.Trimesh, NDArray[np.float64]]:
    """``mesh`` (standing on z = 0) in a square room of side ``room`` [m] with walls
    ``height`` tall, and the texture period of each face [m] (n_faces,): the object's own
    (its largest extent / 12), 5 cm tiles on the floor, 12 cm on the walls. ``plain``: every
    face one colour (a capture SIFT cannot match), by a period larger than the room."""
    t = 0.05
    parts = [mesh]
    floor = trimesh.creation.box((room, room, t))
    floor.apply_translation([0.0, 0.0, -t / 2])
    parts.append(floor)
    for axis in range(2):
        for side in (-1.0, 1.0):
            ext = [room, room, height]
            ext[axis] = t
            wall = trimesh.creation.box(ext)
            centre = [0.0, 0.0, height / 2]
            centre[axis] = side * (room / 2 + t / 2)
            wall.apply_translation(centre)
            parts.append(wall)
    cells = np.concatenate(
        [
            np.full(len(mesh.faces), float(mesh.extents.max()) / 12.0),
            np.full(len(floor.faces), 0.05),
            np.full(4 * 12, 0.12),
        ]
    )
    if plain:
        cells[:] = 4.0 * room  # one cell spans everything: one colour per part
    return trimesh.util.concatenate(parts), cells


def room_capture(
    mesh: trimesh.Trimesh,
    intr: Intrinsics,
    n_views: int,
    seed: int = 0,
    elevations_deg: tuple[float, ...] = (15.0, 35.0, 55.0),
    with_poses: bool = False,
    plain: bool = False,
) -> Capture:
    """Views of ``mesh`` (metres; it is moved to stand on the floor z = 0 at the origin,
    its frame otherwise kept) in a textured room, as a phone or Spot's hand camera takes
    them walking around it: rings at ``elevations_deg`` above the object's centre, the
    radius putting its bounding sphere in 90 % of the narrower field of view, the orbit
    and the light direction (elevation 35-70 deg, any azimuth) drawn from ``seed``.
    Poses go with the images only when ``with_poses``; the truth is in ``poses`` anyway,
    in the frame where the floor is z = 0 and the object's bounding-box centre is above
    the origin."""
    from .camera import orbit_poses

    rng = np.random.default_rng(seed)
    obj = mesh.copy()
    centre = obj.bounds.mean(axis=0)
    shift = [-centre[0], -centre[1], -obj.bounds[0, 2]]
    world_from_object = trimesh.transformations.translation_matrix(shift)
    obj.apply_translation(shift)
    target = obj.bounds.mean(axis=0)
    half_fov = np.arctan(0.5 * min(intr.height / intr.fy, intr.width / intr.fx))
    radius = 0.5 * float(np.linalg.norm(obj.extents)) / np.sin(0.9 * half_fov)
    turn = rng.uniform(0.0, 2.0 * np.pi)
    about_z = trimesh.transformations.rotation_matrix(turn, [0.0, 0.0, 1.0], point=target)
    poses = [about_z @ p for p in orbit_poses(n_views, radius, elevations_deg, target=target)]
    az, el = rng.uniform(0.0, 2.0 * np.pi), np.radians(rng.uniform(35.0, 70.0))
    light = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    scene, cells = textured_room(obj, plain=plain)
    images, masks = [], []
    for i, pose in enumerate(poses):
        rgb, _ = render(scene, intr, pose, cell=cells, light=light, ambient=0.4)
        images.append(ImageInput(f"view{i:03d}.png", encode_png(rgb), pose if with_poses else None))
        # Nothing stands between the cameras and the object: its silhouette is the mask.
        masks.append(render(obj, intr, pose)[1] > 0)
    return Capture(images, poses, masks, light, world_from_object)

"""The "built" variant: render views of the ground truth, run the model builder, use its mesh.

Where ``degrade.reconstruct_like_nerf`` imitates what a NeRF pipeline returns, this variant
runs the real one of this project (``model_builder.build.build_model``) on synthetic captures:

1. ``BuildParams.n_views`` camera poses on rings around the object's bounding-box centre, at
   elevations from just above the centre's height to well above it (the object stands on the
   floor, so no camera looks from below; the underside then stays as solid as the visual hull
   leaves it, as for a real capture), the whole orbit turned about the vertical by a seeded
   angle. The ring radius puts the bounding sphere in 90 % of the narrower field of view;
2. each view ray-cast from the ground truth (textured, Lambert) at the Spot hand camera's
   intrinsics scaled to ``width`` pixels, on the plain white background ``build_model`` expects;
3. ``build_model`` with the known poses (metres, the object's frame) and a seeded torch field
   on the CPU, so the mesh repeats bit for bit with the seed.

The mesh comes back in the object's frame, in metres, so ground truth and model share frames.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import torch
import trimesh

from ..core.errors import InvalidInput
from ..model_builder.build import MIN_IMAGES, BuildOptions, build_model
from ..model_builder.camera import SPOT_HAND_CAMERA, Intrinsics, orbit_poses
from ..model_builder.radiance_field import FieldParams
from ..model_builder.synthetic import views


@dataclass(frozen=True)
class BuildParams:
    """Capture and build settings of the "built" variant.

    n_views : rendered views (>= 3). width : image width [px]; the height is 3/4 of it (the
        Spot hand camera's 640 x 480 scaled). elevations_deg : camera rings [deg] above the
        bounding-box centre, each in [0, 85]. resolution, iterations, samples_per_ray,
        rays_per_batch : the radiance field's (``FieldParams``). threads : torch intra-op
        threads during the build (restored after). device : torch device ("cpu" keeps the
        result bit-identical between machines; "auto" takes a GPU when there is one).
    """

    n_views: int = 24
    width: int = 128
    elevations_deg: tuple[float, ...] = (10.0, 35.0, 60.0)
    resolution: int = 64
    iterations: int = 200
    samples_per_ray: int = 48
    rays_per_batch: int = 2048
    threads: int = 2
    device: str = "cpu"

    def __post_init__(self) -> None:
        if self.n_views < MIN_IMAGES:
            raise InvalidInput(f"the built variant needs >= {MIN_IMAGES} views, got {self.n_views}")
        if not 16 <= self.width <= 640:
            raise InvalidInput(f"build image width must be in [16, 640] px, got {self.width}")
        if not self.elevations_deg or not all(0.0 <= e <= 85.0 for e in self.elevations_deg):
            raise InvalidInput(
                f"build elevations must be in [0, 85] deg (the object stands on the floor), "
                f"got {self.elevations_deg}"
            )
        if self.threads < 1:
            raise InvalidInput(f"build threads must be >= 1, got {self.threads}")
        self.field(0)  # validates the field's settings

    def intrinsics(self) -> Intrinsics:
        """The Spot hand camera scaled to ``width`` pixels."""
        return SPOT_HAND_CAMERA.scaled(self.width / SPOT_HAND_CAMERA.width)

    def field(self, seed: int) -> FieldParams:
        return FieldParams(
            resolution=self.resolution,
            samples_per_ray=self.samples_per_ray,
            rays_per_batch=self.rays_per_batch,
            iterations=self.iterations,
            seed=seed,
            device=self.device,
        )


def capture_poses(
    mesh: trimesh.Trimesh, intr: Intrinsics, params: BuildParams, seed: int
) -> list[np.ndarray]:
    """``params.n_views`` object_from_camera (4, 4) poses [m, OpenCV axes] looking at the
    bounding-box centre of ``mesh``, the orbit turned about +z by a seeded angle."""
    centre = mesh.bounds.mean(axis=0)
    half_fov = np.arctan(0.5 * intr.height / intr.fy)
    radius = 0.5 * float(np.linalg.norm(mesh.extents)) / np.sin(0.9 * half_fov)
    turn = np.random.default_rng(seed).uniform(0.0, 2.0 * np.pi)
    about_z = trimesh.transformations.rotation_matrix(turn, [0.0, 0.0, 1.0], point=centre)
    return [
        about_z @ p
        for p in orbit_poses(params.n_views, radius, params.elevations_deg, target=centre)
    ]


def build_from_views(
    mesh: trimesh.Trimesh, seed: int, params: BuildParams, name: str = "model"
) -> tuple[trimesh.Trimesh, dict[str, float]]:
    """The model builder's mesh [m, ``mesh``'s frame] of rendered views of ``mesh``.

    Returns the mesh and seconds per stage: ``render`` and the builder's own stages
    (``poses``, ``hull``, ``train``, ``carve``, ``mesh``). Raises the builder's InvalidInput
    when nothing opaque comes back (e.g. an object thinner than a voxel everywhere).
    """
    intr = params.intrinsics()
    t0 = time.perf_counter()
    images = views(mesh, intr, capture_poses(mesh, intr, params, seed), background=1.0)
    seconds = {"render": time.perf_counter() - t0}
    opts = BuildOptions(name=name, max_image_side=params.width, field=params.field(seed))
    before = torch.get_num_threads()
    torch.set_num_threads(params.threads)
    try:
        res = build_model(images, intr, opts)
    finally:
        torch.set_num_threads(before)
    seconds.update({k: float(v) for k, v in res.info["seconds"].items()})
    return res.mesh, seconds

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

With ``BuildParams.capture == "room"`` (``sqgrasp eval --built-capture room``) the capture is
the pose-free one instead, as a phone or Spot's hand camera takes it:

1. the object standing in the textured room (``synthetic.room_capture``: floor and walls, a
   seeded light, rings at ``elevations_deg`` around it);
2. ``build_model`` with NO poses and NO masks: pycolmap registers the views, the object is
   isolated without masks by the region the cameras look at (``model_builder.isolate``), and
   the metric scale comes from the known distance between the cameras of view 0 and the
   view farthest from it (the capture's truth, as a tape measure or an odometer gives it);
3. the mesh, metric in pycolmap's frame, is brought into the object's frame by the rigid
   motion that best maps the build's recovered camera centres onto the true ones
   (``poses.align_cameras``; the known distance's scale is kept, not refitted, and the
   similarity's own scale factor is reported). Its residual is reported; over 5 % of the
   ring's radius the build counts as failed (the recovered cameras are not the capture's).

The mesh comes back in the object's frame, in metres, so ground truth and model share frames.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np
import torch
import trimesh

from ..core.errors import FailedPrecondition, InvalidInput
from ..model_builder.build import MIN_IMAGES, BuildOptions, BuildResult, ImageInput, build_model
from ..model_builder.camera import SPOT_HAND_CAMERA, Intrinsics, orbit_poses
from ..model_builder.poses import CameraAlignment, align_cameras
from ..model_builder.radiance_field import FieldParams
from ..model_builder.synthetic import room_capture, views

#: How the built variant captures its views: "plain" (known poses, the object alone on a
#: plain background) or "room" (pose-free: the object in the textured room, no masks).
CAPTURES: tuple[str, ...] = ("plain", "room")

#: A room build whose recovered camera centres lie further than this share of the ring's
#: radius (RMS) from the true ones after the alignment failed: its frame is not the capture's.
MAX_ALIGN_RMS_SHARE = 0.05


@dataclass(frozen=True)
class BuildParams:
    """Capture and build settings of the "built" variant.

    n_views : rendered views (>= 3). width : image width [px]; the height is 3/4 of it (the
        Spot hand camera's 640 x 480 scaled). elevations_deg : camera rings [deg] above the
        bounding-box centre, each in [0, 85]. resolution, iterations, samples_per_ray,
        rays_per_batch : the radiance field's (``FieldParams``). threads : torch intra-op
        threads during the build (restored after). device : torch device ("cpu" keeps the
        result bit-identical between machines; "auto" takes a GPU when there is one).
        capture : "plain" (known poses on the plain background) or "room" (pose-free, in the
        textured room; see the module docstring).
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
    capture: str = "plain"

    def __post_init__(self) -> None:
        if self.capture not in CAPTURES:
            raise InvalidInput(f"build capture must be one of {CAPTURES}, got {self.capture!r}")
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


@dataclass(frozen=True)
class BuildRecord:
    """How one built model came about (the report's rows).

    capture : "plain" or "room". views : views captured. registered : views the build posed
    (all of them with known poses; pycolmap's count in the room). isolation, scale_source :
    the build's own record (``BuildResult.info``). align_rms_m, align_max_m : the recovered
    camera centres' residual [m] after the alignment to the true ones (NaN with known poses).
    align_scale : the similarity's scale factor between them (1 when the known distance's
    metric scale is right; NaN with known poses). floor_plane : the floor the build found
    under the object (``Isolation.floor_plane``), (a, b, c, d) in the object's frame [m],
    or None (no region isolation: the plain capture has no floor).
    """

    capture: str
    views: int
    registered: int
    isolation: str
    scale_source: str
    align_rms_m: float = float("nan")
    align_max_m: float = float("nan")
    align_scale: float = float("nan")
    floor_plane: tuple[float, float, float, float] | None = None


def _record(
    res: BuildResult, params: BuildParams, align: CameraAlignment | None = None
) -> BuildRecord:
    """The ``BuildRecord`` of a build on ``params``' capture (``align``: the pose-free one's)."""
    nan = float("nan")
    return BuildRecord(
        params.capture,
        params.n_views,
        int(res.info["registered"]),
        str(res.info["isolation"]),
        str(res.info["scale_source"]),
        nan if align is None else align.rms_m,
        nan if align is None else align.max_m,
        nan if align is None else align.scale,
    )


def _moved_plane(plane: object, b_from_a: np.ndarray) -> tuple[float, float, float, float]:
    """The plane (a, b, c, d) of frame A (unit normal) in frame B, given the rigid (4, 4)
    ``b_from_a``: the normal turns with the rotation, the offset follows the translation."""
    abcd = np.asarray(plane, dtype=np.float64)
    normal = b_from_a[:3, :3] @ abcd[:3]
    a, b, c = (float(v) for v in normal)
    return (a, b, c, float(abcd[3] - normal @ b_from_a[:3, 3]))


def _build(
    images: list[ImageInput], intr: Intrinsics, opts: BuildOptions, threads: int
) -> BuildResult:
    before = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        return build_model(images, intr, opts)
    finally:
        torch.set_num_threads(before)


def build_from_views(
    mesh: trimesh.Trimesh, seed: int, params: BuildParams, name: str = "model"
) -> tuple[trimesh.Trimesh, dict[str, float], BuildRecord]:
    """The model builder's mesh [m, ``mesh``'s frame] of rendered views of ``mesh``, on the
    capture ``params.capture`` (module docstring).

    Returns the mesh, seconds per stage (``render`` and the builder's own stages: ``poses``,
    which holds pycolmap and the isolation in the room, ``hull``, ``train``, ``carve``,
    ``mesh``) and the ``BuildRecord``. Raises the builder's InvalidInput when nothing opaque
    comes back (e.g. an object thinner than a voxel everywhere), FailedPrecondition when
    pycolmap registers too few views, the object cannot be isolated or the recovered cameras
    do not align with the true ones.
    """
    intr = params.intrinsics()
    opts = BuildOptions(name=name, max_image_side=params.width, field=params.field(seed))
    t0 = time.perf_counter()
    if params.capture == "room":
        return _room_build(mesh, seed, params, intr, opts)
    images = views(mesh, intr, capture_poses(mesh, intr, params, seed), background=1.0)
    seconds = {"render": time.perf_counter() - t0}
    res = _build(images, intr, opts, params.threads)
    seconds.update({k: float(v) for k, v in res.info["seconds"].items()})
    return res.mesh, seconds, _record(res, params)


def _room_build(
    mesh: trimesh.Trimesh, seed: int, params: BuildParams, intr: Intrinsics, opts: BuildOptions
) -> tuple[trimesh.Trimesh, dict[str, float], BuildRecord]:
    """The pose-free build of ``build_from_views`` (module docstring, "room")."""
    t0 = time.perf_counter()
    cap = room_capture(mesh, intr, params.n_views, seed=seed, elevations_deg=params.elevations_deg)
    seconds = {"render": time.perf_counter() - t0}
    # The known distance: view 0's camera to the one farthest from it (across the orbit), the
    # longest baseline, so the scale's relative error is the smallest.
    eyes = np.array([p[:3, 3] for p in cap.poses])
    gaps = np.linalg.norm(eyes - eyes[0], axis=1)
    i, j = 0, int(np.argmax(gaps))
    known = float(gaps[j])
    opts = replace(opts, camera_distance=(i, j, known))
    unposed = [ImageInput(v.name, v.data) for v in cap.images]  # no poses, no masks
    res = _build(unposed, intr, opts, params.threads)
    seconds.update({k: float(v) for k, v in res.info["seconds"].items()})
    t1 = time.perf_counter()
    # The mesh is metric in pycolmap's frame: the rigid motion of the build's own camera
    # centres onto the true ones takes it to the room, the capture's translation to the
    # object's frame. The scale stays the known distance's (the similarity's is reported).
    align = align_cameras(res.world_from_camera, list(cap.poses), fit_scale=False)
    record = _record(res, params, align)
    target = cap.world_from_object[:3, :3] @ mesh.bounds.mean(axis=0) + cap.world_from_object[:3, 3]
    ring = float(np.mean([np.linalg.norm(p[:3, 3] - target) for p in cap.poses]))
    if not align.rms_m <= MAX_ALIGN_RMS_SHARE * ring:
        raise FailedPrecondition(
            f"the build's {align.pairs} registered cameras do not align with the capture's: "
            f"centres {1000 * align.rms_m:.0f} mm RMS apart after the best rigid motion "
            f"(over {100 * MAX_ALIGN_RMS_SHARE:.0f} % of the {ring:.2f} m ring)"
        )
    object_from_build = np.linalg.inv(cap.world_from_object) @ align.to_known
    model = res.mesh.copy()
    model.apply_transform(object_from_build)
    region = res.info.get("region")
    if isinstance(region, dict) and "floor_plane" in region:
        record = replace(record, floor_plane=_moved_plane(region["floor_plane"], object_from_build))
    seconds["align"] = time.perf_counter() - t1
    return model, seconds, record


#: The pose-free capture's settings (``sqgrasp eval --built-capture room``): 60 views of
#: 256 x 192 px on three rings (what pycolmap and the isolation were measured on, chair2:
#: 60 of 60 registered), the sparse field at 128 cells (three levels, 32 -> 128), 900 steps of
#: 1024 rays.
ROOM_BUILD = BuildParams(
    n_views=60,
    width=256,
    elevations_deg=(15.0, 35.0, 55.0),
    resolution=128,
    iterations=900,
    rays_per_batch=1024,
    capture="room",
)

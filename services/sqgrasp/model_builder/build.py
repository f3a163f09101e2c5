"""Images -> metric mesh: decode, poses (given or pycolmap), fit a voxel radiance field,
extract the surface with marching cubes, clean it, scale it to metres.

The views show one object on a plain background (grey level ``FieldParams.background``),
as masked captures are; views of a textured scene are reduced to that first, by the masks
given or, without them, by ``isolate`` (the region the cameras look at, floor and walls
removed). Stages:

1. the object box from the optical axes and the foreground pixels;
2. the visual hull of the silhouettes on the field's grid (``BuildOptions.hull``): the
   density starts empty outside it, rays are sampled only in its bounding box, and only the
   pixels whose rays can meet it are trained (a 10x smaller set for a compact object);
3. the radiance field (``radiance_field.train_field``) on the chosen torch device;
4. carving: each view's depth from the field frees the voxels it sees past, which also
   closes the unseen inside (a density threshold gives a hollow shell);
5. marching cubes of the solid, floaters dropped, Taubin smoothing, scaled to metres.

Measured with ``bench/bench_model.py`` (24 views of 128 x 96 px, 64^3, 200 steps, CPU): a
0.4 x 0.3 x 0.2 m box comes back with volume IoU 0.946 and bounds within 1.2 cm (the
dense variant without the hull: 0.48, bounds 21 cm off); the shared chair2 0.50 (its thin
legs are a voxel or two at this grid).
"""

from __future__ import annotations

import io
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any

import numpy as np
import trimesh
from numpy.typing import NDArray
from PIL import Image, UnidentifiedImageError

from ..core.errors import FailedPrecondition, InvalidInput
from ..core.transforms import check_transform
from .camera import Intrinsics, camera_rays, look_at_point
from .coarse_to_fine import TrainingViews, surface_values, train_coarse_to_fine
from .radiance_field import FieldParams, Rays, VoxelRadianceField, select_device, train_field
from .sparse_field import Lattice

if TYPE_CHECKING:
    from .isolate import Isolation

log = logging.getLogger(__name__)
Progress = Callable[[float, str], None]

MIN_IMAGES = 3
MAX_IMAGES = 400


@dataclass(frozen=True)
class ImageInput:
    """One view: encoded PNG/JPEG bytes and, optionally, world_from_camera (OpenCV axes)."""

    name: str
    data: bytes
    world_from_camera: NDArray[np.float64] | None = None


@dataclass(frozen=True)
class BuildOptions:
    name: str = "model"
    metres_per_unit: float = 1.0  # scale of the poses (or of the SfM frame) to metres
    max_image_side: int = 128  # images are downscaled to this for training (CPU budget)
    field: FieldParams = field(default_factory=FieldParams)
    smooth_iterations: int = 5  # Taubin, as the reference's README uses
    min_component_ratio: float = 0.02  # drop floaters smaller than this share of the faces
    hull: bool = (
        True  # visual-hull prior from the silhouettes; False: the dense, prior-free variant
    )
    # (i, j, metres): the known distance between the cameras of views i and j, which sets
    # the scale of SfM poses (instead of metres_per_unit)
    camera_distance: tuple[int, int, float] | None = None

    def __post_init__(self) -> None:
        if not (np.isfinite(self.metres_per_unit) and self.metres_per_unit > 0):
            raise InvalidInput(f"metres_per_unit must be > 0, got {self.metres_per_unit}")
        if self.camera_distance is not None and not (
            np.isfinite(self.camera_distance[2]) and self.camera_distance[2] > 0
        ):
            raise InvalidInput(f"camera_distance must be > 0 m, got {self.camera_distance[2]}")


@dataclass(frozen=True)
class BuildResult:
    mesh: trimesh.Trimesh  # metres, in the poses' world frame
    world_from_camera: list[NDArray[np.float64] | None]  # metres
    info: dict[str, Any]


def decode_image(img: ImageInput, intr: Intrinsics) -> NDArray[np.uint8]:
    try:
        im = Image.open(io.BytesIO(img.data))
        im.load()
    except (UnidentifiedImageError, OSError) as err:
        raise InvalidInput(f"image {img.name!r} is not a readable PNG/JPEG: {err}") from None
    arr = np.asarray(im.convert("RGB"))
    if arr.shape[:2] != (intr.height, intr.width):
        raise InvalidInput(
            f"image {img.name!r} is {arr.shape[1]}x{arr.shape[0]}, "
            f"the intrinsics say {intr.width}x{intr.height}"
        )
    return arr


def foreground_mask(image: NDArray[np.uint8], background: float) -> NDArray[np.bool_]:
    """(h, w) True where an (h, w, 3) uint8 view differs from the plain background grey
    ``background`` in [0, 1] by more than 12 levels in some channel."""
    return np.abs(image.astype(np.float64) - background * 255.0).max(axis=2) > 12.0


def object_box(
    poses: list[NDArray[np.float64]],
    masks: list[NDArray[np.bool_]],
    intr: Intrinsics,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Cube (lower, upper (3,), world units) around the object: centred on the point nearest
    every optical axis, with a radius that covers every foreground pixel's ray in each view."""
    centre = look_at_point(poses)
    radius = 0.0
    for p, fg in zip(poses, masks, strict=True):
        if not fg.any():
            continue
        v, u = np.nonzero(fg)
        rays = np.stack(
            [(u + 0.5 - intr.cx) / intr.fx, (v + 0.5 - intr.cy) / intr.fy, np.ones_like(u, float)],
            1,
        )
        rays /= np.linalg.norm(rays, axis=1, keepdims=True)
        to_c = p[:3, :3].T @ (centre - p[:3, 3])
        dist = np.linalg.norm(to_c)
        cos = np.clip(rays @ (to_c / dist), -1.0, 1.0)
        radius = max(radius, dist * float(np.sin(np.arccos(cos.min()))))
    if radius <= 0:
        raise InvalidInput("no foreground pixels: every image is plain background")
    r = 1.15 * radius
    return centre - r, centre + r


def grid_centres(
    lower: NDArray[np.float64], upper: NDArray[np.float64], resolution: int
) -> NDArray[np.float64]:
    """(R^3, 3) grid vertices of the box, C order over [x, y, z] (z fastest)."""
    axes = [np.linspace(lower[d], upper[d], resolution) for d in range(3)]
    gx, gy, gz = np.meshgrid(*axes, indexing="ij")
    return np.stack([gx.ravel(), gy.ravel(), gz.ravel()], axis=1)


def project(
    points: NDArray[np.float64],
    world_from_camera: NDArray[np.float64],
    intr: Intrinsics,
) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.bool_], NDArray[np.float64]]:
    """Pixel column u, row v (n,), in-image mask (n,) and distance from the camera (n,) of
    (n, 3) world points; points behind the camera are never in the image."""
    cam = (points - world_from_camera[:3, 3]) @ world_from_camera[:3, :3]
    z = cam[:, 2]
    front = z > 1e-6
    safe_z = np.where(front, z, 1.0)
    u = np.floor(intr.fx * cam[:, 0] / safe_z + intr.cx).astype(np.int64)
    v = np.floor(intr.fy * cam[:, 1] / safe_z + intr.cy).astype(np.int64)
    ok = front & (u >= 0) & (u < intr.width) & (v >= 0) & (v < intr.height)
    return u, v, ok, np.linalg.norm(cam, axis=1)


def visual_hull(
    poses: list[NDArray[np.float64]],
    masks: list[NDArray[np.bool_]],
    intr: Intrinsics,
    lower: NDArray[np.float64],
    upper: NDArray[np.float64],
    resolution: int,
) -> NDArray[np.bool_]:
    """(R, R, R) [x, y, z]: grid vertices that project onto foreground in every view that sees
    them. The masks are dilated by about a voxel's footprint first, so the hull contains the
    object even where the vertex lattice straddles the silhouette."""
    from scipy import ndimage

    centres = grid_centres(lower, upper, resolution)
    voxel = float((upper - lower).max()) / (resolution - 1)
    keep = np.ones(len(centres), dtype=bool)
    for world_from_camera, fg in zip(poses, masks, strict=True):
        u, v, ok, dist = project(centres, world_from_camera, intr)
        grow = int(np.ceil(intr.fx * voxel / max(float(dist.min()), 1e-9)))
        grown = ndimage.binary_dilation(fg, iterations=max(1, grow))
        seen_fg = np.ones(len(centres), dtype=bool)
        seen_fg[ok] = grown[v[ok], u[ok]]
        keep &= seen_fg
    return keep.reshape(resolution, resolution, resolution)


def carve_solid(
    rf: VoxelRadianceField,
    poses: list[NDArray[np.float64]],
    intr: Intrinsics,
    resolution: int,
    n_samples: int,
    margin_voxels: float = 1.0,
) -> NDArray[np.bool_]:
    """Occupancy (R, R, R) indexed [x, y, z] of the object as a solid.

    A radiance field leaves the unseen inside of an object unconstrained (often empty), so
    thresholding its density gives a hollow, gappy shell. Instead each view's depth map is
    rendered from the field, and a voxel is free space when some view sees past it
    (depth at its pixel beyond it by more than ``margin_voxels``; background pixels have
    infinite depth, which also carves the visual hull). What no view carves is the object.
    """
    lower, upper = (
        rf.lower.cpu().numpy().astype(np.float64),
        rf.upper.cpu().numpy().astype(np.float64),
    )
    centres = grid_centres(lower, upper, resolution)
    voxel = float((upper - lower).max()) / (resolution - 1)
    free = np.zeros(len(centres), dtype=bool)
    for world_from_camera in poses:
        o, d = camera_rays(intr, world_from_camera)
        depth = rf.render_depth(Rays.from_numpy(o, d), n_samples).numpy()
        depth = depth.reshape(intr.height, intr.width)
        u, v, ok, dist = project(centres, world_from_camera, intr)
        seen_depth = np.full(len(centres), -np.inf)
        seen_depth[ok] = depth[v[ok], u[ok]]
        free |= ok & (dist < seen_depth - margin_voxels * voxel)
    return ~free.reshape(resolution, resolution, resolution)


def extract_mesh(
    solid: NDArray[np.bool_],
    lower: NDArray[np.float64],
    upper: NDArray[np.float64],
    opts: BuildOptions,
) -> trimesh.Trimesh:
    """Marching cubes of a lightly blurred occupancy, floaters removed, Taubin-smoothed."""
    from scipy import ndimage

    if not solid.any():
        raise InvalidInput(
            "the radiance field has no opaque region: nothing to mesh "
            "(poses wrong, or the object is not in view)"
        )
    spacing = (upper - lower) / (np.asarray(solid.shape) - 1)
    occupancy = ndimage.gaussian_filter(np.pad(solid, 1).astype(np.float64), sigma=0.6)
    return _level_set_mesh(occupancy, 0.5, lower - spacing, spacing, opts)


def extract_surface(
    values: NDArray[np.float32], lattice: Lattice, opts: BuildOptions
) -> trimesh.Trimesh:
    """The zero level of the signed ``values`` (nx, ny, nz) [world units, positive inside]
    on ``lattice`` (``coarse_to_fine.surface_values``), cleaned like ``extract_mesh``."""
    if not (values > 0).any():
        raise InvalidInput(
            "the radiance field has no opaque region: nothing to mesh "
            "(poses wrong, or the object is not in view)"
        )
    padded = np.pad(values, 1, constant_values=float(values.min()))
    spacing = np.full(3, lattice.voxel)
    return _level_set_mesh(padded, 0.0, lattice.lower - spacing, spacing, opts)


def _level_set_mesh(
    volume: NDArray[np.floating],
    level: float,
    origin: NDArray[np.float64],
    spacing: NDArray[np.float64],
    opts: BuildOptions,
) -> trimesh.Trimesh:
    """Marching cubes of ``volume`` at ``level`` (inside above it), its vertex 0 at
    ``origin``; floaters dropped, Taubin-smoothed, faces wound outward."""
    from skimage.measure import marching_cubes

    verts, faces, _, _ = marching_cubes(volume, level=level, spacing=tuple(spacing))
    mesh = trimesh.Trimesh(vertices=verts + origin, faces=faces, process=True)
    if mesh.volume < 0:  # skimage winds faces toward increasing values; we want outward normals
        mesh.invert()
    parts = mesh.split(only_watertight=False)
    if len(parts) > 1:
        keep = [p for p in parts if len(p.faces) >= opts.min_component_ratio * len(mesh.faces)]
        mesh = trimesh.util.concatenate(keep)
    if opts.smooth_iterations > 0:
        trimesh.smoothing.filter_taubin(mesh, iterations=opts.smooth_iterations)
    return mesh


def _build_dense(ims, origins, dirs, masks, poses, intr, box, opts, progress):
    """Today's 64^3 builder: the dense field (optionally inside the visual hull), carved by
    its depth maps. Returns the mesh (world units), info entries and seconds per stage."""
    from scipy import ndimage

    lower, upper = box
    t0 = time.perf_counter()
    hull = None
    if opts.hull:
        # The silhouettes bound the object: start the density empty outside their hull, and
        # train on the pixels whose rays can meet it (foreground plus a 2-pixel rim, which
        # pins the silhouette's edge); the other rays see background through empty space.
        hull = visual_hull(poses, masks, intr, lower, upper, opts.field.resolution)
        rim = [ndimage.binary_dilation(m, iterations=2).ravel() for m in masks]
        ims = [im[k] for im, k in zip(ims, rim, strict=True)]
        origins = [o[k] for o, k in zip(origins, rim, strict=True)]
        dirs = [d[k] for d, k in zip(dirs, rim, strict=True)]
    t1 = time.perf_counter()
    rf, losses = train_field(
        np.concatenate(ims),
        np.concatenate(origins),
        np.concatenate(dirs),
        lower,
        upper,
        opts.field,
        progress,
        occupancy=hull,
    )
    t2 = time.perf_counter()
    solid = carve_solid(rf, poses, intr, opts.field.resolution, opts.field.samples_per_ray)
    if hull is not None:
        solid &= hull
    t3 = time.perf_counter()
    mesh = extract_mesh(solid, lower, upper, opts)
    extra = {
        "train_pixels": int(sum(len(i) for i in ims)),
        "final_loss": losses[-1],
        "psnr_db": float(-10 * np.log10(max(losses[-1], 1e-10))),
    }
    seconds = {
        "hull": t1 - t0, "train": t2 - t1, "carve": t3 - t2, "mesh": time.perf_counter() - t3,
    }  # fmt: skip
    return mesh, extra, seconds


def held_out_views(n: int) -> tuple[int, ...]:
    """Views kept out of training to measure PSNR: every tenth (the sixth, 16th, ...) when
    there are at least ten, else none."""
    return tuple(range(5, n, 10)) if n >= 10 else ()


def _build_sparse(images, masks, poses, intr, box, opts, progress, ground=None, votes=1):
    """The coarse-to-fine sparse field (``coarse_to_fine``) and the zero level of its
    silhouette / depth (/ ground) function; ``votes``: ``TrainingViews.silhouette_votes``.
    Returns the mesh (world units), info entries (the training log among them) and seconds
    per stage."""
    t0 = time.perf_counter()
    tv = TrainingViews(
        images, masks, poses, intr, held_out_views(len(images)), ground, silhouette_votes=votes
    )
    t1 = time.perf_counter()
    rf, tlog = train_coarse_to_fine(tv, box[0], box[1], opts.field, progress)
    t2 = time.perf_counter()
    values = surface_values(rf, tv)
    t3 = time.perf_counter()
    mesh = extract_surface(values, rf.lattice, opts)
    extra = {
        "final_loss": tlog.losses[-1],
        "psnr_db": float(-10 * np.log10(max(tlog.losses[-1], 1e-10))),
        "psnr_held_out_db": tlog.psnr_held_out[-1],
        "held_out_views": list(tv.held_out),
        "active_vertices": rf.n_active,
        "voxel": rf.voxel_size * opts.metres_per_unit,
        "training": tlog.as_dict(),
    }
    seconds = {
        "hull": t1 - t0, "train": t2 - t1, "carve": t3 - t2, "mesh": time.perf_counter() - t3,
    }  # fmt: skip
    return mesh, extra, seconds


def _check_masks(masks: list[NDArray[np.bool_]] | None, n: int, intr: Intrinsics) -> None:
    """InvalidInput unless ``masks`` is None or one (h, w) array per image."""
    if masks is None:
        return
    if len(masks) != n:
        raise InvalidInput(f"got {len(masks)} masks for {n} images: give one per image")
    for i, m in enumerate(masks):
        shape = np.shape(m)
        if shape != (intr.height, intr.width):
            raise InvalidInput(
                f"mask {i} is {shape}; the intrinsics say ({intr.height}, {intr.width})"
            )
        if not np.asarray(m).any():
            raise InvalidInput(f"mask {i} is empty: the object must show in every view")


def _scale(
    opts: BuildOptions, poses: list[NDArray[np.float64] | None], pose_source: str
) -> tuple[float, str]:
    """Metres per pose unit and where it comes from (recorded in the artifact)."""
    if opts.camera_distance is None:
        if pose_source == "given":
            return opts.metres_per_unit, f"given poses ({opts.metres_per_unit} m per unit)"
        return opts.metres_per_unit, (
            f"metres_per_unit = {opts.metres_per_unit} as given for the SfM frame "
            "(no known distance: the scale is only as right as that figure)"
        )
    i, j, metres = opts.camera_distance
    for k in (i, j):
        if not 0 <= k < len(poses) or poses[k] is None:
            raise InvalidInput(
                f"camera_distance names view {k}, which is not a registered view "
                f"(0..{len(poses) - 1})"
            )
    units = float(np.linalg.norm(poses[i][:3, 3] - poses[j][:3, 3]))  # type: ignore[index]
    if not units > 1e-9:
        raise InvalidInput(f"views {i} and {j} are at the same place: no scale from them")
    return metres / units, f"known distance {metres} m between the cameras of views {i} and {j}"


def _check_images(images: list[ImageInput]) -> None:
    if not MIN_IMAGES <= len(images) <= MAX_IMAGES:
        raise InvalidInput(f"need {MIN_IMAGES}..{MAX_IMAGES} images, got {len(images)}")
    for i, im in enumerate(images):
        if not im.data:
            raise InvalidInput(f"image {i} ({im.name!r}) is empty")
        if im.world_from_camera is not None:
            check_transform(im.world_from_camera, name=f"image {i} ({im.name!r}) world_from_camera")


def border_background(images: list[NDArray[np.uint8]], background: float) -> float:
    """The fraction of the (h, w, 3) views' border pixels that are the plain background grey
    ``background`` in [0, 1]."""
    border = np.concatenate([np.concatenate([im[0], im[-1], im[:, 0], im[:, -1]]) for im in images])
    return 1.0 - float(foreground_mask(border[None], background).mean())


def plain_background(images: list[NDArray[np.uint8]], background: float) -> bool:
    """True when the (h, w, 3) views show their object on the plain background grey
    ``background`` in [0, 1]: at least half of their border pixels are that grey (the object
    is in the middle of each view; a scene around it fills the border)."""
    return border_background(images, background) >= 0.5


# A capture whose region isolation fails is built on the plain background instead when at
# least this fraction of its border is that grey: a close-up on the plain background (the
# 0.9 m chair from 1.2 m: 22 % of the border) has no scene for SfM, while the textured room
# shows none of that grey (0 % in every generated capture).
PLAIN_FALLBACK_BORDER = 0.05


def _sfm_points_in_frame(
    pixels: list[NDArray[np.uint8]],
    intr: Intrinsics,
    poses: list[NDArray[np.float64] | None],
    seed: int,
) -> NDArray[np.float64]:
    """(m, 3) SfM points of the views in the frame of the given ``poses``: pycolmap's
    reconstruction taken there by the similarity that best maps its camera centres onto the
    given ones. FailedPrecondition when fewer than 3 views register or the two disagree."""
    from .poses import estimate_poses, similarity_transform

    est = estimate_poses(pixels, intr, seed=seed)
    both = [
        i for i, (p, q) in enumerate(zip(est.world_from_camera, poses, strict=True))
        if p is not None and q is not None
    ]  # fmt: skip
    src = np.array([est.world_from_camera[i][:3, 3] for i in both])  # type: ignore[index]
    dst = np.array([poses[i][:3, 3] for i in both])  # type: ignore[index]
    scale, rot, t = similarity_transform(src, dst)
    residual = np.linalg.norm(scale * src @ rot.T + t - dst, axis=1)
    spread = float(np.linalg.norm(dst - dst.mean(axis=0), axis=1).mean())
    if not float(np.sqrt(np.mean(residual**2))) < 0.05 * spread:
        raise FailedPrecondition(
            "cannot isolate the object: the given poses disagree with pycolmap's (camera "
            f"centres {np.sqrt(np.mean(residual**2)):.3g} units RMS apart after a similarity, "
            f"the ring is {spread:.3g}); give masks"
        )
    return scale * est.points @ rot.T + t


def _isolate(
    pixels: list[NDArray[np.uint8]],
    intr: Intrinsics,
    poses: list[NDArray[np.float64] | None],
    points: NDArray[np.float64],
    seed: int,
) -> tuple[list[NDArray[np.bool_] | None], Isolation, tuple[NDArray[np.float64], float] | None]:
    """``isolate.isolate_object`` on the registered views: the masks (None for views that
    did not register), the ``Isolation`` and the floor (normal, offset) in the poses' frame."""
    from .isolate import isolate_object
    from .poses import ground_plane

    used = [i for i, p in enumerate(poses) if p is not None]
    used_poses = [p for p in poses if p is not None]
    ground = ground_plane(points, used_poses, seed=seed)
    iso = isolate_object([pixels[i] for i in used], used_poses, intr, points, ground, seed)
    masks: list[NDArray[np.bool_] | None] = [None] * len(poses)
    for i, m in zip(used, iso.masks, strict=True):
        masks[i] = m
    return masks, iso, ground


def build_model(
    images: list[ImageInput],
    intr: Intrinsics,
    opts: BuildOptions = BuildOptions(),
    progress: Progress | None = None,
    masks: list[NDArray[np.bool_]] | None = None,
) -> BuildResult:
    """Build a metric mesh from views of one object on a plain background, of an object
    in any scene with ``masks`` (one (h, w) bool array per image, True on the object), or of
    an object standing on the floor of a textured scene without masks: then the object is
    isolated by the region the cameras look at (``isolate``; pycolmap's points are needed for
    it, so it runs also when the poses are given) and the floor under it is not meshed.

    images : 3..400 PNG/JPEG views, each ``intr.width`` x ``intr.height``; with
        world_from_camera (4, 4, OpenCV axes, world units) on every one, or poses are
        estimated with pycolmap (its frame, scale unknown: say it with ``metres_per_unit``).
    Returns the mesh in metres in the poses' world frame (scaled by ``metres_per_unit``, or
    by ``camera_distance`` for SfM poses), the poses in metres (None for views SfM did not
    register) and ``info`` (JSON-able: pose source, scale source, device, registered views,
    final loss / PSNR, the training log, seconds per stage, box [m], how the object was
    isolated).

    Raises InvalidInput for bad images, poses or masks, FailedPrecondition when pycolmap
    cannot register enough views or the object cannot be isolated without masks.
    """
    report = progress or (lambda _f, _m: None)
    _check_images(images)
    _check_masks(masks, len(images), intr)
    t0 = time.perf_counter()
    pixels = [decode_image(im, intr) for im in images]
    report(0.02, f"decoded {len(pixels)} images")
    given = [im.world_from_camera for im in images]
    ground = None
    points: NDArray[np.float64] | None = None
    if all(p is not None for p in given):
        poses: list[NDArray[np.float64] | None] = [np.asarray(p, dtype=np.float64) for p in given]
        pose_source = "given"
    else:
        from .poses import estimate_poses

        report(0.05, "estimating camera poses with pycolmap")
        estimate = estimate_poses(pixels, intr, seed=opts.field.seed)
        poses = estimate.world_from_camera
        pose_source = "pycolmap"
        points = estimate.points
    view_masks: list[NDArray[np.bool_] | None] | None = None if masks is None else list(masks)
    if masks is not None:
        isolation = "masks"
    elif plain_background(pixels, opts.field.background):
        isolation = "plain background"
    else:
        isolation = "region"
    region = None
    if isolation == "region":
        report(0.07, "isolating the object: SfM points, floor and walls")
        try:
            if points is None:
                points = _sfm_points_in_frame(pixels, intr, poses, opts.field.seed)
            view_masks, region, ground = _isolate(pixels, intr, poses, points, opts.field.seed)
        except FailedPrecondition as err:
            share = border_background(pixels, opts.field.background)
            if share < PLAIN_FALLBACK_BORDER:
                raise
            log.info("no region isolation (%s); %.0f %% of the border is the plain "
                     "background: building on it", err, 100 * share)  # fmt: skip
            isolation = "plain background"
    elif pose_source == "pycolmap" and points is not None:
        from .poses import ground_plane

        ground = ground_plane(points, [p for p in poses if p is not None], seed=opts.field.seed)
    metres_per_unit, scale_source = _scale(opts, poses, pose_source)
    opts = replace(opts, metres_per_unit=metres_per_unit)
    if view_masks is not None:
        # Everything off the object becomes the plain background the field composites over.
        grey = np.uint8(round(255 * opts.field.background))
        pixels = [
            p if m is None else np.where(m[..., None], p, grey)
            for p, m in zip(pixels, view_masks, strict=True)
        ]
    t1 = time.perf_counter()
    used = [i for i, p in enumerate(poses) if p is not None]
    used_poses: list[NDArray[np.float64]] = [poses[i] for i in used]  # type: ignore[misc]
    # Downscale for training: a CPU fits a 64^3 field to ~100k pixels in seconds.
    factor = min(1.0, opts.max_image_side / max(intr.width, intr.height))
    small = intr.scaled(factor)
    background = opts.field.background
    fg_masks = [foreground_mask(pixels[i], background) for i in used]
    lower, upper = object_box(used_poses, fg_masks, intr)
    ims, origins, dirs, small_masks = [], [], [], []
    for i, pose in zip(used, used_poses, strict=True):
        im = np.asarray(
            Image.fromarray(pixels[i]).resize((small.width, small.height), Image.BILINEAR)
        )
        o, d = camera_rays(small, pose)
        ims.append(im.reshape(-1, 3))
        origins.append(o)
        dirs.append(d)
        small_masks.append(foreground_mask(im, background))
    device = select_device(opts.field.device)
    report(
        0.1,
        f"training a radiance field ({opts.field.resolution} cells, {opts.field.level_count} "
        f"level(s)) on {len(used)} views ({device})",
    )

    def train_progress(f: float, msg: str) -> None:
        report(0.1 + 0.8 * f, msg)

    if opts.field.level_count > 1:
        mesh, extra, seconds = _build_sparse(
            [im.reshape(small.height, small.width, 3) for im in ims],
            small_masks,
            used_poses,
            small,
            (lower, upper),
            opts,
            train_progress,
            ground,
            # isolate's masks get a few pixels of some views wrong: no one view carves
            votes=2 if isolation == "region" else 1,
        )
    else:
        mesh, extra, seconds = _build_dense(
            ims, origins, dirs, small_masks, used_poses, small, (lower, upper), opts,
            train_progress,
        )  # fmt: skip
    t_mesh = time.perf_counter()
    mesh.apply_scale(opts.metres_per_unit)
    scaled_poses: list[NDArray[np.float64] | None] = []
    for p in poses:
        if p is None:
            scaled_poses.append(None)
            continue
        q = p.copy()
        q[:3, 3] *= opts.metres_per_unit
        scaled_poses.append(q)
    seconds["mesh"] += time.perf_counter() - t_mesh
    report(1.0, f"mesh with {len(mesh.faces)} faces")
    info = {
        "pose_source": pose_source,
        "scale_source": scale_source,
        "metres_per_unit": opts.metres_per_unit,
        # How the object was told from the rest of the views: "masks" (given), "plain
        # background" (views of the object alone), "region" (``isolate``: the box the
        # SfM points give, floor and walls removed; its record under "region").
        "isolation": isolation,
        "region": None if region is None else region.summary(opts.metres_per_unit),
        "ground_plane": None if ground is None else [*ground[0].tolist(), ground[1]],
        "device": str(device),
        "hull": opts.hull,
        "levels": opts.field.level_count,
        "registered": len(used),
        "images": len(images),
        **extra,
        "seconds": {"poses": t1 - t0, **seconds},
        "box_lower": (lower * opts.metres_per_unit).tolist(),
        "box_upper": (upper * opts.metres_per_unit).tolist(),
    }
    log.info("built model %s: %s", opts.name, info)
    return BuildResult(mesh=mesh, world_from_camera=scaled_poses, info=info)

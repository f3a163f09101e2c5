"""Images -> metric mesh: decode, poses (given or pycolmap), fit a voxel radiance field,
extract the surface with marching cubes, clean it, scale it to metres."""

from __future__ import annotations

import io
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
import trimesh
from numpy.typing import NDArray
from PIL import Image, UnidentifiedImageError

from ..core.errors import InvalidInput
from .camera import Intrinsics, camera_rays
from .radiance_field import FieldParams, VoxelRadianceField, train_field

log = logging.getLogger(__name__)
Progress = Callable[[float, str], None]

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

    def __post_init__(self) -> None:
        if not (np.isfinite(self.metres_per_unit) and self.metres_per_unit > 0):
            raise InvalidInput(f"metres_per_unit must be > 0, got {self.metres_per_unit}")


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
        raise InvalidInput(f"image {img.name!r} is {arr.shape[1]}x{arr.shape[0]}, "
                           f"the intrinsics say {intr.width}x{intr.height}")
    return arr


def object_box(poses: list[NDArray[np.float64]], images: list[NDArray[np.uint8]], intr: Intrinsics,
               background: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Box around the object: the point nearest every optical axis, and a radius that covers
    every foreground (non-background) pixel's ray within each view."""
    a = np.zeros((3, 3))
    b = np.zeros(3)
    for p in poses:
        d = p[:3, 2]
        m = np.eye(3) - np.outer(d, d)
        a += m
        b += m @ p[:3, 3]
    centre = np.linalg.lstsq(a, b, rcond=None)[0]
    radius = 0.0
    bg = background * 255.0
    for p, im in zip(poses, images, strict=True):
        fg = np.abs(im.astype(np.float64) - bg).max(axis=2) > 12.0
        if not fg.any():
            continue
        v, u = np.nonzero(fg)
        rays = np.stack([(u + 0.5 - intr.cx) / intr.fx, (v + 0.5 - intr.cy) / intr.fy, np.ones_like(u, float)], 1)
        rays /= np.linalg.norm(rays, axis=1, keepdims=True)
        to_c = p[:3, :3].T @ (centre - p[:3, 3])
        dist = np.linalg.norm(to_c)
        cos = np.clip(rays @ (to_c / dist), -1.0, 1.0)
        radius = max(radius, dist * float(np.sin(np.arccos(cos.min()))))
    if radius <= 0:
        raise InvalidInput("no foreground pixels: every image is plain background")
    r = 1.15 * radius
    return centre - r, centre + r


def carve_solid(rf: VoxelRadianceField, poses: list[NDArray[np.float64]], intr: Intrinsics,
                resolution: int, n_samples: int) -> NDArray[np.bool_]:
    """Occupancy (R, R, R) indexed [x, y, z] of the object as a solid.

    A radiance field leaves the unseen inside of an object unconstrained (often empty), so
    thresholding its density gives a hollow, gappy shell. Instead each view's depth map is
    rendered from the field, and a voxel is free space when some view sees past it
    (depth at its pixel beyond it by more than a voxel; background pixels have infinite
    depth, which also carves the visual hull). What no view carves is the object.
    """
    lower, upper = rf.lower.numpy().astype(np.float64), rf.upper.numpy().astype(np.float64)
    axes = [np.linspace(lower[d], upper[d], resolution) for d in range(3)]
    gx, gy, gz = np.meshgrid(*axes, indexing="ij")
    centres = np.stack([gx.ravel(), gy.ravel(), gz.ravel()], axis=1)
    voxel = float((upper - lower).max()) / (resolution - 1)
    free = np.zeros(len(centres), dtype=bool)
    for world_from_camera in poses:
        o, d = camera_rays(intr, world_from_camera)
        depth = rf.render_depth(torch.as_tensor(o, dtype=torch.float32),
                                torch.as_tensor(d, dtype=torch.float32), n_samples).numpy()
        depth = depth.reshape(intr.height, intr.width)
        cam = (centres - world_from_camera[:3, 3]) @ world_from_camera[:3, :3]
        z = cam[:, 2]
        front = z > 1e-6
        u = np.floor(intr.fx * cam[:, 0] / np.where(front, z, 1.0) + intr.cx).astype(np.int64)
        v = np.floor(intr.fy * cam[:, 1] / np.where(front, z, 1.0) + intr.cy).astype(np.int64)
        ok = front & (u >= 0) & (u < intr.width) & (v >= 0) & (v < intr.height)
        dist = np.linalg.norm(cam, axis=1)
        seen_depth = np.full(len(centres), -np.inf)
        seen_depth[ok] = depth[v[ok], u[ok]]
        free |= ok & (dist < seen_depth - voxel)
    return ~free.reshape(resolution, resolution, resolution)


def extract_mesh(solid: NDArray[np.bool_], lower: NDArray[np.float64], upper: NDArray[np.float64],
                 opts: BuildOptions) -> trimesh.Trimesh:
    """Marching cubes of a lightly blurred occupancy, floaters removed, Taubin-smoothed."""
    from scipy import ndimage
    from skimage.measure import marching_cubes

    if not solid.any():
        raise InvalidInput("the radiance field has no opaque region: nothing to mesh "
                           "(poses wrong, or the object is not in view)")
    spacing = (upper - lower) / (np.asarray(solid.shape) - 1)
    occupancy = ndimage.gaussian_filter(np.pad(solid, 1).astype(np.float64), sigma=0.6)
    verts, faces, _, _ = marching_cubes(occupancy, level=0.5, spacing=tuple(spacing))
    mesh = trimesh.Trimesh(vertices=verts - spacing + lower, faces=faces, process=True)
    if mesh.volume < 0:  # skimage winds faces toward increasing values; we want outward normals
        mesh.invert()
    parts = mesh.split(only_watertight=False)
    if len(parts) > 1:
        keep = [p for p in parts if len(p.faces) >= opts.min_component_ratio * len(mesh.faces)]
        mesh = trimesh.util.concatenate(keep)
    if opts.smooth_iterations > 0:
        trimesh.smoothing.filter_taubin(mesh, iterations=opts.smooth_iterations)
    return mesh


def build_model(images: list[ImageInput], intr: Intrinsics, opts: BuildOptions = BuildOptions(),
                progress: Progress | None = None) -> BuildResult:
    """Build a metric mesh from views of one object on a plain background."""
    report = progress or (lambda _f, _m: None)
    if not 3 <= len(images) <= MAX_IMAGES:
        raise InvalidInput(f"need 3..{MAX_IMAGES} images, got {len(images)}")
    t0 = time.perf_counter()
    pixels = [decode_image(im, intr) for im in images]
    report(0.02, f"decoded {len(pixels)} images")
    given = [im.world_from_camera for im in images]
    if all(p is not None for p in given):
        poses: list[NDArray[np.float64] | None] = [np.asarray(p, dtype=np.float64) for p in given]
        pose_source = "given"
    else:
        from .poses import estimate_poses

        report(0.05, "estimating camera poses with pycolmap")
        poses, _ = estimate_poses(pixels, intr, seed=opts.field.seed)
        pose_source = "pycolmap"
    t1 = time.perf_counter()
    used = [i for i, p in enumerate(poses) if p is not None]
    # Downscale for training: a CPU fits a 64^3 field to ~100k pixels in seconds.
    factor = min(1.0, opts.max_image_side / max(intr.width, intr.height))
    small = intr.scaled(factor)
    ims, origins, dirs = [], [], []
    for i in used:
        im = np.asarray(Image.fromarray(pixels[i]).resize((small.width, small.height), Image.BILINEAR))
        o, d = camera_rays(small, poses[i])  # type: ignore[arg-type]
        ims.append(im.reshape(-1, 3))
        origins.append(o)
        dirs.append(d)
    lower, upper = object_box([poses[i] for i in used], [pixels[i] for i in used], intr,  # type: ignore[misc]
                              opts.field.background)
    report(0.1, f"training a {opts.field.resolution}^3 radiance field on {len(used)} views")

    def train_progress(f: float, msg: str) -> None:
        report(0.1 + 0.8 * f, msg)

    rf, losses = train_field(np.concatenate(ims), np.concatenate(origins), np.concatenate(dirs),
                             lower, upper, opts.field, train_progress)
    t2 = time.perf_counter()
    report(0.92, "extracting the mesh (marching cubes)")
    solid = carve_solid(rf, [poses[i] for i in used], small, opts.field.resolution,  # type: ignore[misc]
                        opts.field.samples_per_ray)
    mesh = extract_mesh(solid, lower, upper, opts)
    mesh.apply_scale(opts.metres_per_unit)
    scaled_poses = []
    for p in poses:
        if p is None:
            scaled_poses.append(None)
            continue
        q = p.copy()
        q[:3, 3] *= opts.metres_per_unit
        scaled_poses.append(q)
    report(1.0, f"mesh with {len(mesh.faces)} faces")
    info = {
        "pose_source": pose_source, "registered": len(used), "images": len(images),
        "final_loss": losses[-1], "psnr_db": float(-10 * np.log10(max(losses[-1], 1e-10))),
        "seconds": {"poses": t1 - t0, "train": t2 - t1, "mesh": time.perf_counter() - t2},
        "box_lower": (lower * opts.metres_per_unit).tolist(), "box_upper": (upper * opts.metres_per_unit).tolist(),
    }
    log.info("built model %s: %s", opts.name, info)
    return BuildResult(mesh=mesh, world_from_camera=scaled_poses, info=info)

"""Synthetic views of a mesh: ray-cast (embree when available), textured, Lambert-shaded.

Used to make test data for the model builder and the evaluation's "reconstructed" variant,
and the rendered references of an uploaded mesh. The surface shows the mesh's own colours
where it has them (vertex colours interpolated across each face, or face colours:
``core.mesh_io.own_colours``), else a procedural texture that gives SIFT something to
match, so pycolmap can recover the poses.
"""

from __future__ import annotations

import numpy as np
import trimesh
from numpy.typing import NDArray

from ..core.mesh_io import own_colours
from .camera import Intrinsics, camera_rays

LIGHT_DIRECTION = np.array([0.3, 0.5, 0.8]) / np.linalg.norm([0.3, 0.5, 0.8])


def texture_color(points: NDArray[np.float64], cell: float) -> NDArray[np.float64]:
    """(n, 3) RGB in [0, 1] of a deterministic 3-D pattern: cubes of side ``cell`` metres, each
    one colour drawn from a well-mixed hash of its integer cell index.

    The hash must mix every bit (murmur3's finaliser): a plain XOR of products leaves the low
    bits periodic (a checkerboard), and SIFT then matches cells one period apart, which
    gives pycolmap a self-consistent but wrong reconstruction.
    """
    k = np.floor(points / cell).astype(np.int64).astype(np.uint64)
    with np.errstate(over="ignore"):
        h = (
            k[:, 0] * np.uint64(0x9E3779B97F4A7C15)
            + k[:, 1] * np.uint64(0xC2B2AE3D27D4EB4F)
            + k[:, 2] * np.uint64(0x165667B19E3779F9)
        )
        h ^= h >> np.uint64(33)
        h *= np.uint64(0xFF51AFD7ED558CCD)
        h ^= h >> np.uint64(33)
        h *= np.uint64(0xC4CEB9FE1A85EC53)
        h ^= h >> np.uint64(33)
    rgb = (
        np.stack([(h >> np.uint64(s)) & np.uint64(255) for s in (0, 8, 16)], axis=1).astype(
            np.float64
        )
        / 255.0
    )
    return 0.25 + 0.75 * rgb


def _pixels_that_may_hit(
    mesh: trimesh.Trimesh, intr: Intrinsics, world_from_camera: NDArray[np.float64]
) -> NDArray[np.intp]:
    """Row-major indices of the pixels inside the image box of the mesh's bounding box
    (every pixel when a corner is behind the camera): the rays outside it miss, and casting
    only these is what makes a view of a small object cheap."""
    corners = np.array(
        [[x, y, z] for x in mesh.bounds[:, 0] for y in mesh.bounds[:, 1] for z in mesh.bounds[:, 2]]
    )
    cam = (corners - world_from_camera[:3, 3]) @ world_from_camera[:3, :3]
    every = np.arange(intr.width * intr.height)
    if not np.all(cam[:, 2] > 1e-6):
        return every
    u = intr.fx * cam[:, 0] / cam[:, 2] + intr.cx
    v = intr.fy * cam[:, 1] / cam[:, 2] + intr.cy
    # Pixel centres sit at +0.5; one pixel of margin covers rounding.
    c0, c1 = (
        int(np.clip(np.floor(f(u)) + d, 0, intr.width)) for f, d in ((np.min, -1), (np.max, 2))
    )
    r0, r1 = (
        int(np.clip(np.floor(f(v)) + d, 0, intr.height)) for f, d in ((np.min, -1), (np.max, 2))
    )
    rows, cols = np.meshgrid(np.arange(r0, r1), np.arange(c0, c1), indexing="ij")
    return (rows * intr.width + cols).ravel()


def _surface_colour(
    mesh: trimesh.Trimesh,
    own: tuple[str, NDArray[np.uint8]],
    tri_idx: NDArray[np.intp],
    points: NDArray[np.float64],
) -> NDArray[np.float64]:
    """(k, 3) RGB in [0, 1] of the mesh's own colours at ``points`` (k, 3) on faces
    ``tri_idx`` (k,): a face's colour, or its vertices' colours weighted by the point's
    barycentric coordinates."""
    kind, rgb = own
    table = rgb.astype(np.float64) / 255.0
    if kind == "face":
        return table[tri_idx]
    bary = trimesh.triangles.points_to_barycentric(mesh.triangles[tri_idx], points)
    bary = np.clip(bary, 0.0, None)  # a hit on an edge may come out a hair negative
    bary /= np.maximum(bary.sum(axis=1, keepdims=True), 1e-12)
    return np.einsum("ij,ijk->ik", bary, table[mesh.faces[tri_idx]])


def render(
    mesh: trimesh.Trimesh,
    intr: Intrinsics,
    world_from_camera: NDArray[np.float64],
    background: float = 1.0,
    cell: float | NDArray[np.float64] | None = None,
    light: NDArray[np.float64] | None = None,
    ambient: float = 0.35,
    gain: float = 1.0,
    colours: bool = True,
) -> tuple[NDArray[np.uint8], NDArray[np.float64]]:
    """Render one view.

    colours : show the mesh's own colours when it has them (module docstring); False, or a
    mesh without them: the procedural texture of ``cell``.

    cell : texture period [m], one for the whole mesh or one per face (n_faces,); default
    the mesh's largest extent / 12. light : unit direction towards the light (3,), default
    ``LIGHT_DIRECTION``; ``ambient`` the shade of a face turned away from it; ``gain`` a factor
    on the shaded colour (a brighter or dimmer scene: the pattern and the depth stay).

    Returns
    -------
    rgb : (h, w, 3) uint8 image.
    depth : (h, w) float z-depth along the optical axis [m], 0 where the ray misses.
    """
    cast = _pixels_that_may_hit(mesh, intr, world_from_camera)
    origins, dirs = camera_rays(intr, world_from_camera, cast)
    locs, hit, tri_idx = mesh.ray.intersects_location(origins, dirs, multiple_hits=False)
    ray_idx, dirs = cast[hit], dirs[hit]
    n_px = intr.width * intr.height
    rgb = np.full((n_px, 3), background)
    depth = np.zeros(n_px)
    if len(ray_idx):
        if cell is None:
            cell = float(mesh.extents.max()) / 12.0
        cells = np.broadcast_to(np.asarray(cell, dtype=np.float64), (len(mesh.faces),))[tri_idx]
        normals = mesh.face_normals[tri_idx]
        # Shade both sides alike: polygon soups are not consistently wound.
        normals = normals * np.sign(-(normals * dirs).sum(axis=1, keepdims=True) + 1e-12)
        towards = LIGHT_DIRECTION if light is None else np.asarray(light, dtype=np.float64)
        shade = gain * (ambient + (1.0 - ambient) * np.clip(normals @ towards, 0.0, 1.0))
        # Look the texture up a hair behind the visible side: a face lying on a cell boundary
        # (the floor at z = 0) would otherwise flicker between two cells with rounding.
        behind = locs - normals * (1e-3 * cells[:, None])
        own = own_colours(mesh) if colours else None
        if own is None:
            colour = np.zeros((len(ray_idx), 3))
            for c in np.unique(cells):
                sel = cells == c
                colour[sel] = texture_color(behind[sel], float(c))
        else:
            colour = _surface_colour(mesh, own, tri_idx, locs)
        rgb[ray_idx] = colour * shade[:, None]
        z_axis = world_from_camera[:3, 2]
        depth[ray_idx] = (locs - world_from_camera[:3, 3]) @ z_axis
    img = np.clip(rgb * 255.0 + 0.5, 0, 255).astype(np.uint8).reshape(intr.height, intr.width, 3)
    return img, depth.reshape(intr.height, intr.width)

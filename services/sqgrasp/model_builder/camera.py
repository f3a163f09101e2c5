"""Pinhole cameras in the OpenCV convention (x right, y down, z forward), poses world_from_camera."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..core.errors import InvalidInput

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Intrinsics:
    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    def __post_init__(self) -> None:
        if self.width < 8 or self.height < 8 or self.width > 8192 or self.height > 8192:
            raise InvalidInput(f"image size must be 8..8192 px, got {self.width}x{self.height}")
        if not (self.fx > 0 and self.fy > 0 and np.isfinite(self.cx) and np.isfinite(self.cy)):
            raise InvalidInput(f"focal lengths must be > 0, got fx={self.fx}, fy={self.fy}")

    def scaled(self, factor: float) -> Intrinsics:
        """The same camera for an image resized by ``factor``."""
        return Intrinsics(
            max(8, round(self.width * factor)),
            max(8, round(self.height * factor)),
            self.fx * factor,
            self.fy * factor,
            self.cx * factor,
            self.cy * factor,
        )


# Spot's hand camera as the paper's code configures it: 640x480, f = 552 px.
SPOT_HAND_CAMERA = Intrinsics(640, 480, 552.0291012161067, 552.0291012161067, 320.0, 240.0)


Z_UP = np.array([0.0, 0.0, 1.0])


def look_at(eye: FloatArray, target: FloatArray, up: FloatArray | None = None) -> FloatArray:
    """world_from_camera (4, 4) for a camera at ``eye`` looking at ``target`` (OpenCV axes).

    eye, target, up : (3,) world points / direction (up defaults to +z). The camera's +z
    points at the target, +x is along ``z x up`` (image right) and +y = z x x points
    down the image, so ``up`` appears at the top of the picture.
    """
    eye, target = np.asarray(eye, float), np.asarray(target, float)
    up = Z_UP if up is None else np.asarray(up, float)
    z = target - eye
    norm = np.linalg.norm(z)
    if not norm > 1e-12:
        raise InvalidInput(f"look_at: eye and target coincide at {eye}")
    z = z / norm
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:  # looking straight along up: pick any perpendicular
        x = np.cross(z, [1.0, 0.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    t = np.eye(4)
    t[:3, 0], t[:3, 1], t[:3, 2], t[:3, 3] = x, y, z, eye
    return t


def look_at_point(poses: list[FloatArray]) -> FloatArray:
    """(3,) the point nearest (least squares) every optical axis of world_from_camera (4, 4):
    where a capture's cameras look."""
    a = np.zeros((3, 3))
    b = np.zeros(3)
    for p in poses:
        d = p[:3, 2]
        m = np.eye(3) - np.outer(d, d)
        a += m
        b += m @ p[:3, 3]
    return np.linalg.lstsq(a, b, rcond=None)[0]


def camera_rays(
    intr: Intrinsics, world_from_camera: FloatArray, pixels: NDArray[np.intp] | None = None
) -> tuple[FloatArray, FloatArray]:
    """Per-pixel ray origins and unit directions in the world, each (h*w, 3), row-major
    pixels; with ``pixels`` (n,) row-major indices, those pixels' rays only, each (n, 3)."""
    if pixels is None:
        u, v = np.meshgrid(np.arange(intr.width) + 0.5, np.arange(intr.height) + 0.5)
    else:
        v, u = np.divmod(pixels, intr.width)
        u, v = u + 0.5, v + 0.5
    d_cam = np.stack([(u - intr.cx) / intr.fx, (v - intr.cy) / intr.fy, np.ones_like(u)], axis=-1)
    d = d_cam.reshape(-1, 3) @ world_from_camera[:3, :3].T
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    o = np.broadcast_to(world_from_camera[:3, 3], d.shape).copy()
    return o, d


def orbit_poses(
    n: int,
    radius: float,
    elevations_deg: tuple[float, ...] = (15.0, 40.0),
    target: FloatArray | None = None,
) -> list[FloatArray]:
    """``n`` world_from_camera (4, 4) poses looking at ``target`` (default the origin).

    The cameras sit on rings of ``radius`` (world units) at the given elevations [deg]
    above the target's horizontal plane (negative: below), ceil(n / rings) per ring at even
    azimuths, successive rings offset by half a step; deterministic. The first n are returned.
    """
    if n < 1 or not radius > 0 or not elevations_deg:
        raise InvalidInput(
            f"orbit_poses needs n >= 1, radius > 0 and an elevation, got {n}, {radius}, "
            f"{elevations_deg}"
        )
    target = np.zeros(3) if target is None else np.asarray(target, float)
    per_ring = int(np.ceil(n / len(elevations_deg)))
    poses = []
    for r, el in enumerate(elevations_deg):
        for i in range(per_ring):
            az = 2 * np.pi * (i + 0.5 * r) / per_ring
            e = np.radians(el)
            eye = target + radius * np.array(
                [np.cos(e) * np.cos(az), np.cos(e) * np.sin(az), np.sin(e)]
            )
            poses.append(look_at(eye, target))
    return poses[:n]


def sphere_poses(
    n: int,
    radius: float,
    target: FloatArray | None = None,
    elevations_deg: tuple[float, float] = (-20.0, 75.0),
) -> list[FloatArray]:
    """``n`` world_from_camera (4, 4) poses looking at ``target`` from a band of the sphere of
    ``radius`` around it, spread evenly (a Fibonacci lattice) between the two elevations
    [deg]; deterministic. The band leaves out the poles, where ``look_at``'s up is undefined
    and from where a robot's camera never sees an object standing on the ground."""
    lo, hi = np.radians(elevations_deg[0]), np.radians(elevations_deg[1])
    if n < 1 or not radius > 0 or not -np.pi / 2 < lo < hi < np.pi / 2:
        raise InvalidInput(
            f"sphere_poses needs n >= 1, radius > 0 and -90 < low < high < 90 deg elevations, "
            f"got {n}, {radius}, {elevations_deg}"
        )
    target = np.zeros(3) if target is None else np.asarray(target, float)
    # Even in area: the heights are uniform in sin(elevation); the golden angle spreads azimuths.
    s = np.sin(lo) + (np.sin(hi) - np.sin(lo)) * (np.arange(n) + 0.5) / n
    az = np.pi * (3.0 - np.sqrt(5.0)) * np.arange(n)
    c = np.sqrt(1.0 - s**2)
    eyes = target + radius * np.stack([c * np.cos(az), c * np.sin(az), s], axis=1)
    return [look_at(eye, target) for eye in eyes]

"""Camera viewpoints on two hemispheres and the gripper pose the protocol derives from each.

The reference code's protocol: on each hemisphere, grid indices
``idx in [0, (h - 1) * i)`` with ``h = 5``, ``i = 24`` give elevation ``floor(idx / 24) * 18 deg``
(0, 18, 36, 54 deg) and azimuth ``(idx mod 24) * 15 deg``; the inner radius is ``d`` and the
outer ``1.5 d``. The reference drew indices with replacement and no seed; here they are
drawn without replacement from a seeded generator, so no view repeats and runs repeat.

The camera pose (OpenCV: x right, y down, z forward) is ``Rz(az) Ry(-el) T0`` about the
object centre, with ``T0`` the camera at (d, 0, 0) looking at the centre with image-down
along -z. The gripper shares the camera's origin, with its approach (+x) along the optical
axis: ``gripper = camera @ [[0, -1, 0], [0, 0, -1], [1, 0, 0]]`` (x = z_cam, y = -x_cam,
z = -y_cam).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from ..core.errors import InvalidInput

ELEVATION_STEPS = 4  # h - 1 with the reference's h = 5
AZIMUTH_STEPS = 24  # i
ELEVATION_STEP = np.pi / 10  # pi / (2 h) = 18 degrees
AZIMUTH_STEP = 2 * np.pi / AZIMUTH_STEPS  # 15 degrees
OUTER_RADIUS_FACTOR = 1.5
# The reference's README radius: 4 NeRF units at scale 2.5 = 1.6 m (outer 2.4 m).
DEFAULT_RADIUS_M = 1.6

# camera_from_gripper rotation: gripper x = optical axis, y = -x_cam, z = -y_cam.
CAMERA_FROM_GRIPPER = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
# T0's rotation: camera at +x looking at the origin (z_cam = -x), image down = -z.
_T0_ROT = np.array([[0.0, 0.0, -1.0], [1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


@dataclass(frozen=True)
class Viewpoint:
    """One view. Poses are (4, 4) ``object_from_camera`` / ``object_from_gripper`` [m]."""

    index: int
    hemisphere: str  # "inner" or "outer"
    radius: float  # metres
    elevation: float  # radians above the horizontal plane through the centre
    azimuth: float  # radians about +z
    object_from_camera: np.ndarray
    object_from_gripper: np.ndarray


def camera_pose(centre: np.ndarray, radius: float, elevation: float, azimuth: float) -> np.ndarray:
    """object_from_camera (4, 4): a camera at ``radius`` [m] from ``centre`` looking at it."""
    t0 = np.eye(4)
    t0[:3, :3] = _T0_ROT
    t0[:3, 3] = [radius, 0.0, 0.0]
    r = np.eye(4)
    r[:3, :3] = Rotation.from_euler("ZY", [azimuth, -elevation]).as_matrix()  # Rz(az) Ry(-el)
    out = r @ t0
    out[:3, 3] += np.asarray(centre, dtype=float)
    return out


def gripper_from_camera_pose(object_from_camera: np.ndarray) -> np.ndarray:
    """object_from_gripper (4, 4): same origin, approach along the optical axis."""
    out = np.array(object_from_camera, dtype=float, copy=True)
    out[:3, :3] = out[:3, :3] @ CAMERA_FROM_GRIPPER
    return out


def viewpoints(
    centre: np.ndarray, n_views: int = 8, radius: float = DEFAULT_RADIUS_M, seed: int = 0
) -> list[Viewpoint]:
    """``n_views`` views, half on the inner hemisphere (``radius``), half on the outer (1.5x).

    Parameters
    ----------
    centre : (3,) float, the point the cameras look at [m] (the object's bounding-box centre).
    n_views : even number in [2, 192].
    radius : inner radius [m].
    seed : the grid indices are drawn without replacement from ``default_rng(seed)``.
    """
    n_grid = ELEVATION_STEPS * AZIMUTH_STEPS
    if n_views < 2 or n_views % 2 or n_views > 2 * n_grid:
        raise InvalidInput(f"n_views must be even and in [2, {2 * n_grid}], got {n_views}")
    if not (np.isfinite(radius) and radius > 0):
        raise InvalidInput(f"radius must be > 0 m, got {radius}")
    rng = np.random.default_rng(seed)
    out = []
    for name, r in (("inner", radius), ("outer", OUTER_RADIUS_FACTOR * radius)):
        for idx in rng.choice(n_grid, size=n_views // 2, replace=False):
            el = (int(idx) // AZIMUTH_STEPS) * ELEVATION_STEP
            az = (int(idx) % AZIMUTH_STEPS) * AZIMUTH_STEP
            cam = camera_pose(centre, r, el, az)
            out.append(Viewpoint(len(out), name, r, el, az, cam, gripper_from_camera_pose(cam)))
    return out

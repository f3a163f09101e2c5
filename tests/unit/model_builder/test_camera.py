"""Camera maths: look_at frames, pixel rays, orbit geometry, intrinsics checks."""

from __future__ import annotations

import numpy as np
import pytest

from sqgrasp.core.errors import InvalidInput
from sqgrasp.model_builder.camera import Intrinsics, camera_rays, look_at, orbit_poses


@pytest.mark.parametrize(
    "eye", [[2.0, 0.3, 0.5], [-1.0, -1.0, -2.0], [0.0, 0.0, 3.0], [0.1, 0.0, -3.0]]
)
def test_look_at_is_a_right_handed_frame_facing_the_target(eye: list[float]) -> None:
    target = np.array([0.2, -0.1, 0.1])
    pose = look_at(np.array(eye), target)
    rot = pose[:3, :3]
    np.testing.assert_allclose(rot.T @ rot, np.eye(3), atol=1e-12)
    assert np.linalg.det(rot) == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(pose[:3, 3], eye)
    forward = (target - np.array(eye)) / np.linalg.norm(target - np.array(eye))
    np.testing.assert_allclose(rot[:, 2], forward, atol=1e-12)
    np.testing.assert_allclose(pose[3], [0.0, 0.0, 0.0, 1.0])


def test_look_at_keeps_world_up_at_the_top_of_the_image() -> None:
    pose = look_at(np.array([2.0, 0.0, 0.5]), np.zeros(3))
    # OpenCV: image y points down, so the camera's +y has a negative world-z component, and
    # image x (right) is horizontal.
    assert pose[2, 1] < -0.9
    assert abs(pose[2, 0]) < 1e-12


def test_look_at_rejects_a_camera_on_its_target() -> None:
    with pytest.raises(InvalidInput, match="coincide"):
        look_at(np.ones(3), np.ones(3))


def test_ray_through_the_principal_point_is_the_optical_axis() -> None:
    # cx, cy at the centre of pixel (10, 7): that pixel's ray is the camera's +z.
    intr = Intrinsics(24, 16, 30.0, 33.0, 10.5, 7.5)
    pose = look_at(np.array([1.0, 2.0, 0.5]), np.array([0.0, 0.0, 0.2]))
    origins, dirs = camera_rays(intr, pose)
    assert origins.shape == dirs.shape == (24 * 16, 3)
    np.testing.assert_allclose(origins, np.broadcast_to(pose[:3, 3], origins.shape))
    np.testing.assert_allclose(np.linalg.norm(dirs, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(dirs[7 * 24 + 10], pose[:3, 2], atol=1e-12)


def test_pixel_rays_follow_the_pinhole_model() -> None:
    intr = Intrinsics(40, 30, 50.0, 50.0, 20.0, 15.0)
    pose = np.eye(4)
    _, dirs = camera_rays(intr, pose)
    # Pixel (u=39, v=0): centre at (39.5, 0.5); in the camera frame x right, y down, z ahead.
    d = dirs[0 * 40 + 39]
    np.testing.assert_allclose(
        d[:2] / d[2], [(39.5 - 20.0) / 50.0, (0.5 - 15.0) / 50.0], atol=1e-12
    )
    assert d[2] > 0


def test_orbit_poses_sit_on_rings_and_look_at_the_target() -> None:
    target = np.array([0.5, -0.2, 0.3])
    poses = orbit_poses(12, 1.5, (-20.0, 10.0, 45.0), target=target)
    assert len(poses) == 12
    for i, p in enumerate(poses):
        offset = p[:3, 3] - target
        assert np.linalg.norm(offset) == pytest.approx(1.5, abs=1e-12)
        elevation = np.degrees(np.arcsin(offset[2] / 1.5))
        assert elevation == pytest.approx((-20.0, 10.0, 45.0)[i // 4], abs=1e-9)
        np.testing.assert_allclose(p[:3, 2], -offset / 1.5, atol=1e-12)
    # Four cameras per ring, 90 degrees apart in azimuth.
    az = [np.degrees(np.arctan2(*(p[:3, 3] - target)[[1, 0]])) % 360 for p in poses[:4]]
    np.testing.assert_allclose(np.diff(az), 90.0, atol=1e-9)
    assert orbit_poses(5, 1.0)[4] is not None and len(orbit_poses(5, 1.0)) == 5


@pytest.mark.parametrize("args", [(0, 1.0), (4, 0.0), (4, -1.0)])
def test_orbit_poses_rejects_bad_arguments(args: tuple[int, float]) -> None:
    with pytest.raises(InvalidInput, match="orbit_poses"):
        orbit_poses(*args)


@pytest.mark.parametrize(
    "kwargs,match",
    [
        ({"width": 4}, "image size"),
        ({"height": 10_000}, "image size"),
        ({"fx": 0.0}, "focal"),
        ({"fy": -2.0}, "focal"),
        ({"cx": float("nan")}, "focal"),
    ],
)
def test_intrinsics_reject_bad_values(kwargs: dict[str, float], match: str) -> None:
    base = {"width": 64, "height": 48, "fx": 50.0, "fy": 50.0, "cx": 32.0, "cy": 24.0}
    with pytest.raises(InvalidInput, match=match):
        Intrinsics(**{**base, **kwargs})  # type: ignore[arg-type]


def test_scaled_intrinsics_describe_the_resized_image() -> None:
    half = Intrinsics(640, 480, 552.0, 552.0, 320.0, 240.0).scaled(0.5)
    assert (half.width, half.height, half.fx, half.cx, half.cy) == (320, 240, 276.0, 160.0, 120.0)

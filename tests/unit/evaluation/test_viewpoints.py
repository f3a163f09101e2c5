"""Viewpoint generator geometry: radii, elevations, azimuths, camera and gripper frames."""

from __future__ import annotations

import numpy as np
import pytest

from sqgrasp.core.errors import InvalidInput
from sqgrasp.evaluation.viewpoints import camera_pose, gripper_from_camera_pose, viewpoints

CENTRE = np.array([0.1, -0.2, 0.45])


def test_two_hemispheres_radii_and_grid_angles() -> None:
    views = viewpoints(CENTRE, n_views=8, radius=1.6, seed=3)
    assert [v.hemisphere for v in views] == ["inner"] * 4 + ["outer"] * 4
    for v in views:
        pos = v.object_from_camera[:3, 3]
        assert np.linalg.norm(pos - CENTRE) == pytest.approx(v.radius)
        assert v.radius == pytest.approx(1.6 if v.hemisphere == "inner" else 2.4)
        el_deg, az_deg = np.degrees(v.elevation), np.degrees(v.azimuth)
        assert round(el_deg) in (0, 18, 36, 54)
        assert round(az_deg) % 15 == 0 and 0 <= az_deg < 360
        # Height above the centre matches the elevation (upper hemisphere).
        assert pos[2] - CENTRE[2] == pytest.approx(v.radius * np.sin(v.elevation))


def test_no_repeated_view_per_hemisphere_and_seeded() -> None:
    a = viewpoints(CENTRE, n_views=40, seed=7)
    b = viewpoints(CENTRE, n_views=40, seed=7)
    for h in ("inner", "outer"):
        keys = {(round(v.elevation, 6), round(v.azimuth, 6)) for v in a if v.hemisphere == h}
        assert len(keys) == 20
    np.testing.assert_array_equal(
        np.stack([v.object_from_gripper for v in a]), np.stack([v.object_from_gripper for v in b])
    )
    c = viewpoints(CENTRE, n_views=40, seed=8)
    assert not np.allclose(
        np.stack([v.object_from_camera for v in a]), np.stack([v.object_from_camera for v in c])
    )


def test_camera_looks_at_the_centre_with_image_down_toward_the_floor() -> None:
    cam = camera_pose(CENTRE, 2.0, np.radians(36), np.radians(45))
    to_centre = (CENTRE - cam[:3, 3]) / 2.0
    np.testing.assert_allclose(cam[:3, 2], to_centre, atol=1e-12)  # optical axis
    assert cam[2, 1] < 0  # image y (down) points toward -z
    assert cam[2, 0] == pytest.approx(0.0, abs=1e-12)  # image x stays horizontal
    np.testing.assert_allclose(cam[:3, :3].T @ cam[:3, :3], np.eye(3), atol=1e-12)
    assert np.linalg.det(cam[:3, :3]) == pytest.approx(1.0)


def test_reference_camera_at_zero_angles() -> None:
    cam = camera_pose(np.zeros(3), 4.0, 0.0, 0.0)
    np.testing.assert_allclose(cam[:3, :], [[0, 0, -1, 4], [1, 0, 0, 0], [0, -1, 0, 0]], atol=1e-12)


def test_gripper_shares_the_origin_and_approaches_along_the_optical_axis() -> None:
    cam = camera_pose(CENTRE, 1.6, np.radians(18), np.radians(150))
    g = gripper_from_camera_pose(cam)
    np.testing.assert_allclose(g[:3, 3], cam[:3, 3])
    np.testing.assert_allclose(g[:3, 0], cam[:3, 2], atol=1e-12)  # x = z_cam
    np.testing.assert_allclose(g[:3, 1], -cam[:3, 0], atol=1e-12)  # y = -x_cam
    np.testing.assert_allclose(g[:3, 2], -cam[:3, 1], atol=1e-12)  # z = -y_cam
    assert np.linalg.det(g[:3, :3]) == pytest.approx(1.0)


def test_bad_view_counts_are_rejected() -> None:
    with pytest.raises(InvalidInput, match="n_views"):
        viewpoints(CENTRE, n_views=3)
    with pytest.raises(InvalidInput, match="radius"):
        viewpoints(CENTRE, n_views=2, radius=-1.0)

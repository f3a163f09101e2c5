"""The ray-cast renderer: depth of known planes and boxes, misses, the texture pattern."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from sqgrasp.model_builder.camera import Intrinsics, camera_rays, look_at
from sqgrasp.model_builder.render import render, texture_color

INTR = Intrinsics(40, 30, 36.0, 36.0, 20.0, 15.0)


def test_depth_of_the_floor_seen_from_above_is_the_height() -> None:
    floor = trimesh.creation.box((20.0, 20.0, 0.02))
    floor.apply_translation([0.0, 0.0, -0.01])  # top face at z = 0
    pose = look_at(
        np.array([0.1, 0.2, 1.5]), np.array([0.1, 0.2, 0.0]), up=np.array([0.0, 1.0, 0.0])
    )
    rgb, depth = render(floor, INTR, pose)
    assert rgb.shape == (30, 40, 3) and rgb.dtype == np.uint8
    # z-depth (along the optical axis) of a plane facing the camera is the same at every pixel.
    np.testing.assert_allclose(depth, 1.5, atol=1e-6)


def test_depth_of_a_tilted_view_of_the_floor_matches_the_ray_plane_intersection() -> None:
    floor = trimesh.creation.box((20.0, 20.0, 0.02))
    floor.apply_translation([0.0, 0.0, -0.01])
    pose = look_at(np.array([-1.0, 0.5, 1.2]), np.array([0.5, 0.0, 0.0]))
    _, depth = render(floor, INTR, pose)
    origins, dirs = camera_rays(INTR, pose)
    t = -origins[:, 2] / dirs[:, 2]  # distance along each ray to z = 0
    expected = (t * (dirs @ pose[:3, 2])).reshape(depth.shape)
    hit = depth > 0
    assert hit.mean() > 0.5
    np.testing.assert_allclose(depth[hit], expected[hit], rtol=1e-6)


def test_depth_of_a_box_face_and_background_where_the_rays_miss() -> None:
    box = trimesh.creation.box((0.4, 0.3, 0.2))
    pose = look_at(np.array([2.0, 0.0, 0.0]), np.zeros(3))
    rgb, depth = render(box, INTR, pose, background=1.0)
    # The centre pixels see the face x = +0.2 head-on, 1.8 m away.
    np.testing.assert_allclose(depth[14:16, 19:21], 1.8, atol=1e-6)
    # The face spans |y| <= 0.15, |z| <= 0.1: at 1.8 m that is 36 * 0.15 / 1.8 = 3 px either side.
    assert depth[15, 19 - 4] == 0.0 and depth[15, 20 + 4] == 0.0
    assert np.all(rgb[depth == 0] == 255)
    assert np.all(rgb[depth > 0].max(axis=1) < 255)


def test_texture_is_deterministic_and_not_periodic() -> None:
    pts = np.stack([np.arange(512) + 0.5, np.full(512, 3.5), np.full(512, -0.5)], axis=1) * 0.01
    a, b = texture_color(pts, 0.01), texture_color(pts, 0.01)
    np.testing.assert_array_equal(a, b)
    assert a.min() >= 0.25 and a.max() <= 1.0
    # Each colour bit of neighbouring cells agrees about half the time: a weakly mixed hash
    # (XOR of products) makes the low bits a checkerboard, which SIFT then mismatches.
    bits = np.round((a - 0.25) / 0.75 * 255).astype(int)
    for bit in range(3):
        same = np.mean(((bits[1:] >> bit) & 1) == ((bits[:-1] >> bit) & 1))
        assert 0.35 < same < 0.65


@pytest.mark.parametrize("cell", [0.05, 0.2])
def test_a_face_on_a_cell_boundary_renders_one_colour_per_cell(cell: float) -> None:
    # The top of this slab is exactly z = 0, a cell boundary: rounding must not flicker
    # between the cells above and below from pixel to pixel.
    floor = trimesh.creation.box((4.0, 4.0, 0.02))
    floor.apply_translation([0.0, 0.0, -0.01])
    pose = look_at(
        np.array([0.013, 0.007, 1.0]), np.array([0.013, 0.007, 0.0]), up=np.array([0.0, 1.0, 0.0])
    )
    rgb, _ = render(floor, INTR, pose, cell=cell)
    origins, dirs = camera_rays(INTR, pose)
    hits = origins + dirs * (-origins[:, 2] / dirs[:, 2])[:, None]
    cells = np.floor(hits[:, :2] / cell).astype(int)
    colours = rgb.reshape(-1, 3)
    for c in np.unique(cells, axis=0):
        members = colours[np.all(cells == c, axis=1)]
        assert len(np.unique(members, axis=0)) == 1

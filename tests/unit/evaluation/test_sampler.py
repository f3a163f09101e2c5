"""The GPD-style sampler: grasps on a graspable box, none on one wider than the gripper."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from sqgrasp.core.gripper import SPOT
from sqgrasp.core.transforms import transform_points
from sqgrasp.evaluation.clouds import depth_cloud, depth_image, mesh_cloud
from sqgrasp.evaluation.sampler import SamplerParams, sample_grasps
from sqgrasp.evaluation.viewpoints import camera_pose

PARAMS = SamplerParams(n_samples=150)


@pytest.fixture(scope="module")
def board() -> trimesh.Trimesh:
    return trimesh.creation.box(extents=[0.05, 0.3, 0.3])  # 5 cm thick: fits the 9 cm opening


def test_grasps_on_a_board_close_across_its_thickness(board: trimesh.Trimesh) -> None:
    g = sample_grasps(mesh_cloud(board, 20_000, seed=0), SPOT, PARAMS, seed=0)
    assert len(g) == PARAMS.top_k
    assert np.all(np.diff(g.score) <= 0)
    closing = g.object_from_grasp[:, :3, 2]
    assert np.all(np.abs(closing[:, 0]) > np.cos(np.radians(30)))
    rot = g.object_from_grasp[:, :3, :3]
    np.testing.assert_allclose(
        np.einsum("nji,njk->nik", rot, rot), np.broadcast_to(np.eye(3), rot.shape), atol=1e-9
    )
    assert np.allclose(np.linalg.det(rot), 1.0)


def test_no_hand_part_is_inside_the_board(board: trimesh.Trimesh) -> None:
    g = sample_grasps(mesh_cloud(board, 20_000, seed=0), SPOT, PARAMS, seed=0)
    half = board.extents / 2
    for pose in g.object_from_grasp:
        for _, centre, ext in SPOT.boxes():
            corners = centre + ext / 2 * np.array(
                [[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]
            )
            pts = transform_points(pose, np.vstack([corners, centre]))
            # A finger, palm or wrist box overlapping the board would put a corner or the
            # centre inside it (the parts are smaller than the board's faces).
            assert not np.any(np.all(np.abs(pts) < half - 1e-4, axis=1))
        # The board lies between the jaws: its mid-plane crosses the closing region's centre.
        lo, hi = SPOT.closing_region()
        c = transform_points(pose, ((lo + hi) / 2)[None])[0]
        assert abs(c[0]) < 0.03


def test_no_grasp_on_a_cube_wider_than_the_opening() -> None:
    cube = trimesh.creation.box(extents=[0.3, 0.3, 0.3])
    g = sample_grasps(mesh_cloud(cube, 20_000, seed=0), SPOT, PARAMS, seed=0)
    assert len(g) == 0


def test_sampler_is_deterministic(board: trimesh.Trimesh) -> None:
    c = mesh_cloud(board, 20_000, seed=1)
    a, b = sample_grasps(c, SPOT, PARAMS, seed=4), sample_grasps(c, SPOT, PARAMS, seed=4)
    np.testing.assert_array_equal(a.object_from_grasp, b.object_from_grasp)


def test_approach_filter_keeps_hands_from_the_camera_side(board: trimesh.Trimesh) -> None:
    d = np.array([0.0, 0.0, -1.0])  # from above, onto the top edge
    g = sample_grasps(
        mesh_cloud(board, 20_000, seed=0),
        SPOT,
        PARAMS,
        seed=0,
        approach_towards=d,
        max_approach_angle=np.radians(60),
    )
    assert len(g) > 0
    assert np.all(g.object_from_grasp[:, :3, 0] @ d >= np.cos(np.radians(60)) - 1e-9)


def test_depth_of_a_wall_at_known_distance() -> None:
    wall = trimesh.creation.box(extents=[0.02, 4.0, 4.0])  # front face at x = 0.01
    cam = camera_pose(np.zeros(3), 2.0, 0.0, 0.0)  # at (2, 0, 0) looking along -x
    depth = depth_image(wall, cam)
    assert depth.shape == (480, 640)
    # z-depth (not ray length) is the same for every pixel of a wall facing the camera.
    np.testing.assert_allclose(depth[depth > 0], 1.99, atol=1e-6)
    cloud = depth_cloud(wall, cam)
    np.testing.assert_allclose(cloud.points[:, 0], 0.01, atol=1e-6)
    assert np.all(cloud.normals[:, 0] > 0.99)  # oriented toward the camera

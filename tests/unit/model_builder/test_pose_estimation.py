"""Camera poses from images alone (pycolmap) and the similarity alignment used to check them."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from mb_scene import SMALL
from scipy.spatial.transform import Rotation

from sqgrasp.core.errors import FailedPrecondition, InvalidInput
from sqgrasp.model_builder.build import ImageInput, build_model, decode_image
from sqgrasp.model_builder.camera import Intrinsics, orbit_poses
from sqgrasp.model_builder.poses import (
    PoseEstimate,
    estimate_poses,
    ground_plane,
    similarity_transform,
)
from sqgrasp.model_builder.render import render
from sqgrasp.model_builder.synthetic import room_capture

SFM_CAMERA = Intrinsics(256, 192, 230.0, 230.0, 128.0, 96.0)
RADIUS = 1.26


def test_similarity_transform_recovers_a_known_one() -> None:
    rng = np.random.default_rng(4)
    src = rng.normal(size=(30, 3))
    rot = Rotation.random(random_state=5).as_matrix()
    dst = 2.7 * src @ rot.T + np.array([0.3, -1.0, 4.0]) + rng.normal(scale=1e-9, size=src.shape)
    scale, r, t = similarity_transform(src, dst)
    assert scale == pytest.approx(2.7, rel=1e-9)
    np.testing.assert_allclose(r, rot, atol=1e-9)
    np.testing.assert_allclose(t, [0.3, -1.0, 4.0], atol=1e-8)


def test_similarity_transform_never_returns_a_reflection() -> None:
    src = np.random.default_rng(1).normal(size=(10, 3))
    mirrored = src * np.array([1.0, 1.0, -1.0])
    _, r, _ = similarity_transform(src, mirrored)
    assert np.linalg.det(r) == pytest.approx(1.0)


@pytest.mark.parametrize(
    "src,dst",
    [
        (np.zeros((2, 3)), np.zeros((2, 3))),
        (np.zeros((4, 3)), np.zeros((5, 3))),
        (np.ones((4, 3)), np.zeros((4, 3))),
    ],
)
def test_similarity_transform_rejects_degenerate_input(src: np.ndarray, dst: np.ndarray) -> None:
    with pytest.raises(InvalidInput, match="similarity_transform"):
        similarity_transform(src, dst)


@pytest.fixture(scope="module")
def ground_scene() -> tuple[list[np.ndarray], list[np.ndarray]]:
    """20 views of a box standing in the textured room (``synthetic.room_capture``), one ring
    30 degrees up (18 degrees apart, 1.26 m from the box's centre)."""
    box = trimesh.creation.box((0.5, 0.4, 0.6))
    capture = room_capture(box, SFM_CAMERA, 20, seed=1, elevations_deg=(30.0,))
    return [decode_image(v, SFM_CAMERA) for v in capture.images], capture.poses


@pytest.fixture(scope="module")
def estimate(ground_scene) -> PoseEstimate:
    images, _ = ground_scene
    return estimate_poses(images, SFM_CAMERA, seed=0)


def test_the_same_views_and_seed_give_the_same_poses(estimate: PoseEstimate, ground_scene) -> None:
    # Two-thread SIFT extraction and the unseeded two-view RANSAC moved the cameras by up to
    # 3 mm between runs on a 60-view room capture, and every later stage of a build with them.
    images, _ = ground_scene
    again = estimate_poses(images, SFM_CAMERA, seed=0)
    assert [p is None for p in again.world_from_camera] == [
        p is None for p in estimate.world_from_camera
    ]
    for p, q in zip(again.world_from_camera, estimate.world_from_camera, strict=True):
        if p is not None:
            np.testing.assert_array_equal(p, q)
    np.testing.assert_array_equal(again.points, estimate.points)


def test_recovered_camera_centres_match_up_to_a_similarity(
    estimate: PoseEstimate, ground_scene
) -> None:
    _, truth = ground_scene
    # The target rate is 55 of 60; before the estimate was made repeatable (single
    # threads, a seeded RANSAC), this scene once registered 19 of 20 in a fresh clone.
    assert estimate.registered >= 18
    assert len(estimate.points) > 300
    assert set(estimate.seconds) == {"extract", "match", "map"}
    pairs = [
        (p, q) for p, q in zip(estimate.world_from_camera, truth, strict=True) if p is not None
    ]
    got = np.array([p[:3, 3] for p, _ in pairs])
    want = np.array([q[:3, 3] for _, q in pairs])
    scale, rot, t = similarity_transform(got, want)
    residual = np.linalg.norm(scale * got @ rot.T + t - want, axis=1)
    # Measured: RMS 2.4 mm on the 1.26 m ring (0.2 %).
    assert np.sqrt(np.mean(residual**2)) < 0.01 * RADIUS
    assert residual.max() < 0.02 * RADIUS
    # The orientations agree too, after the same rotation: within a degree.
    for p, q in pairs:
        rel = (rot @ p[:3, :3]).T @ q[:3, :3]
        assert np.degrees(np.arccos(np.clip((np.trace(rel) - 1) / 2, -1, 1))) < 1.0


def test_an_object_alone_on_plain_background_does_not_register() -> None:
    # What the model builder sees for masked captures: too few SIFT features off the object.
    box = trimesh.creation.box((0.4, 0.3, 0.2))
    images = [render(box, SMALL, p)[0] for p in orbit_poses(6, 1.1, (10.0, 40.0))]
    with pytest.raises(FailedPrecondition, match="pose estimation"):
        estimate_poses(images, SMALL)


def test_a_texture_less_room_fails_naming_the_registered_views() -> None:
    box = trimesh.creation.box((0.5, 0.4, 0.6))
    capture = room_capture(box, SFM_CAMERA, 6, seed=1, elevations_deg=(30.0,), plain=True)
    images = [decode_image(v, SFM_CAMERA) for v in capture.images]
    with pytest.raises(FailedPrecondition, match=r"failed: (0|only [12]) of 6 images registered"):
        estimate_poses(images, SFM_CAMERA)


def test_build_without_poses_reports_the_failed_registration(box_views: list[ImageInput]) -> None:
    unposed = [ImageInput(v.name, v.data) for v in box_views[:6]]
    with pytest.raises(FailedPrecondition, match="too little texture"):
        build_model(unposed, SMALL)


def test_pose_estimation_checks_its_input() -> None:
    with pytest.raises(InvalidInput, match="at least 3 images"):
        estimate_poses([np.zeros((72, 96, 3), np.uint8)] * 2, SMALL)
    with pytest.raises(InvalidInput, match=r"image 1 is \(10, 10, 3\)"):
        estimate_poses(
            [
                np.zeros((72, 96, 3), np.uint8),
                np.zeros((10, 10, 3), np.uint8),
                np.zeros((72, 96, 3), np.uint8),
            ],
            SMALL,
        )


def test_the_ground_plane_is_the_floor_not_a_wall() -> None:
    rng = np.random.default_rng(0)
    floor = np.column_stack([rng.uniform(-3, 3, (400, 2)), rng.normal(0.0, 1e-3, 400)])
    wall = np.column_stack([np.full(600, 3.0), rng.uniform(-3, 3, 600), rng.uniform(0, 2.5, 600)])
    cameras = orbit_poses(12, 1.5, (30.0,), target=np.array([0.0, 0.0, 0.4]))
    # A frame of SfM's own: rotated, shifted and scaled.
    rot = Rotation.random(random_state=3).as_matrix()
    to_sfm = np.eye(4)
    to_sfm[:3, :3], to_sfm[:3, 3] = 0.5 * rot, [1.0, 2.0, -0.5]
    pts = np.concatenate([floor, wall]) @ to_sfm[:3, :3].T + to_sfm[:3, 3]
    poses = []
    for p in cameras:
        q = p.copy()
        q[:3, :3] = rot @ p[:3, :3]
        q[:3, 3] = to_sfm[:3, :3] @ p[:3, 3] + to_sfm[:3, 3]
        poses.append(q)
    plane = ground_plane(pts, poses)
    assert plane is not None
    normal, offset = plane
    np.testing.assert_allclose(normal, rot[:, 2], atol=1e-2)
    heights = np.array([q[:3, 3] for q in poses]) @ normal + offset
    want = 0.5 * np.array([p[2, 3] for p in cameras])  # camera heights, in SfM units
    np.testing.assert_allclose(heights, want, atol=5e-3)
    assert ground_plane(pts[:20], poses) is None

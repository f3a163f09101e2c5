"""Mask-free isolation of an object standing in a textured scene (``model_builder.isolate``)
and the build that uses it."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from mb_scene import SMALL
from scipy.spatial.transform import Rotation

from sqgrasp.core.errors import FailedPrecondition
from sqgrasp.model_builder.build import (
    BuildOptions,
    BuildResult,
    ImageInput,
    build_model,
    decode_image,
    plain_background,
)
from sqgrasp.model_builder.camera import Intrinsics, orbit_poses
from sqgrasp.model_builder.isolate import (
    isolate_object,
    object_region,
    scene_planes,
    seen_sphere,
)
from sqgrasp.model_builder.quality import mesh_volume_iou
from sqgrasp.model_builder.radiance_field import FieldParams
from sqgrasp.model_builder.synthetic import room_capture, views

SFM_CAMERA = Intrinsics(256, 192, 230.0, 230.0, 128.0, 96.0)
BOX = (0.4, 0.3, 0.35)
# The sparse field coarse to fine, 24 -> 48 cells, 60 steps, on 128 x 96 px.
FAST = BuildOptions(
    name="box",
    max_image_side=128,
    field=FieldParams(
        resolution=48, levels=2, rays_per_batch=1024, iterations=60, device="cpu", seed=3
    ),
)


@pytest.fixture(scope="module")
def standing_box() -> trimesh.Trimesh:
    box = trimesh.creation.box(BOX)
    box.apply_translation([0.0, 0.0, BOX[2] / 2])
    return box


@pytest.fixture(scope="module")
def built_without_masks(standing_box: trimesh.Trimesh) -> BuildResult:
    """40 views of the box in the textured room (rings 25 and 45 deg up, 18 deg apart: what
    pycolmap needs), poses given, no masks."""
    capture = room_capture(
        standing_box, SFM_CAMERA, 40, seed=2, elevations_deg=(25.0, 45.0), with_poses=True
    )
    return build_model(capture.images, SFM_CAMERA, FAST)


def test_a_textured_scene_without_masks_gives_the_object_alone(
    built_without_masks: BuildResult, standing_box: trimesh.Trimesh
) -> None:
    result = built_without_masks
    # Measured 0.933 (the masks the generator knows give 0.75-0.95 at these settings).
    assert mesh_volume_iou(result.mesh, standing_box) >= 0.85
    # No floor, no wall: the mesh's box is the object's within a few cm (measured 2.3 cm).
    assert np.abs(result.mesh.bounds - standing_box.bounds).max() < 0.04
    assert result.mesh.bounds[0, 2] > -0.01  # nothing under the floor's plane either
    info = result.info
    assert info["isolation"] == "region"
    assert info["scale_source"] == "given poses (1.0 m per unit)"
    region = info["region"]
    assert region["object_points"] >= 30
    # The region stands on the floor and holds the box with a margin, not the room.
    assert region["region_corner"][2] == pytest.approx(0.0, abs=0.02)
    # ... and records that floor: the world's z = 0 here (poses given in metres).
    np.testing.assert_allclose(region["floor_plane"], [0.0, 0.0, 1.0, 0.0], atol=0.01)
    size = region["region_size"]
    assert np.all(np.array([*sorted(size[:2]), size[2]]) < np.array([0.3, 0.4, 0.35]) + 0.25)
    assert 0.1 < region["mask_share_mean"] < 0.6


def test_plain_background_views_are_told_from_a_scene(standing_box: trimesh.Trimesh) -> None:
    poses = orbit_poses(4, 1.2, (20.0,), target=np.array([0.0, 0.0, 0.2]))
    plain = [decode_image(v, SMALL) for v in views(standing_box, SMALL, poses)]
    assert plain_background(plain, 1.0)
    room = room_capture(standing_box, SMALL, 4, seed=0, elevations_deg=(20.0,))
    assert not plain_background([decode_image(v, SMALL) for v in room.images], 1.0)


def _room_points(rng: np.random.Generator, with_object: bool) -> np.ndarray:
    """SfM-like points of a 6 m room (floor z = 0, four walls 2.6 m tall) and, when asked,
    of a 0.4 x 0.3 x 0.35 m box standing at the origin."""
    floor = np.column_stack([rng.uniform(-3, 3, (800, 2)), rng.normal(0.0, 2e-3, 800)])
    walls = []
    for axis in range(2):
        for side in (-3.0, 3.0):
            w = np.column_stack([rng.uniform(-3, 3, 300), rng.uniform(0.0, 2.6, 300)])
            walls.append(np.insert(w, axis, side, axis=1))
    # Rows of features at the same heights on every wall (a texture's grid): a level plane
    # through them holds many points but is no surface.
    for wall in walls:
        wall[:100, 2] = 0.96
    parts = [floor, *walls]
    if with_object:
        half = np.array(BOX) / 2
        obj = rng.uniform(-1, 1, (400, 3)) * half
        face = rng.integers(0, 3, 400)
        obj[np.arange(400), face] = np.sign(obj[np.arange(400), face]) * half[face]
        parts.append(obj + [0.0, 0.0, half[2]])
    return np.concatenate(parts)


def _ring(n: int = 12) -> list[np.ndarray]:
    return orbit_poses(n, 1.2, (30.0,), target=np.array([0.0, 0.0, 0.18]))


def test_the_scene_planes_are_the_floor_and_the_walls() -> None:
    points = _room_points(np.random.default_rng(0), with_object=False)
    cams = np.array([p[:3, 3] for p in _ring()])
    planes = scene_planes(points, cams, np.array([0.0, 0.0, 0.18]), 0.5, seed=0)
    np.testing.assert_allclose(planes[0].normal, [0.0, 0.0, 1.0])
    assert len(planes) == 5  # not the level plane through the rows of features
    normals = sorted(tuple(np.round(p.normal, 2) + 0.0) for p in planes[1:])
    # Each wall's normal faces the cameras, the wall 3 m from the room's middle.
    assert normals == [(-1.0, 0.0, 0.0), (0.0, -1.0, 0.0), (0.0, 1.0, 0.0), (1.0, 0.0, 0.0)]
    np.testing.assert_allclose([p.offset for p in planes[1:]], 3.0, atol=0.01)


def test_the_region_is_the_object_the_cameras_look_at() -> None:
    rng = np.random.default_rng(1)
    points = _room_points(rng, with_object=True)
    # SfM's frame is its own: rotated, shifted and scaled.
    rot = Rotation.random(random_state=2).as_matrix()
    to_sfm = np.eye(4)
    to_sfm[:3, :3], to_sfm[:3, 3] = 0.4 * rot, [0.5, -1.0, 2.0]
    sfm_points = points @ to_sfm[:3, :3].T + to_sfm[:3, 3]
    poses = [to_sfm @ p for p in _ring()]
    for p in poses:
        p[:3, :3] /= 0.4  # scaled rotation back to a rotation
    ground = (rot[:, 2], float(-(rot[:, 2] @ to_sfm[:3, 3])))
    lower, upper, world_from_region, n = object_region(sfm_points, poses, SFM_CAMERA, ground)
    assert n >= 300
    np.testing.assert_allclose(world_from_region[:3, 2], rot[:, 2], atol=1e-9)
    size = (upper - lower) / 0.4  # metres
    # Across: 0.4 x 0.3 m grown by 15 % of 0.4 m. Up: from 2 % of the widest side under the
    # floor to the top of the sphere every view sees (whatever the points' own top).
    centre, radius = seen_sphere(_ring(), SFM_CAMERA)
    np.testing.assert_allclose(
        [*sorted(size[:2]), size[2]], [0.42, 0.52, centre[2] + radius + 0.0104], atol=0.01
    )
    assert size[2] > BOX[2] + 0.1


def test_the_region_holds_an_upper_part_without_sfm_points() -> None:
    # A chair's thin back holds few SfM points: the box's upper 60 % here has none at all.
    points = _room_points(np.random.default_rng(1), with_object=True)
    on_box = (np.abs(points[:, 0]) <= BOX[0] / 2 + 1e-9) & (
        np.abs(points[:, 1]) <= BOX[1] / 2 + 1e-9
    )
    points = points[~on_box | (points[:, 2] < 0.4 * BOX[2])]
    ground = (np.array([0.0, 0.0, 1.0]), 0.0)
    lower, upper, _, _ = object_region(points, _ring(), SFM_CAMERA, ground)
    assert upper[2] > BOX[2] + 0.05
    assert lower[2] < 0.0


def test_no_object_in_the_middle_is_a_clear_error() -> None:
    points = _room_points(np.random.default_rng(2), with_object=False)
    poses = _ring()
    ground = (np.array([0.0, 0.0, 1.0]), 0.0)
    with pytest.raises(
        FailedPrecondition, match=r"cannot isolate the object: 0 of 2000 SfM points lie within"
    ):
        object_region(points, poses, SFM_CAMERA, ground)
    images = [np.zeros((SFM_CAMERA.height, SFM_CAMERA.width, 3), np.uint8)] * len(poses)
    with pytest.raises(FailedPrecondition, match="no floor plane among the 2000 SfM points"):
        isolate_object(images, poses, SFM_CAMERA, points, None)


def test_a_scene_without_poses_or_texture_fails_before_isolation() -> None:
    # The blank room: pycolmap registers nothing, and says so (isolation never runs).
    box = trimesh.creation.box(BOX)
    capture = room_capture(box, SFM_CAMERA, 6, seed=1, elevations_deg=(30.0,), plain=True)
    unposed = [ImageInput(v.name, v.data) for v in capture.images]
    with pytest.raises(FailedPrecondition, match="images registered"):
        build_model(unposed, SFM_CAMERA, FAST)

"""build_model end to end on a synthetic box: metric mesh, scale, determinism, bad input."""

from __future__ import annotations

import io
from dataclasses import replace

import numpy as np
import pytest
import trimesh
from mb_scene import BOX_EXTENTS, ELEVATIONS, SMALL
from PIL import Image

from sqgrasp.core.errors import InvalidInput
from sqgrasp.model_builder.build import (
    PLAIN_FALLBACK_BORDER,
    BuildOptions,
    BuildResult,
    ImageInput,
    _scale,
    border_background,
    build_model,
    decode_image,
    plain_background,
)
from sqgrasp.model_builder.camera import Intrinsics, orbit_poses
from sqgrasp.model_builder.quality import mesh_volume_iou
from sqgrasp.model_builder.radiance_field import FieldParams
from sqgrasp.model_builder.synthetic import encode_png, room_capture, views

# The sparse field coarse to fine, 24 -> 48 cells, 60 steps (~15 s on one core).
FAST = BuildOptions(
    name="box",
    field=FieldParams(
        resolution=48, levels=2, rays_per_batch=1024, iterations=60, device="cpu", seed=3
    ),
)


@pytest.fixture(scope="module")
def built(box_views: list[ImageInput]) -> tuple[BuildResult, list[tuple[float, str]]]:
    seen: list[tuple[float, str]] = []
    result = build_model(box_views, SMALL, FAST, progress=lambda f, m: seen.append((f, m)))
    return result, seen


def test_box_comes_back_as_a_metric_solid(built, box_mesh: trimesh.Trimesh) -> None:
    result, _ = built
    mesh = result.mesh
    assert mesh.is_watertight and mesh.volume > 0
    iou = mesh_volume_iou(mesh, box_mesh)
    # Measured 0.90 at this setting (the dense 32^3 field of before: 0.90 as well).
    assert iou >= 0.82, iou
    half = np.asarray(BOX_EXTENTS) / 2
    np.testing.assert_allclose(mesh.bounds, [-half, half], atol=0.03)
    assert result.info["pose_source"] == "given"
    assert result.info["isolation"] == "plain background"
    assert result.info["region"] is None
    assert result.info["device"] == "cpu"
    assert result.info["registered"] == len(result.world_from_camera) == 15
    assert set(result.info["seconds"]) == {"poses", "hull", "train", "carve", "mesh"}


def test_progress_rises_to_one(built) -> None:
    _, seen = built
    fractions = [f for f, _ in seen]
    assert fractions == sorted(fractions)
    assert fractions[-1] == 1.0 and all(0.0 <= f <= 1.0 for f in fractions)
    messages = [m for _, m in seen if "held-out PSNR" in m]
    assert messages and "level 2/2" in messages[-1] and "step 60/60" in messages[-1]


def test_the_training_log_reports_held_out_psnr(built) -> None:
    result, _ = built
    assert result.info["levels"] == 2 and result.info["held_out_views"] == [5]
    log = result.info["training"]
    assert log["step"] == sorted(log["step"]) and log["step"][-1] == 60
    assert log["level"][0] == 0 and log["level"][-1] == 1
    assert log["psnr_held_out_db"][-1] > log["psnr_held_out_db"][0] + 3.0


def test_same_seed_same_mesh(built, box_views: list[ImageInput]) -> None:
    again = build_model(box_views, SMALL, FAST)
    np.testing.assert_array_equal(again.mesh.vertices, built[0].mesh.vertices)
    np.testing.assert_array_equal(again.mesh.faces, built[0].mesh.faces)


def test_metres_per_unit_scales_the_mesh_and_the_poses(
    built, box_mesh: trimesh.Trimesh, box_poses: list[np.ndarray]
) -> None:
    # The same scene in decimetres: the box and the camera positions are 10x larger numbers,
    # and metres_per_unit = 0.1 must give back the metric box.
    units = 0.1
    scaled_box = box_mesh.copy()
    scaled_box.apply_scale(1 / units)
    scaled_poses = []
    for p in box_poses:
        q = p.copy()
        q[:3, 3] /= units
        scaled_poses.append(q)
    result = build_model(
        views(scaled_box, SMALL, scaled_poses), SMALL, replace(FAST, metres_per_unit=units)
    )
    np.testing.assert_allclose(result.mesh.bounds, built[0].mesh.bounds, atol=2e-3)
    assert mesh_volume_iou(result.mesh, built[0].mesh) > 0.97
    for got, want in zip(result.world_from_camera, box_poses, strict=True):
        np.testing.assert_allclose(got, want, atol=1e-9)
    np.testing.assert_allclose(result.info["box_lower"], built[0].info["box_lower"], atol=1e-6)


def _png(width: int, height: int) -> bytes:
    return encode_png(np.full((height, width, 3), 255, dtype=np.uint8))


def test_too_few_images(box_views: list[ImageInput]) -> None:
    with pytest.raises(InvalidInput, match=r"need 3\.\.400 images, got 0"):
        build_model([], SMALL, FAST)
    with pytest.raises(InvalidInput, match=r"need 3\.\.400 images, got 2"):
        build_model(box_views[:2], SMALL, FAST)


def test_undecodable_bytes_name_the_image(box_views: list[ImageInput]) -> None:
    bad = [*box_views[:3], ImageInput("junk.png", b"not an image at all")]
    with pytest.raises(InvalidInput, match=r"'junk\.png' is not a readable PNG/JPEG"):
        build_model(bad, SMALL, FAST)


def test_empty_image_bytes(box_views: list[ImageInput]) -> None:
    with pytest.raises(InvalidInput, match=r"image 3 \('empty\.png'\) is empty"):
        build_model([*box_views[:3], ImageInput("empty.png", b"")], SMALL, FAST)


def test_image_size_must_match_the_intrinsics(box_views: list[ImageInput]) -> None:
    odd = ImageInput("small.png", _png(48, 36), box_views[0].world_from_camera)
    with pytest.raises(InvalidInput, match=r"'small\.png' is 48x36, the intrinsics say 96x72"):
        build_model([*box_views[:3], odd], SMALL, FAST)


def test_a_jpeg_is_accepted_as_well(box_views: list[ImageInput]) -> None:
    buf = io.BytesIO()
    Image.open(io.BytesIO(box_views[0].data)).convert("RGB").save(buf, format="JPEG", quality=95)
    tiny = replace(FAST, field=replace(FAST.field, iterations=2))
    jpeg = ImageInput("v0.jpg", buf.getvalue(), box_views[0].world_from_camera)
    result = build_model([jpeg, *box_views[1:]], SMALL, tiny)
    assert result.info["images"] == 15


def test_a_bad_pose_is_refused(box_views: list[ImageInput]) -> None:
    skewed = np.eye(4)
    skewed[0, 1] = 0.5
    bad = ImageInput("skew.png", box_views[0].data, skewed)
    with pytest.raises(
        InvalidInput,
        match=r"image 0 \('skew\.png'\) world_from_camera: rotation part is not "
        "orthonormal",
    ):
        build_model([bad, *box_views[1:]], SMALL, FAST)


def test_plain_background_only_has_nothing_to_build(box_views: list[ImageInput]) -> None:
    blank = [ImageInput(v.name, _png(96, 72), v.world_from_camera) for v in box_views[:4]]
    with pytest.raises(InvalidInput, match="no foreground pixels"):
        build_model(blank, SMALL, FAST)


def test_masks_isolate_the_object_in_a_textured_room(box_mesh: trimesh.Trimesh) -> None:
    capture = room_capture(box_mesh, SMALL, 15, seed=2, with_poses=True)
    result = build_model(capture.images, SMALL, FAST, masks=capture.masks)
    standing = box_mesh.copy()
    standing.apply_translation([0.0, 0.0, -box_mesh.bounds[0, 2]])
    # Measured 0.75 (no view from below the floor: the underside is what the hull leaves).
    assert mesh_volume_iou(result.mesh, standing) >= 0.7
    assert result.info["isolation"] == "masks"


def test_masks_of_the_wrong_count_or_size_are_refused(box_views: list[ImageInput]) -> None:
    good = np.ones((SMALL.height, SMALL.width), dtype=bool)
    with pytest.raises(InvalidInput, match="got 2 masks for 15 images"):
        build_model(box_views, SMALL, FAST, masks=[good, good])
    wrong = [good] * 14 + [np.ones((10, 10), dtype=bool)]
    with pytest.raises(InvalidInput, match=r"mask 14 is \(10, 10\); the intrinsics say \(72, 96\)"):
        build_model(box_views, SMALL, FAST, masks=wrong)
    with pytest.raises(InvalidInput, match="mask 0 is empty"):
        build_model(box_views, SMALL, FAST, masks=[~good] + [good] * 14)


def test_the_scale_and_its_source() -> None:
    a, b = np.eye(4), np.eye(4)
    b[:3, 3] = [2.0, 0.0, 0.0]  # two SfM units apart, known to be 1 m: 0.5 m per unit
    known = BuildOptions(camera_distance=(0, 1, 1.0))
    assert _scale(known, [a, b, None], "pycolmap") == (
        0.5,
        "known distance 1.0 m between the cameras of views 0 and 1",
    )
    assert _scale(BuildOptions(), [a, b], "given")[1] == "given poses (1.0 m per unit)"
    assert "no known distance" in _scale(BuildOptions(), [a, b], "pycolmap")[1]
    with pytest.raises(InvalidInput, match="view 2, which is not a registered view"):
        _scale(BuildOptions(camera_distance=(0, 2, 1.0)), [a, b, None], "pycolmap")
    with pytest.raises(InvalidInput, match="camera_distance must be > 0 m"):
        BuildOptions(camera_distance=(0, 1, 0.0))


def test_the_artifact_records_the_scale_source(built) -> None:
    assert built[0].info["scale_source"] == "given poses (1.0 m per unit)"


@pytest.mark.parametrize("mpu", [0.0, -1.0, float("nan"), float("inf")])
def test_metres_per_unit_must_be_positive(mpu: float) -> None:
    with pytest.raises(InvalidInput, match="metres_per_unit must be > 0"):
        BuildOptions(metres_per_unit=mpu)


def test_intrinsics_of_another_camera_are_refused(box_views: list[ImageInput]) -> None:
    other = Intrinsics(640, 480, 552.0, 552.0, 320.0, 240.0)
    with pytest.raises(InvalidInput, match="the intrinsics say 640x480"):
        build_model(box_views[:3], other, FAST)


def test_a_close_up_on_the_plain_background_is_built_on_it(box_mesh: trimesh.Trimesh) -> None:
    """From 0.32 m the box fills most of each view: only 36 % of the border is the plain
    grey, so the views count as a scene; SfM then finds nothing to register, and the build
    falls back to the plain background (as before mask-free isolation existed) instead of
    failing."""
    close = views(box_mesh, SMALL, orbit_poses(15, 0.32, ELEVATIONS))
    pixels = [decode_image(v, SMALL) for v in close]
    assert not plain_background(pixels, 1.0)
    assert PLAIN_FALLBACK_BORDER < border_background(pixels, 1.0) < 0.5
    result = build_model(close, SMALL, FAST)
    assert result.info["isolation"] == "plain background"
    # The same mesh as the plain path gives (0.317 when written; the views cut the box).
    assert mesh_volume_iou(result.mesh, box_mesh) > 0.25

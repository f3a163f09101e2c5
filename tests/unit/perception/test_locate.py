"""perception.locate / references / inputs: depth refinement and its refusals, the stored
form of the references, the frame decoders, and when the robot re-localises."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
import trimesh

from sqgrasp.core.errors import FailedPrecondition, InvalidInput
from sqgrasp.model_builder.camera import Intrinsics, look_at, sphere_poses
from sqgrasp.model_builder.render import render
from sqgrasp.model_builder.synthetic import encode_png
from sqgrasp.perception import inputs
from sqgrasp.perception import object_pose as op
from sqgrasp.perception import references as references_module
from sqgrasp.perception.locate import locate, refine_with_depth
from sqgrasp.perception.references import reference_distance, rendered_references, texture_cell
from sqgrasp.robot.loop import Relocalise, keep_pose
from sqgrasp.store import codecs

CAMERA = Intrinsics(320, 240, 276.0, 276.0, 160.0, 120.0)


@pytest.fixture(scope="module")
def box() -> trimesh.Trimesh:
    return trimesh.creation.box((0.6, 0.4, 0.8))


@pytest.fixture(scope="module")
def refs(box):
    return rendered_references(box, CAMERA, n_views=12)


def _view(box, az: float, el: float, r: float):
    a, e = np.radians(az), np.radians(el)
    pose = look_at(
        r * np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)]), [0, 0, 0]
    )
    rgb, depth = render(
        box,
        CAMERA,
        pose,
        cell=texture_cell(box),
        light=np.array([-0.4, 0.3, 0.8]) / np.linalg.norm([-0.4, 0.3, 0.8]),
    )
    return rgb, depth, pose


def test_sphere_poses_look_at_the_target_from_the_band(box) -> None:
    poses = sphere_poses(40, 2.0, target=np.array([0.0, 0.0, 0.5]))
    eyes = np.array([p[:3, 3] for p in poses]) - [0.0, 0.0, 0.5]
    np.testing.assert_allclose(np.linalg.norm(eyes, axis=1), 2.0)
    el = np.degrees(np.arcsin(eyes[:, 2] / 2.0))
    assert el.min() >= -20.0 and el.max() <= 75.0 and len({round(e, 6) for e in el}) == 40
    for p, eye in zip(poses, eyes, strict=True):  # optical axis toward the target
        np.testing.assert_allclose(p[:3, 2], -eye / 2.0, atol=1e-12)
    with pytest.raises(InvalidInput, match="elevations"):
        sphere_poses(4, 1.0, elevations_deg=(10.0, 90.0))


def test_rendered_references_add_near_views_on_the_hand_cameras_band(box, refs) -> None:
    """12 views at the reference distance, then 6 at NEAR_DISTANCE of it, between the
    NEAR_ELEVATIONS_DEG, all looking at the box's centre."""
    far = reference_distance(box, CAMERA)
    eyes = np.array([v.object_from_camera[:3, 3] for v in refs.views]) - box.bounds.mean(axis=0)
    dist = np.linalg.norm(eyes, axis=1)
    assert len(refs.views) == 12 + int(12 * references_module.NEAR_SHARE) == 18
    np.testing.assert_allclose(dist[:12], far)
    np.testing.assert_allclose(dist[12:], references_module.NEAR_DISTANCE * far)
    el = np.degrees(np.arcsin(eyes[12:, 2] / dist[12:]))
    lo, hi = references_module.NEAR_ELEVATIONS_DEG
    assert el.min() >= lo and el.max() <= hi
    assert all(len(v.points) > 20 for v in refs.views)  # each near view has its keypoints


def test_depth_refines_the_pose_and_a_wrong_pose_or_depth_is_refused(box, refs) -> None:
    rgb, depth, pose = _view(box, 60.0, 25.0, 1.8)
    found = locate(rgb, CAMERA, np.eye(4), refs, depth=depth)
    assert found.depth_refined and found.depth_inlier_fraction >= 0.95
    assert found.explained_fraction >= 0.95 and found.depth_rms_m < 0.003
    np.testing.assert_allclose(found.object_from_camera, pose, atol=2e-3)
    camera_from_object = np.linalg.inv(pose)
    # A pose 0.3 m off is not pulled back (pairs beyond 6 cm are ignored): refused.
    off = camera_from_object.copy()
    off[:3, 3] += [0.3, 0.0, 0.0]
    with pytest.raises(FailedPrecondition, match="no reliable pose: the depth"):
        refine_with_depth(off, depth, CAMERA, refs)
    # Depth of a wall where the box should be: nothing on the model.
    with pytest.raises(FailedPrecondition, match="no reliable pose"):
        refine_with_depth(camera_from_object, np.full_like(depth, 3.5), CAMERA, refs)
    with pytest.raises(FailedPrecondition, match="0 points near the pose"):
        refine_with_depth(camera_from_object, np.zeros_like(depth), CAMERA, refs)
    with pytest.raises(InvalidInput, match="depth must be"):
        locate(rgb, CAMERA, np.eye(4), refs, depth=depth[:10])
    with pytest.raises(InvalidInput, match="mask is empty"):
        locate(rgb, CAMERA, np.eye(4), refs, mask=np.zeros(depth.shape, bool))


def test_a_pose_off_along_the_line_of_sight_is_recovered_from_a_shifted_start(
    box, refs, monkeypatch
) -> None:
    """12 cm too far (the colour pose's least sure direction): ICP from there settles
    unconfirmed, from the start moved back along the ray it finds the pose."""
    import sqgrasp.perception.locate as located

    _, depth, pose = _view(box, 60.0, 25.0, 1.8)
    camera_from_object = np.linalg.inv(pose)
    far = camera_from_object.copy()
    far[:3, 3] *= 1.0 + 0.12 / np.linalg.norm(far[:3, 3])
    got, (inliers, explained, _) = refine_with_depth(far, depth, CAMERA, refs)
    np.testing.assert_allclose(got, camera_from_object, atol=2e-3)
    assert inliers >= 0.95 and explained >= 0.95
    monkeypatch.setattr(located, "RAY_SHIFTS_M", ())
    with pytest.raises(FailedPrecondition, match="the depth does not confirm it"):
        refine_with_depth(far, depth, CAMERA, refs)


def test_an_occluder_in_front_of_the_object_does_not_count_against_its_pose(box, refs) -> None:
    """A board 8 cm in front of the box over half its columns, in the depth: its points are
    the ones set aside as in front of the model, and the pose is confirmed on the rest
    (counted as unexplained, the board's points would be 40% of those near the pose)."""
    from sqgrasp.perception.locate import _depth_points, _in_front

    _, depth, pose = _view(box, 60.0, 25.0, 1.8)
    seen = depth > 0
    cols = np.flatnonzero(seen.any(axis=0))
    rows = np.flatnonzero(seen.any(axis=1))
    board = depth.copy()
    span = cols[-1] - cols[0]
    near = depth[seen].min() - 0.08
    board[rows[0] : rows[-1] + 1, cols[0] + int(0.2 * span) : cols[0] + int(0.7 * span)] = near
    truth = np.linalg.inv(pose)
    pts = _depth_points(board, CAMERA, None, truth[:3, 3], refs.radius + 0.05)
    on_board = np.isclose(pts[:, 2], near)
    assert on_board.mean() > 0.3
    flagged = _in_front(pts, truth, CAMERA, refs, 0.03)
    np.testing.assert_array_equal(flagged, on_board)
    start = truth.copy()
    start[:3, 3] += [0.01, -0.01, 0.02]
    got, (inliers, explained, _) = refine_with_depth(start, board, CAMERA, refs)
    np.testing.assert_allclose(got, truth, atol=2e-3)
    assert inliers >= 0.95 and explained >= 0.9


def test_a_mask_keeps_the_pose_and_a_mask_elsewhere_finds_nothing(box, refs) -> None:
    rgb, depth, pose = _view(box, 200.0, 30.0, 1.6)
    found = locate(rgb, CAMERA, np.eye(4), refs, mask=depth > 0)
    np.testing.assert_allclose(found.object_from_camera[:3, 3], pose[:3, 3], atol=0.02)
    elsewhere = np.zeros(depth.shape, bool)
    elsewhere[:20, :20] = True
    with pytest.raises(FailedPrecondition, match="no reliable pose: 0 inliers"):
        locate(rgb, CAMERA, np.eye(4), refs, mask=elsewhere)


def test_references_round_trip_through_their_codec(refs) -> None:
    back = codecs.decode_references(codecs.encode_references(refs))
    assert len(back.views) == len(refs.views) and back.source == "rendered"
    for a, b in zip(refs.views, back.views, strict=True):
        np.testing.assert_array_equal(a.points, b.points)
        np.testing.assert_allclose(a.descriptors, b.descriptors, atol=1e-3)  # float16
        np.testing.assert_array_equal(a.channel, b.channel)
    channels = np.unique(np.concatenate([v.channel for v in back.views]))
    assert set(channels.tolist()) == {op.GREY, *op.OPPONENT}  # grey and both colour channels
    np.testing.assert_array_equal(back.surface_points, refs.surface_points)
    assert back.radius == refs.radius
    with pytest.raises(InvalidInput, match="not a references artifact"):
        codecs.decode_references(codecs.encode_superquadrics([]))


def test_frames_decode_with_the_reason_when_wrong() -> None:
    depth = np.array([[0.0, 1.234], [2.5, 0.001]] * 4).reshape(8, 2).repeat(4, axis=1)
    png = inputs.encode_depth_png(depth)
    np.testing.assert_allclose(inputs.decode_depth(png, depth.shape, 0.001), depth, atol=5e-4)
    with pytest.raises(InvalidInput, match="depth: 8x8 px, the image is 4x4"):
        inputs.decode_depth(png, (4, 4), 0.001)
    with pytest.raises(InvalidInput, match="depth_scale"):
        inputs.decode_depth(png, depth.shape, 0.0)
    with pytest.raises(InvalidInput, match="image: not a readable"):
        inputs.decode_image(b"GIF89a....")
    rgb = np.zeros((8, 8, 3), np.uint8)
    with pytest.raises(InvalidInput, match="depth: a single-channel PNG"):
        inputs.decode_depth(encode_png(rgb), (8, 8), 0.001)
    assert inputs.decode_mask(encode_png(rgb[..., 0] + 1), (8, 8)).all()


def _located(x: float, inliers: int, yaw_deg: float = 0.0) -> SimpleNamespace:
    t = np.eye(4)
    c, s = np.cos(np.radians(yaw_deg)), np.sin(np.radians(yaw_deg))
    t[:2, :2] = [[c, -s], [s, c]]
    t[0, 3] = x
    return SimpleNamespace(world_from_object=t, inliers=inliers)


def test_the_robot_re_localises_when_the_object_moved_or_confidence_is_higher() -> None:
    policy = Relocalise()
    first = _located(1.0, 100)
    assert keep_pose(None, first, policy) == (first, "first pose")
    moved = _located(1.05, 40)
    got, why = keep_pose(first, moved, policy)
    assert got is moved and why.startswith("object moved (5.0 cm")
    turned = _located(1.0, 40, yaw_deg=10.0)
    assert keep_pose(first, turned, policy)[0] is turned
    weaker = _located(1.002, 30)  # same place, confidence dropped: the better pose stays
    got, why = keep_pose(first, weaker, policy)
    assert got is first and "kept (100 inliers" in why
    better = _located(1.002, 150)
    assert keep_pose(first, better, policy)[0] is better


def test_a_grey_pose_the_certainty_check_refuses_is_tried_again_with_colour(
    box, refs, monkeypatch
) -> None:
    """Without depth, a grey pose on enough inliers (no colour step) whose rotation the
    certainty check refuses is solved again with the colour channels' keypoints added; that
    pose passes the same check or its refusal is the answer. The check's limit is set
    between the two poses' figures on a real view (chair2's seed-4 miss in bench_locate:
    90 grey inliers 2.7 deg uncertain, 436 with colour)."""
    rgb, _, pose = _view(box, 30.0, 25.0, 1.6)
    views = list(refs.views)
    grey = op.sift_features(rgb)
    on_grey = op.solve_pnp(grey, views, CAMERA, stacked=refs.stacked)
    assert on_grey.inliers >= op.AMBIGUITY_BELOW  # locate's grey pose stands on its own
    joined = grey.join(op.colour_features(rgb, near=grey.xy))
    on_both = op.solve_pnp(joined, views, CAMERA, stacked=refs.stacked)
    std_grey = op.pose_std(on_grey.camera_from_object, on_grey.xyz, CAMERA, on_grey.rms_error_px)
    std_both = op.pose_std(on_both.camera_from_object, on_both.xyz, CAMERA, on_both.rms_error_px)
    assert on_both.inliers > on_grey.inliers and std_both[0] < std_grey[0]
    assert locate(rgb, CAMERA, np.eye(4), refs).inliers == on_grey.inliers  # certain enough
    monkeypatch.setattr(op, "MAX_ROTATION_STD_DEG", 0.5 * (std_grey[0] + std_both[0]))
    found = locate(rgb, CAMERA, np.eye(4), refs)
    assert found.inliers == on_both.inliers
    np.testing.assert_allclose(found.object_from_camera[:3, 3], pose[:3, 3], atol=0.02)
    monkeypatch.setattr(op, "MAX_ROTATION_STD_DEG", 0.5 * std_both[0])
    with pytest.raises(FailedPrecondition, match=f"its {on_both.inliers} inliers leave"):
        locate(rgb, CAMERA, np.eye(4), refs)


def test_the_colour_channels_are_searched_where_the_grey_keypoints_are(box) -> None:
    """colour_features(near=grey keypoints): SIFT on their box (NEAR_MARGIN_PX around it)
    only. On an object against a plain background that box holds the object, and the
    colour keypoints are those of the whole frame; points in one corner give none outside
    that corner's box."""
    rgb, _, _ = _view(box, 120.0, 35.0, 1.6)
    grey = op.sift_features(rgb)
    whole = op.colour_features(rgb)
    near = op.colour_features(rgb, near=grey.xy)
    assert len(whole.xy) > 100
    lo, hi = grey.xy.min(axis=0) - op.NEAR_MARGIN_PX, grey.xy.max(axis=0) + op.NEAR_MARGIN_PX
    assert np.all((near.xy >= lo - 1) & (near.xy <= hi + 1))
    for c in op.OPPONENT:
        a, b = whole.xy[whole.channel == c], near.xy[near.channel == c]
        d = np.linalg.norm(a[:, None] - b[None], axis=2).min(axis=1)
        assert np.count_nonzero(d < 0.5) >= 0.95 * len(a), (np.count_nonzero(d < 0.5), len(a))
    corner = op.colour_features(rgb, near=np.array([[10.0, 10.0], [30.0, 20.0]]))
    assert np.all(corner.xy <= [30 + op.NEAR_MARGIN_PX + 1, 20 + op.NEAR_MARGIN_PX + 1])

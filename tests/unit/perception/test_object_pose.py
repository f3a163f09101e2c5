"""Object pose from one image: known poses on rendered views of a textured box, failures and
checks."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from sqgrasp.core.errors import FailedPrecondition, InvalidInput
from sqgrasp.model_builder.camera import Intrinsics, look_at
from sqgrasp.model_builder.render import render
from sqgrasp.perception import object_pose as op

CAMERA = Intrinsics(320, 240, 276.0, 276.0, 160.0, 120.0)
CELL = 0.04  # texture period [m]: the renderer's pattern, fixed to the object


@pytest.fixture(scope="module")
def box() -> trimesh.Trimesh:
    return trimesh.creation.box((0.6, 0.4, 0.8))  # a suitcase-sized box, object frame at its centre


@pytest.fixture(scope="module")
def references(box) -> list[op.ReferenceView]:
    return op.render_references(box, CAMERA, n=12, cell=CELL)


def _world_from_object() -> np.ndarray:
    t = np.eye(4)
    t[:3, :3] = Rotation.from_euler("z", 37.0, degrees=True).as_matrix()
    t[:3, 3] = [2.0, -1.0, 0.4]
    return t


def _view(box, az_deg: float, el_deg: float, r: float) -> tuple[np.ndarray, np.ndarray]:
    """Image and object_from_camera of a camera at azimuth/elevation [deg], distance r [m]."""
    a, e = np.radians(az_deg), np.radians(el_deg)
    object_from_camera = look_at(
        r * np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)]), np.zeros(3)
    )
    rgb, _ = render(box, CAMERA, object_from_camera, cell=CELL)
    return rgb, object_from_camera


# Novel views (between the 12 references' azimuths, other distances and elevations).
@pytest.mark.parametrize(
    ("az", "el", "r"),
    [(20.0, 25.0, 1.6), (100.0, 10.0, 2.0), (200.0, 35.0, 1.4), (290.0, 5.0, 2.4)],
)
def test_object_pose_of_a_novel_view_is_recovered(box, references, az, el, r) -> None:
    """Measured: 1.2-2.8 mm and 0.10-0.41 deg on these views."""
    rgb, object_from_camera = _view(box, az, el, r)
    world_from_object = _world_from_object()
    est = op.estimate_object_pose(rgb, CAMERA, world_from_object @ object_from_camera, references)
    assert np.linalg.norm(est.world_from_object[:3, 3] - world_from_object[:3, 3]) <= 0.01
    angle = Rotation.from_matrix(
        est.world_from_object[:3, :3].T @ world_from_object[:3, :3]
    ).magnitude()
    assert np.degrees(angle) <= 1.0
    np.testing.assert_allclose(est.object_from_camera, object_from_camera, atol=0.02)
    assert est.inliers >= op.MIN_INLIERS and est.rms_error_px <= op.MAX_ERROR_PX
    assert len(est.references) == op.CANDIDATE_REFERENCES
    with pytest.raises(InvalidInput, match="pool"):
        op.estimate_object_pose(rgb, CAMERA, object_from_camera, references, pool=0)


def test_same_image_same_pose(box, references) -> None:
    rgb, object_from_camera = _view(box, 100.0, 10.0, 2.0)
    a = op.estimate_object_pose(rgb, CAMERA, object_from_camera, references)
    b = op.estimate_object_pose(rgb, CAMERA, object_from_camera, references)
    np.testing.assert_array_equal(a.world_from_object, b.world_from_object)


def test_reference_from_image_lifts_the_same_points_as_a_rendered_reference(
    box, references
) -> None:
    ref = references[0]
    again = op.reference_from_image(box, ref.rgb, CAMERA, ref.object_from_camera)
    np.testing.assert_allclose(again.depth, ref.depth)


def test_an_image_without_the_object_is_not_found(references) -> None:
    blank = np.full((CAMERA.height, CAMERA.width, 3), 255, dtype=np.uint8)
    with pytest.raises(FailedPrecondition, match="no reliable pose: 0 inliers"):
        op.estimate_object_pose(blank, CAMERA, np.eye(4), references)


def test_bad_inputs_are_rejected(box, references) -> None:
    rgb, pose = _view(box, 100.0, 10.0, 2.0)
    with pytest.raises(InvalidInput, match=r"\(240, 320, 3\) uint8"):
        op.estimate_object_pose(rgb[:100], CAMERA, pose, references)
    with pytest.raises(InvalidInput, match="uint8"):
        op.estimate_object_pose(rgb.astype(np.float32), CAMERA, pose, references)
    with pytest.raises(InvalidInput, match="world_from_camera"):
        op.estimate_object_pose(rgb, CAMERA, np.ones((4, 4)), references)
    with pytest.raises(InvalidInput, match="at least one reference"):
        op.estimate_object_pose(rgb, CAMERA, pose, [])
    with pytest.raises(InvalidInput, match="reference depth"):
        op.ReferenceView(rgb, np.zeros((10, 10)), pose, CAMERA)


def test_locate_command_prints_the_pose_the_robot_command_takes(
    box, references, tmp_path, capsys
) -> None:
    """``sqgrasp locate`` with a references directory (photos + poses, depth ray-cast on the
    model) prints world_from_object within 1 cm / 1 deg; bad input exits 2 with the reason."""
    import json

    from sqgrasp.cli import main
    from sqgrasp.cli_args import pose_arg, pose_text
    from sqgrasp.model_builder.synthetic import encode_png

    model = tmp_path / "box.obj"
    box.export(model)
    refs = tmp_path / "refs"
    refs.mkdir()
    entries = []
    for i, ref in enumerate(references):
        (refs / f"r{i}.png").write_bytes(encode_png(ref.rgb))
        entries.append(
            {"image": f"r{i}.png", "object_from_camera": pose_text(ref.object_from_camera)}
        )
    (refs / "references.json").write_text(json.dumps(entries))
    rgb, object_from_camera = _view(box, 100.0, 10.0, 2.0)
    (tmp_path / "q.png").write_bytes(encode_png(rgb))
    world_from_object = _world_from_object()
    argv = [
        "locate",
        str(model),
        "--image",
        str(tmp_path / "q.png"),
        "--intrinsics",
        "276 276 160 120",
        "--world-from-camera",
        pose_text(world_from_object @ object_from_camera),
        "--references",
        str(refs),
    ]
    assert main([*argv, "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    got = pose_arg(out["world_from_object"])
    # pose_text keeps 4 decimals: 0.1 mm and ~0.01 deg
    assert np.linalg.norm(got[:3, 3] - world_from_object[:3, 3]) <= 0.01
    assert (
        np.degrees(Rotation.from_matrix(got[:3, :3].T @ world_from_object[:3, :3]).magnitude())
        <= 1.0
    )
    assert out["inliers"] >= op.MIN_INLIERS
    (refs / "references.json").write_text("[]")
    assert main(argv) == 2
    assert "non-empty list" in capsys.readouterr().err


def test_a_built_models_own_views_are_the_references(box, tmp_path, capsys) -> None:
    """Engine.model_views hands the images a model was built from, with their poses in the
    mesh's frame, to the pose estimation (`sqgrasp locate --object`). The radiance-field
    training is replaced by a builder that returns the box (its contract: the mesh and the
    poses, in info["world_from_camera"]); matching and PnP are real."""
    import json

    from sqgrasp.cli import main
    from sqgrasp.cli_args import pose_arg, pose_text
    from sqgrasp.engine import BuildOptions, Engine, ImageInput
    from sqgrasp.jobs import InProcessJobQueue
    from sqgrasp.model_builder.camera import orbit_poses
    from sqgrasp.model_builder.synthetic import encode_png
    from sqgrasp.settings import Settings
    from sqgrasp.store.local import LocalStore

    def builder(images, options, progress):
        return box, {"world_from_camera": [im.world_from_camera.tolist() for im in images]}

    settings = Settings(store=str(tmp_path / "store"))
    engine = Engine(
        LocalStore(settings.store), InProcessJobQueue(), settings, model_builder=builder
    )
    poses = orbit_poses(12, 1.0, target=np.zeros(3))
    images = [
        ImageInput(f"v{i}.png", encode_png(render(box, CAMERA, p, cell=CELL)[0]), p)
        for i, p in enumerate(poses)
    ]
    intrinsics = {
        "width": CAMERA.width,
        "height": CAMERA.height,
        "fx": CAMERA.fx,
        "fy": CAMERA.fy,
        "cx": CAMERA.cx,
        "cy": CAMERA.cy,
    }
    try:
        job = engine.build_model(images, BuildOptions(intrinsics=intrinsics))
        mesh_id = list(engine.watch_job(job.id, timeout=30))[-1].result.id
        views = engine.model_views(mesh_id)
        assert views.names == [im.name for im in images] and views.intrinsics == intrinsics
        np.testing.assert_allclose(views.object_from_camera[3], poses[3])
        refs = op.references_from_views(
            engine.load_mesh(mesh_id), views.names, views.data, views.object_from_camera, CAMERA
        )
        assert len(refs) == 12
        uploaded = engine.upload_mesh(box.export(file_type="ply"), "ply", 2.0).mesh_id
        with pytest.raises(FailedPrecondition, match="uploaded, not built"):
            engine.model_views(uploaded)
    finally:
        engine.close()
    rgb, object_from_camera = _view(box, 290.0, 5.0, 2.4)
    (tmp_path / "q.png").write_bytes(encode_png(rgb))
    world_from_object = _world_from_object()
    assert (
        main(
            [
                "locate",
                "--object",
                mesh_id,
                "--store",
                settings.store,
                "--image",
                str(tmp_path / "q.png"),
                "--intrinsics",
                "276 276 160 120",
                "--world-from-camera",
                pose_text(world_from_object @ object_from_camera),
                "--json",
            ]
        )
        == 0
    )
    got = pose_arg(json.loads(capsys.readouterr().out)["world_from_object"])
    assert np.linalg.norm(got[:3, 3] - world_from_object[:3, 3]) <= 0.01
    assert (
        main(
            [
                "locate",
                "model.obj",
                "--object",
                mesh_id,
                "--image",
                "q.png",
                "--intrinsics",
                "1 1 1 1",
                "--world-from-camera",
                "0 0 0 1 0 0 0",
            ]
        )
        == 2
    )
    assert "either MODEL" in capsys.readouterr().err


def test_matching_every_view_in_one_product_gives_each_views_pairs(box, references) -> None:
    views = [op.lift(r) for r in references]
    rgb, _ = render(box, CAMERA, look_at(np.array([1.2, 0.7, 0.8]), np.zeros(3)), cell=CELL)
    query = op.sift_features(rgb)
    got = op.match_views(query, op.StackedDescriptors.of(views))
    assert len(got) == len(views) and sum(len(p) for p in got) > 50
    for pairs, view in zip(got, views, strict=True):
        np.testing.assert_array_equal(pairs, op.match(query, view))


def _project(camera_from_object: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Pixels (n, 2) of the object points ``pts`` (n, 3) [m] in CAMERA."""
    c = pts @ camera_from_object[:3, :3].T + camera_from_object[:3, 3]
    return np.stack(
        [CAMERA.fx * c[:, 0] / c[:, 2] + CAMERA.cx, CAMERA.fy * c[:, 1] / c[:, 2] + CAMERA.cy], 1
    )


def _two_poses(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """camera_from_object 2 m in front, 34 object points (34, 3) [m] and their pixels
    (34, 2): the first 20 seen from that pose, the other 14 from the object turned 180 deg
    about its y axis."""
    cam = np.eye(4)
    cam[:3, 3] = [0.0, 0.0, 2.0]
    turned = cam.copy()
    turned[:3, :3] = Rotation.from_euler("y", 180.0, degrees=True).as_matrix()
    xyz = rng.uniform(-0.3, 0.3, (34, 3))
    return cam, xyz, np.concatenate([_project(cam, xyz[:20]), _project(turned, xyz[20:])])


def test_a_pose_that_other_matches_contradict_is_ambiguous() -> None:
    """20 matches agree on one pose; 14 others on the object turned 180 deg about its axis
    (a symmetric object's other face): ambiguous. With those 14 scattered instead: not."""
    rng = np.random.default_rng(5)
    cam, xyz, xy = _two_poses(rng)
    inliers = np.arange(34) < 20
    assert op._ambiguous(cam, inliers, xy, xyz, CAMERA, op.MAX_ERROR_PX) == 14
    scattered = xy.copy()
    scattered[20:] = _scattered(rng, 14)
    assert op._ambiguous(cam, inliers, scattered, xyz, CAMERA, op.MAX_ERROR_PX) is None


def test_a_match_from_a_reference_behind_the_object_is_not_seen_alike() -> None:
    """A point's reference camera 30 deg round from this one sees it alike; one behind the
    object, or 60 deg round, does not."""
    camera_from_object = np.linalg.inv(look_at(np.array([2.0, 0.0, 0.0]), np.zeros(3)))
    refs = [
        op.LiftedView(np.zeros((0, 3)), np.zeros((0, 128), np.float32), look_at(eye, np.zeros(3)))
        for eye in (
            2.0 * np.array([np.cos(np.radians(30)), np.sin(np.radians(30)), 0.0]),
            np.array([-2.0, 0.0, 0.0]),
            2.0 * np.array([np.cos(np.radians(60)), np.sin(np.radians(60)), 0.0]),
        )
    ]
    points = np.zeros((3, 3))
    seen = op._seen_alike(camera_from_object, points, np.array([0, 1, 2]), refs)
    np.testing.assert_array_equal(seen, [True, False, False])


def test_few_inliers_from_the_best_references_are_checked_for_another_pose() -> None:
    """solve_pnp with 20 of 34 matches on one pose (under AMBIGUITY_BELOW inliers) and 14 on
    the object turned 180 deg, each set from a reference on its own pose's side: refused as
    ambiguous, even in the first pool. The 14 from the first reference instead (not seen
    alike from the turned pose), or scattered: the pose, with its 20 inliers (or 21)."""
    assert 20 < op.AMBIGUITY_BELOW
    rng = np.random.default_rng(6)
    cam, xyz, xy = _two_poses(rng)
    turned = cam.copy()
    turned[:3, :3] = Rotation.from_euler("y", 180.0, degrees=True).as_matrix()
    descriptors = rng.normal(size=(34, 128)).astype(np.float32)
    descriptors /= np.linalg.norm(descriptors, axis=1, keepdims=True)
    query = op.Features(xy, descriptors)
    each_side = [
        op.LiftedView(xyz[:20], descriptors[:20], np.linalg.inv(cam)),
        op.LiftedView(xyz[20:], descriptors[20:], np.linalg.inv(turned)),
    ]
    with pytest.raises(FailedPrecondition, match="14 of the other matches agree on another pose"):
        op.solve_pnp(query, each_side, CAMERA)
    one_side = [op.LiftedView(xyz, descriptors, np.linalg.inv(cam))]
    for views, q in (
        (one_side, query),
        (each_side, op.Features(np.concatenate([xy[:20], _scattered(rng, 14)]), descriptors)),
    ):
        sol = op.solve_pnp(q, views, CAMERA)
        assert sol.inliers >= 20  # (a turned point may fall within MAX_ERROR_PX of it)
        np.testing.assert_allclose(sol.camera_from_object, cam, atol=2e-3)


def _scattered(rng: np.random.Generator, n: int) -> np.ndarray:
    """(n, 2) pixels uniform over CAMERA's image."""
    return rng.uniform([0, 0], [CAMERA.width, CAMERA.height], (n, 2))


def test_a_dimmed_face_keeps_its_keypoints() -> None:
    """The log grey level (LOG_EPS): the box lit at a fifth of the brightness (a face turned
    from the light) keeps most of its SIFT keypoints, at the same places (the linear grey
    level kept 23 of 287)."""
    levels = op._grey(np.array([[[0, 0, 0], [255, 255, 255], [64, 64, 64]]], np.uint8))
    np.testing.assert_allclose(levels[0, :2], [0.0, 1.0], atol=1e-6)
    assert levels[0, 2] > 64 / 255  # the log lifts the dark levels
    box = trimesh.creation.box((0.6, 0.4, 0.8))
    pose = look_at(np.array([1.2, 0.7, 0.8]), np.zeros(3))
    bright = op.sift_features(render(box, CAMERA, pose, cell=CELL)[0])
    dim = op.sift_features(render(box, CAMERA, pose, cell=CELL, gain=0.2)[0])
    assert len(bright.xy) > 100
    d = np.linalg.norm(bright.xy[:, None] - dim.xy[None], axis=2)
    kept = np.count_nonzero(d.min(axis=1) < 1.0)
    assert kept >= 0.6 * len(bright.xy), (kept, len(bright.xy))


def test_a_pose_from_bunched_inliers_is_uncertain_and_refused() -> None:
    """pose_std: 30 inliers spread over a box 0.6 m across at 2 m fix the rotation to a
    fraction of a degree; the same 30 within 2 cm of one spot do not, and
    check_rotation_certain refuses that pose with its figures."""
    rng = np.random.default_rng(7)
    cam = np.eye(4)
    cam[:3, 3] = [0.0, 0.0, 2.0]
    for size, certain in ((0.6, True), (0.02, False)):
        xyz = rng.uniform(-size / 2, size / 2, (30, 3))
        xy = _project(cam, xyz) + rng.normal(0.0, 0.5, (30, 2))
        rot_std, t_std = op.pose_std(cam, xyz, CAMERA, 0.5)
        sol = op.PnPSolution(cam, (0,), 30, 30, 0.5, xy, xyz)
        if certain:
            assert rot_std < 0.5 and t_std < 0.02
            op.check_rotation_certain(sol, CAMERA)
        else:
            assert rot_std > op.MAX_ROTATION_STD_DEG
            with pytest.raises(FailedPrecondition, match="30 inliers leave the rotation uncertain"):
                op.check_rotation_certain(sol, CAMERA)


def test_the_opponent_channels_do_not_see_a_shading_factor() -> None:
    """_opponent: a grey pixel is 0.5 in both channels; a colour and the same colour at half
    the light (a face turned from it) give the same levels within 0.01 (LOG_EPS bends the
    darkest levels)."""
    pixels = np.array([[[128, 128, 128], [240, 160, 80], [120, 80, 40], [40, 90, 160]]], np.uint8)
    o1, o2 = op._opponent(pixels)
    np.testing.assert_allclose([o1[0, 0], o2[0, 0]], [0.5, 0.5], atol=1e-6)
    np.testing.assert_allclose([o1[0, 1], o2[0, 1]], [o1[0, 2], o2[0, 2]], atol=0.01)
    assert o1[0, 1] > 0.55 and o2[0, 3] < 0.45  # red over green; blue over red and green


def test_keypoints_match_only_within_their_channel() -> None:
    """The same descriptors found in the grey and in a colour channel: each query keypoint
    matches the reference keypoint of its own channel, never the other one."""
    rng = np.random.default_rng(8)
    d = rng.normal(size=(10, 128)).astype(np.float32)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    twice = np.concatenate([d, d])
    channel = np.repeat(np.array([op.GREY, op.OPPONENT[0]], np.int8), 10)
    query = op.Features(rng.uniform(0, 100, (20, 2)), twice, channel)
    # The reference lists them in the other order: colour first, then grey.
    ref = op.LiftedView(np.zeros((20, 3)), twice, np.eye(4), channel[::-1].copy())
    expected = np.stack([np.arange(20), (np.arange(20) + 10) % 20], axis=1)
    np.testing.assert_array_equal(op.match(query, ref), expected)
    np.testing.assert_array_equal(
        op.match_views(query, op.StackedDescriptors.of([ref]))[0], expected
    )
    grey_only = op.Features(query.xy[:10], d)
    np.testing.assert_array_equal(op.match(grey_only, ref), expected[:10])
    with pytest.raises(InvalidInput, match="channel"):
        op.Features(query.xy, twice, channel[:5])


def test_matching_channels_apart_gives_the_pairs_of_matching_them_together(box, references) -> None:
    """locate's colour step reuses the grey matches: match_views of the grey keypoints, then
    of the colour ones (shifted past the grey), are the pairs of the joined keypoints."""
    views = [op.lift(r) for r in references]
    stacked = op.StackedDescriptors.of(views)
    rgb, _ = render(box, CAMERA, look_at(np.array([1.2, 0.7, 0.8]), np.zeros(3)), cell=CELL)
    grey, colour = op.sift_features(rgb), op.colour_features(rgb)
    together = op.match_views(grey.join(colour), stacked)
    shift = np.array([len(grey.xy), 0])
    apart = zip(op.match_views(grey, stacked), op.match_views(colour, stacked), strict=True)
    assert sum(len(p) for p in together) > sum(len(p) for p in op.match_views(grey, stacked))
    for pairs, (g, c) in zip(together, apart, strict=True):
        np.testing.assert_array_equal(pairs, np.concatenate([g, c + shift]))

"""Every RPC of the three services over a real channel to an in-process server on port 0."""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import Any

import grpc
import numpy as np
import pytest
from grpc_health.v1 import health_pb2, health_pb2_grpc
from grpc_reflection.v1alpha import reflection_pb2, reflection_pb2_grpc

from sqgrasp.api import convert
from sqgrasp.api.grpc_server import begin_shutdown, create_server, stop_server
from sqgrasp.core.transforms import matrix_from_pq
from superq.v1 import (
    common_pb2,
    decomposer_pb2,
    decomposer_pb2_grpc,
    grasp_planner_pb2,
    grasp_planner_pb2_grpc,
    model_builder_pb2,
    model_builder_pb2_grpc,
)

SERVICE_NAMES = {"superq.v1.Decomposer", "superq.v1.GraspPlanner", "superq.v1.ModelBuilder"}


def _pose(p: tuple[float, float, float], q: tuple[float, float, float, float]) -> common_pb2.Pose:
    return convert.fill_pose(common_pb2.Pose(), matrix_from_pq(p, q))


def _status(excinfo: pytest.ExceptionInfo[grpc.RpcError]) -> tuple[grpc.StatusCode, str]:
    return excinfo.value.code(), excinfo.value.details()


def _refused(method: Any, request: Any) -> tuple[grpc.StatusCode, str]:
    """The status code and details of the RpcError that ``method(request)`` must raise."""
    with pytest.raises(grpc.RpcError) as e:
        method(request)
    return _status(e)


@pytest.fixture(scope="module")
def decomposer(channel: grpc.Channel) -> decomposer_pb2_grpc.DecomposerStub:
    return decomposer_pb2_grpc.DecomposerStub(channel)


@pytest.fixture(scope="module")
def planner(channel: grpc.Channel) -> grasp_planner_pb2_grpc.GraspPlannerStub:
    return grasp_planner_pb2_grpc.GraspPlannerStub(channel)


@pytest.fixture(scope="module")
def builder(channel: grpc.Channel) -> model_builder_pb2_grpc.ModelBuilderStub:
    return model_builder_pb2_grpc.ModelBuilderStub(channel)


# --- health and reflection ------------------------------------------------------------------
def test_health_serving_for_the_server_and_each_service(channel: grpc.Channel) -> None:
    stub = health_pb2_grpc.HealthStub(channel)
    for name in ("", *SERVICE_NAMES):
        assert (
            stub.Check(health_pb2.HealthCheckRequest(service=name)).status
            == health_pb2.HealthCheckResponse.SERVING
        )
    with pytest.raises(grpc.RpcError) as e:
        stub.Check(health_pb2.HealthCheckRequest(service="superq.v1.Nope"))
    assert e.value.code() == grpc.StatusCode.NOT_FOUND


def test_health_follows_real_readiness_and_shutdown() -> None:
    class Engine:  # only readiness is asked of it here
        up = False

        def ready(self) -> bool:
            return self.up

    engine = Engine()
    server, port = create_server(engine, "127.0.0.1:0", services=("grasp",))
    try:
        with grpc.insecure_channel(f"127.0.0.1:{port}") as ch:
            stub = health_pb2_grpc.HealthStub(ch)
            req = health_pb2.HealthCheckRequest(service="superq.v1.GraspPlanner")
            assert stub.Check(req).status == health_pb2.HealthCheckResponse.NOT_SERVING
            engine.up = True
            server_health_ttl_passes()
            assert stub.Check(req).status == health_pb2.HealthCheckResponse.SERVING
            begin_shutdown(server)
            assert stub.Check(req).status == health_pb2.HealthCheckResponse.NOT_SERVING
            # only the chosen service is registered
            with pytest.raises(grpc.RpcError) as e:
                decomposer_pb2_grpc.DecomposerStub(ch).GetMesh(
                    decomposer_pb2.GetMeshRequest(mesh_id="x")
                )
            assert e.value.code() == grpc.StatusCode.UNIMPLEMENTED
    finally:
        stop_server(server, grace=0.1)


def server_health_ttl_passes() -> None:
    import time

    from sqgrasp.api.grpc_server import READINESS_TTL_S

    time.sleep(READINESS_TTL_S + 0.05)


def test_reflection_lists_the_services(channel: grpc.Channel) -> None:
    stub = reflection_pb2_grpc.ServerReflectionStub(channel)
    answers = list(
        stub.ServerReflectionInfo(iter([reflection_pb2.ServerReflectionRequest(list_services="")]))
    )
    names = {s.name for s in answers[0].list_services_response.service}
    assert (
        SERVICE_NAMES | {"grpc.health.v1.Health", "grpc.reflection.v1alpha.ServerReflection"}
        <= names
    )
    # and serves the descriptors of our protos
    req = reflection_pb2.ServerReflectionRequest(file_containing_symbol="superq.v1.GraspPlanner")
    fd = list(stub.ServerReflectionInfo(iter([req])))[0].file_descriptor_response
    assert fd.file_descriptor_proto


# --- Decomposer --------------------------------------------------------------------------------
def test_upload_and_get_mesh(decomposer: Any, chair_ply: bytes) -> None:
    up = decomposer.UploadMesh(
        decomposer_pb2.UploadMeshRequest(data=chair_ply, format="ply", scale=1.0)
    )
    assert up.mesh_id.startswith("mesh:sha256:") and up.artifact.id == up.mesh_id
    assert up.stats.faces == 72 and up.stats.vertices == 48 and up.stats.components == 6
    assert up.stats.bounds_max.z == pytest.approx(0.9, abs=1e-6) and up.stats.watertight
    again = decomposer.UploadMesh(
        decomposer_pb2.UploadMeshRequest(data=chair_ply, format="ply")
    )  # scale 0 = 1
    assert again.mesh_id == up.mesh_id
    assert decomposer.GetMesh(decomposer_pb2.GetMeshRequest(mesh_id=up.mesh_id)) == up
    # millimetres: same shape, another mesh
    mm = decomposer.UploadMesh(
        decomposer_pb2.UploadMeshRequest(data=chair_ply, format="ply", scale=0.5)
    )
    assert mm.mesh_id != up.mesh_id and mm.stats.bounds_max.z == pytest.approx(0.45, abs=1e-6)


def test_upload_takes_the_objects_frame(decomposer: Any, chair_ply: bytes) -> None:
    """The box chair is z-up: named as y-up, its 0.9 m height turns to -y (z becomes -y), and
    object_from_mesh then lifts it 1 m; a quaternion with a component beyond 1 there is
    INVALID_ARGUMENT."""
    up = decomposer.UploadMesh(
        decomposer_pb2.UploadMeshRequest(
            data=chair_ply,
            format="ply",
            up_axis="y",
            object_from_mesh=common_pb2.Pose(
                position=common_pb2.Vector3(z=1.0), orientation=common_pb2.Quaternion(w=1.0)
            ),
        )
    )
    assert up.stats.bounds_min.y == pytest.approx(-0.9, abs=1e-6) and up.stats.faces == 72
    assert up.stats.bounds_min.z >= 1.0 - 0.5  # lifted by 1 m (the chair is < 0.5 m deep)
    for kwargs, fragment in (
        ({"up_axis": "up"}, "up_axis must be one of"),
        ({"object_from_mesh": common_pb2.Pose(orientation=common_pb2.Quaternion(z=0.5, w=2.0))},
         "object_from_mesh"),
    ):  # fmt: skip
        with pytest.raises(grpc.RpcError) as err:
            decomposer.UploadMesh(
                decomposer_pb2.UploadMeshRequest(data=chair_ply, format="ply", **kwargs)
            )
        assert err.value.code() == grpc.StatusCode.INVALID_ARGUMENT
        assert fragment in err.value.details()


@pytest.mark.parametrize(
    ("request_kwargs", "code", "fragment"),
    [
        ({"data": b"", "format": "ply"}, grpc.StatusCode.INVALID_ARGUMENT, "data: required"),
        ({"data": b"solid x", "format": ""}, grpc.StatusCode.INVALID_ARGUMENT, "format: required"),
        ({"data": b"not a mesh at all", "format": "obj"}, grpc.StatusCode.INVALID_ARGUMENT, ""),
        ({"data": b"ply", "format": "docx"}, grpc.StatusCode.INVALID_ARGUMENT, "docx"),
    ],
)
def test_upload_errors(
    decomposer: Any,
    stored: Any,
    request_kwargs: dict[str, Any],
    code: grpc.StatusCode,
    fragment: str,
) -> None:
    before = stored()
    with pytest.raises(grpc.RpcError) as e:
        decomposer.UploadMesh(decomposer_pb2.UploadMeshRequest(**request_kwargs))
    got_code, details = _status(e)
    assert got_code == code and fragment in details
    assert stored() == before


def test_get_mesh_errors(decomposer: Any) -> None:
    unknown = decomposer_pb2.GetMeshRequest(mesh_id="mesh:sha256:" + "0" * 64)
    assert _refused(decomposer.GetMesh, unknown)[0] == grpc.StatusCode.NOT_FOUND
    assert _refused(decomposer.GetMesh, decomposer_pb2.GetMeshRequest()) == (
        grpc.StatusCode.INVALID_ARGUMENT,
        "mesh_id: required",
    )


def test_decompose_inline_then_get(resolution: int, decomposer: Any, object_id: str) -> None:
    params = decomposer_pb2.DecomposeParameters(resolution=resolution)
    out = decomposer.Decompose(
        decomposer_pb2.DecomposeRequest(mesh_id=object_id, parameters=params)
    )
    assert out.WhichOneof("result") == "superquadrics"
    sqs = out.superquadrics
    assert sqs.mesh_id == object_id and 1 <= len(sqs.superquadrics) <= 30 and 0.0 < sqs.iou <= 1.0
    assert sqs.HasField("coverage") and 0.9 < sqs.coverage.surface <= 1.0
    for sq in sqs.superquadrics:
        q = sq.pose.orientation
        assert math.isclose(q.w**2 + q.x**2 + q.y**2 + q.z**2, 1.0, abs_tol=1e-9)
        assert (
            0 < sq.epsilon1 <= 2
            and 0 < sq.epsilon2 <= 2
            and min(sq.scale.x, sq.scale.y, sq.scale.z) > 0
        )
    got = decomposer.GetSuperquadrics(
        decomposer_pb2.GetSuperquadricsRequest(mesh_id=object_id, parameters=params)
    )
    assert got == sqs
    with pytest.raises(grpc.RpcError) as e:  # another resolution was never computed
        decomposer.GetSuperquadrics(
            decomposer_pb2.GetSuperquadricsRequest(
                mesh_id=object_id,
                parameters=decomposer_pb2.DecomposeParameters(resolution=resolution + 7),
            )
        )
    assert e.value.code() == grpc.StatusCode.NOT_FOUND
    with pytest.raises(grpc.RpcError) as e:
        decomposer.Decompose(
            decomposer_pb2.DecomposeRequest(
                mesh_id=object_id, parameters=decomposer_pb2.DecomposeParameters(resolution=4)
            )
        )
    assert e.value.code() == grpc.StatusCode.INVALID_ARGUMENT and "resolution" in e.value.details()


def test_decompose_as_job_get_job_and_watch(
    resolution: int, decomposer: Any, builder: Any, planner: Any, object_id: str
) -> None:
    params = decomposer_pb2.DecomposeParameters(resolution=resolution + 1, as_job=True)
    out = decomposer.Decompose(
        decomposer_pb2.DecomposeRequest(mesh_id=object_id, parameters=params)
    )
    assert out.WhichOneof("result") == "job"
    job = out.job
    assert job.kind == "decompose" and job.id
    # The same work submitted twice shares one job.
    assert decomposer.Decompose(
        decomposer_pb2.DecomposeRequest(mesh_id=object_id, parameters=params)
    ).job.id in (job.id, "")
    states = [
        j.state for j in builder.WatchJob(common_pb2.GetJobRequest(job_id=job.id), timeout=120)
    ]
    assert states[-1] == common_pb2.Job.SUCCEEDED, states
    done = decomposer.GetJob(common_pb2.GetJobRequest(job_id=job.id))
    assert done.state == common_pb2.Job.SUCCEEDED and done.progress == 1.0
    assert done.result.kind == "superquadrics" and done.result.id.startswith("superquadrics:")
    assert planner.GetJob(common_pb2.GetJobRequest(job_id=job.id)) == done
    # now it is stored: the same request answers inline
    again = decomposer.Decompose(
        decomposer_pb2.DecomposeRequest(mesh_id=object_id, parameters=params)
    )
    assert (
        again.WhichOneof("result") == "superquadrics"
        and again.superquadrics.artifact.id == done.result.id
    )


def test_get_job_errors(decomposer: Any, builder: Any) -> None:
    with pytest.raises(grpc.RpcError) as e:
        decomposer.GetJob(common_pb2.GetJobRequest(job_id="decompose-" + "0" * 32))
    assert e.value.code() == grpc.StatusCode.NOT_FOUND
    with pytest.raises(grpc.RpcError) as e:
        list(builder.WatchJob(common_pb2.GetJobRequest(job_id="")))
    assert _status(e) == (grpc.StatusCode.INVALID_ARGUMENT, "job_id: required")


# --- GraspPlanner --------------------------------------------------------------------------
def test_plan_grasps_summary_and_candidates(planner: Any, object_id: str) -> None:
    out = planner.PlanGrasps(
        grasp_planner_pb2.PlanGraspsRequest(object_id=object_id, include_candidates=True)
    )
    s = out.summary
    assert s.object_id == object_id and s.grasp_set_id.startswith("grasps:sha256:")
    assert 0 < s.valid <= s.candidates and s.superquadrics >= 1
    assert s.valid + sum(s.rejected.values()) == s.candidates
    assert len(out.candidates) == s.candidates
    assert sum(g.valid for g in out.candidates) == s.valid
    assert all(g.reason for g in out.candidates if not g.valid)
    # without the candidate list, and with the default gripper named explicitly: same set
    named = planner.PlanGrasps(
        grasp_planner_pb2.PlanGraspsRequest(
            object_id=object_id, gripper=common_pb2.GripperSpec(preset="spot")
        )
    )
    assert named.summary == s and not named.candidates


def test_plan_grasps_errors(planner: Any, object_id: str) -> None:
    hand = common_pb2.GripperSpec(preset="hand")
    code, details = _refused(
        planner.PlanGrasps, grasp_planner_pb2.PlanGraspsRequest(object_id=object_id, gripper=hand)
    )
    assert code == grpc.StatusCode.INVALID_ARGUMENT and "hand" in details
    unknown = grasp_planner_pb2.PlanGraspsRequest(object_id="mesh:sha256:" + "1" * 64)
    assert _refused(planner.PlanGrasps, unknown)[0] == grpc.StatusCode.NOT_FOUND
    assert _refused(planner.PlanGrasps, grasp_planner_pb2.PlanGraspsRequest()) == (
        grpc.StatusCode.INVALID_ARGUMENT,
        "object_id: required",
    )


def _nearest(
    object_id: str, p: tuple[float, float, float], q: tuple[float, float, float, float], **kw: Any
) -> grasp_planner_pb2.NearestGraspsRequest:
    return grasp_planner_pb2.NearestGraspsRequest(
        object_id=object_id, gripper_pose=_pose(p, q), **kw
    )


def _matrix(g: common_pb2.Grasp) -> np.ndarray:
    return convert.matrix_from_pose(g.pose, name="pose")


def test_nearest_grasps_object_frame(planner: Any, object_id: str) -> None:
    out = planner.NearestGrasps(
        _nearest(object_id, (0.8, 0.0, 0.4), (0.0, 0.0, 0.0, 1.0), k=5, seq=42)
    )
    assert out.seq == 42 and out.object_id == object_id and 1 <= len(out.grasps) <= 5
    assert out.server_seconds > 0 and list(out.superquadrics_tried)
    scores = [g.score for g in out.grasps]
    assert scores == sorted(scores)  # nearest first
    for g in out.grasps:
        assert g.valid and g.superquadric_index in out.superquadrics_tried
        t = _matrix(g)
        # translation_distance is the distance from the gripper to the grasp origin
        assert g.translation_distance == pytest.approx(
            np.linalg.norm(t[:3, 3] - [0.8, 0.0, 0.4]), abs=1e-9
        )
        assert 0.0 <= g.rotation_distance <= math.pi + 1e-9  # geodesic angle, roll-twin minimum
    assert (
        len(planner.NearestGrasps(_nearest(object_id, (0.8, 0.0, 0.4), (1, 0, 0, 0), k=1)).grasps)
        == 1
    )
    assert (
        len(planner.NearestGrasps(_nearest(object_id, (0.8, 0.0, 0.4), (1, 0, 0, 0))).grasps) <= 5
    )  # k 0 = 5


def test_nearest_grasps_world_frame(planner: Any, object_id: str) -> None:
    """world_from_object set: the gripper pose is world_from_gripper and the grasps come back
    as world_from_grasp -- the object-frame answer moved by world_from_object."""
    h = math.sqrt(0.5)
    world_from_object = matrix_from_pq((2.0, -1.0, 0.3), (h, 0.0, 0.0, h))
    object_from_gripper = matrix_from_pq((0.8, 0.0, 0.4), (0.0, 0.0, 0.0, 1.0))
    world_from_gripper = world_from_object @ object_from_gripper
    req = grasp_planner_pb2.NearestGraspsRequest(object_id=object_id, k=5)
    convert.fill_pose(req.gripper_pose, world_from_gripper)
    convert.fill_pose(req.world_from_object, world_from_object)
    in_world = planner.NearestGrasps(req)
    in_object = planner.NearestGrasps(
        _nearest(object_id, (0.8, 0.0, 0.4), (0.0, 0.0, 0.0, 1.0), k=5)
    )
    assert len(in_world.grasps) == len(in_object.grasps) >= 1
    for gw, go in zip(in_world.grasps, in_object.grasps, strict=True):
        np.testing.assert_allclose(_matrix(gw), world_from_object @ _matrix(go), atol=1e-9)
        assert gw.superquadric_index == go.superquadric_index
        assert gw.translation_distance == pytest.approx(go.translation_distance, abs=1e-9)


def test_nearest_grasps_report_the_ranking_they_used(planner: Any, object_id: str) -> None:
    """The response says the weight and ranking its scores used; each grasp's score is its
    translation plus that weight times its geodesic angle (pose) or wrist turn (arm)."""
    req = _nearest(object_id, (0.8, 0.0, 0.4), (0.0, 0.0, 0.0, 1.0), k=5)
    out = planner.NearestGrasps(req)
    assert out.rotation_weight == pytest.approx(0.1)
    assert out.ranking == grasp_planner_pb2.RANKING_POSE_DISTANCE
    for g in out.grasps:
        assert g.score == pytest.approx(g.translation_distance + 0.1 * g.rotation_distance)
        assert g.rotation_distance <= g.wrist_rotation + 1e-9
    req.ranking, req.rotation_weight = grasp_planner_pb2.RANKING_ARM_MOTION, 0.5
    arm = planner.NearestGrasps(req)
    assert arm.ranking == grasp_planner_pb2.RANKING_ARM_MOTION and arm.rotation_weight == 0.5
    assert [g.score for g in arm.grasps] == sorted(g.score for g in arm.grasps)
    for g in arm.grasps:
        assert g.score == pytest.approx(g.translation_distance + 0.5 * g.wrist_rotation)


@pytest.mark.parametrize(
    ("mutate", "fragment"),
    [
        (lambda r: setattr(r, "ranking", 7), "ranking must be one of"),
        (lambda r: r.ClearField("gripper_pose"), "gripper_pose: required"),
        (lambda r: setattr(r.gripper_pose.orientation, "w", 0.0), "gripper_pose.orientation"),
        (lambda r: setattr(r.gripper_pose.position, "x", math.inf), "gripper_pose.position.x"),
        (lambda r: r.world_from_object.position.SetInParent(), "world_from_object.orientation"),
        (lambda r: setattr(r, "k", 1000), "k must be"),
        (lambda r: setattr(r, "rotation_weight", -1.0), "rotation_weight"),
        (lambda r: setattr(r.gripper, "preset", "claw"), "claw"),
        (lambda r: setattr(r, "object_id", ""), "object_id: required"),
        (lambda r: setattr(r, "object_id", "superquadrics:sha256:" + "2" * 64), "not a mesh id"),
    ],
)
def test_nearest_grasps_invalid_argument(
    planner: Any, object_id: str, mutate: Any, fragment: str
) -> None:
    req = _nearest(object_id, (0.8, 0.0, 0.4), (1.0, 0.0, 0.0, 0.0))
    mutate(req)
    with pytest.raises(grpc.RpcError) as e:
        planner.NearestGrasps(req)
    assert e.value.code() == grpc.StatusCode.INVALID_ARGUMENT
    assert fragment in e.value.details()


def test_nearest_grasps_unknown_object(planner: Any) -> None:
    with pytest.raises(grpc.RpcError) as e:
        planner.NearestGrasps(_nearest("mesh:sha256:" + "3" * 64, (0.8, 0, 0.4), (1, 0, 0, 0)))
    assert e.value.code() == grpc.StatusCode.NOT_FOUND


def _stream_requests(object_id: str, n: int) -> Iterator[grasp_planner_pb2.NearestGraspsRequest]:
    rng = np.random.default_rng(3)
    for i in range(n):
        p = rng.uniform([-1.0, -1.0, 0.0], [1.0, 1.0, 1.2])
        q = rng.normal(size=4)
        yield _nearest(
            object_id, tuple(p), tuple(q / np.linalg.norm(q)), k=1 + i % 5, seq=1_000_000 + i
        )


def test_stream_answers_1000_requests_in_order(planner: Any, object_id: str) -> None:
    reqs = list(_stream_requests(object_id, 1000))
    answers = list(planner.StreamNearestGrasps(iter(reqs), timeout=120))
    assert [a.seq for a in answers] == [r.seq for r in reqs]
    for r, a in zip(reqs, answers, strict=True):
        assert 1 <= len(a.grasps) <= r.k
        for g in a.grasps:
            q = g.pose.orientation
            assert math.isclose(q.w**2 + q.x**2 + q.y**2 + q.z**2, 1.0, abs_tol=1e-9)
    # The stream answers exactly what the unary call answers.
    for i in (0, 499, 999):
        unary = planner.NearestGrasps(reqs[i])
        assert [g.pose for g in unary.grasps] == [g.pose for g in answers[i].grasps]


def test_stream_bad_request_ends_the_stream_naming_its_seq(planner: Any, object_id: str) -> None:
    reqs = list(_stream_requests(object_id, 5))
    reqs[3].gripper_pose.orientation.Clear()
    got = []
    with pytest.raises(grpc.RpcError) as e:
        for a in planner.StreamNearestGrasps(iter(reqs), timeout=30):
            got.append(a.seq)
    assert got == [r.seq for r in reqs[:3]]
    assert e.value.code() == grpc.StatusCode.INVALID_ARGUMENT
    assert e.value.details().startswith(f"seq {reqs[3].seq}: gripper_pose.orientation")


def test_stream_unknown_object_is_not_found(planner: Any) -> None:
    with pytest.raises(grpc.RpcError) as e:
        list(
            planner.StreamNearestGrasps(
                iter([_nearest("mesh:sha256:" + "4" * 64, (0, 0, 0), (1, 0, 0, 0))])
            )
        )
    assert e.value.code() == grpc.StatusCode.NOT_FOUND


# --- ModelBuilder --------------------------------------------------------------------------
def _build_chunks(views: Any, name: str = "box") -> Iterator[model_builder_pb2.BuildModelChunk]:
    """The options, then each view in two chunks (the pose rides on the first)."""
    opts = model_builder_pb2.BuildOptions(
        name=name,
        metres_per_unit=1.0,
        seed=1,
        iterations=views.iterations,
        field_resolution=views.field_resolution,
    )
    opts.intrinsics.CopyFrom(model_builder_pb2.CameraIntrinsics(**views.intrinsics))
    yield model_builder_pb2.BuildModelChunk(options=opts)
    for i, (data, pose) in enumerate(zip(views.pngs, views.world_from_camera, strict=True)):
        half = len(data) // 2
        img = model_builder_pb2.ImageChunk(
            image_name=f"view{i}.png", data=data[:half], has_pose=True
        )
        convert.fill_pose(img.world_from_camera, pose)
        yield model_builder_pb2.BuildModelChunk(image=img)
        yield model_builder_pb2.BuildModelChunk(
            image=model_builder_pb2.ImageChunk(image_name=f"view{i}.png", data=data[half:])
        )


def test_build_model_streams_chunks_into_a_job_that_makes_a_mesh(
    builder: Any, decomposer: Any, model_views: Any
) -> None:
    job = builder.BuildModel(_build_chunks(model_views))
    assert job.kind == "build_model" and job.id
    assert job.state in (common_pb2.Job.QUEUED, common_pb2.Job.RUNNING, common_pb2.Job.SUCCEEDED)
    assert builder.GetJob(common_pb2.GetJobRequest(job_id=job.id)).id == job.id
    # The same images and options are the same work: one job.
    assert builder.BuildModel(_build_chunks(model_views)).id == job.id
    seen = list(builder.WatchJob(common_pb2.GetJobRequest(job_id=job.id), timeout=120))
    assert seen[-1].state == common_pb2.Job.SUCCEEDED, seen[-1]
    progress = [j.progress for j in seen]
    assert progress == sorted(progress) and progress[-1] == 1.0
    assert seen[-1].result.kind == "mesh" and seen[-1].result.id.startswith("mesh:sha256:")
    # The model is an uploaded mesh like any other: about the box's size, in metres.
    mesh = decomposer.GetMesh(decomposer_pb2.GetMeshRequest(mesh_id=seen[-1].result.id))
    size = np.array(
        [
            mesh.stats.bounds_max.x - mesh.stats.bounds_min.x,
            mesh.stats.bounds_max.y - mesh.stats.bounds_min.y,
            mesh.stats.bounds_max.z - mesh.stats.bounds_min.z,
        ]
    )
    assert mesh.stats.faces > 0 and np.all(size > 0.1) and np.all(size < 0.8), size


def test_build_model_rejects_bad_images_before_queueing(builder: Any, model_views: Any) -> None:
    parts = list(_build_chunks(model_views, name="bad"))
    parts[0].options.intrinsics.width = 64  # the PNGs are 32 x 32
    with pytest.raises(grpc.RpcError) as e:
        builder.BuildModel(iter(parts))
    assert (
        e.value.code() == grpc.StatusCode.INVALID_ARGUMENT
        and "intrinsics say 64x32" in e.value.details()
    )
    parts = list(_build_chunks(model_views, name="bad"))
    parts[0].options.ClearField("intrinsics")
    with pytest.raises(grpc.RpcError) as e:
        builder.BuildModel(iter(parts))
    assert (
        e.value.code() == grpc.StatusCode.INVALID_ARGUMENT
        and "intrinsics: required" in e.value.details()
    )


@pytest.mark.parametrize(
    ("parts", "fragment"),
    [
        ([], "options"),
        (
            [
                model_builder_pb2.BuildModelChunk(
                    image=model_builder_pb2.ImageChunk(image_name="a", data=b"x")
                )
            ],
            "options",
        ),
        (
            [
                model_builder_pb2.BuildModelChunk(options=model_builder_pb2.BuildOptions()),
                model_builder_pb2.BuildModelChunk(image=model_builder_pb2.ImageChunk(data=b"x")),
            ],
            "image_name: required",
        ),
        (
            [
                model_builder_pb2.BuildModelChunk(options=model_builder_pb2.BuildOptions()),
                model_builder_pb2.BuildModelChunk(),
            ],
            "empty",
        ),
    ],
)
def test_build_model_invalid_streams(builder: Any, parts: list[Any], fragment: str) -> None:
    with pytest.raises(grpc.RpcError) as e:
        builder.BuildModel(iter(parts))
    assert e.value.code() == grpc.StatusCode.INVALID_ARGUMENT and fragment in e.value.details()

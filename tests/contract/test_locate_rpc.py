"""Locate over the wire: the gRPC RPC and the REST route on the real servers and Engine, with
frames rendered from the box chair at known poses (the references are the ones the service
renders for an uploaded mesh, made on the first call and stored)."""

from __future__ import annotations

import base64
import io
from typing import Any

import grpc
import numpy as np
import pytest
from google.protobuf import json_format
from PIL import Image
from scipy.spatial.transform import Rotation

from sqgrasp.core.mesh_io import load_mesh_bytes
from sqgrasp.model_builder.camera import SPOT_HAND_CAMERA, look_at
from sqgrasp.model_builder.render import render
from sqgrasp.perception.inputs import encode_depth_png
from sqgrasp.perception.references import texture_cell
from sqgrasp.wire_pose import fill_pose, matrix_from_pose
from superq.v1 import grasp_planner_pb2, grasp_planner_pb2_grpc

SUN = np.array([-0.5, 0.4, 0.77])
LIGHT = {"light": SUN / np.linalg.norm(SUN), "ambient": 0.25, "gain": 0.9}


def _png(a: np.ndarray) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(a).save(buf, format="PNG")
    return buf.getvalue()


def _world_from_object() -> np.ndarray:
    t = np.eye(4)
    t[:3, :3] = Rotation.from_euler("z", 120.0, degrees=True).as_matrix()
    t[:3, 3] = [1.5, 0.3, 0.0]
    return t


@pytest.fixture(scope="module")
def chair(chair_ply: bytes) -> Any:
    return load_mesh_bytes(chair_ply, "ply", 1.0)


def _frame(chair: Any, az: float, el: float, r: float, k: Any = SPOT_HAND_CAMERA) -> tuple:
    """(rgb, depth, object_from_camera) of a view under the scene's light (not the references')."""
    a, e = np.radians(az), np.radians(el)
    centre = chair.bounds.mean(axis=0)
    pose = look_at(
        centre + r * np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)]), centre
    )
    rgb, depth = render(chair, k, pose, cell=texture_cell(chair), **LIGHT)
    return rgb, depth, pose


def _request(object_id: str, rgb, k, world_from_camera, depth=None) -> Any:
    req = grasp_planner_pb2.LocateRequest(object_id=object_id, image=_png(rgb))
    req.intrinsics.fx, req.intrinsics.fy, req.intrinsics.cx, req.intrinsics.cy = (
        k.fx,
        k.fy,
        k.cx,
        k.cy,
    )
    fill_pose(req.world_from_camera, world_from_camera)
    if depth is not None:
        req.depth = encode_depth_png(depth)
    return req


def _errors(msg: Any) -> tuple[float, float]:
    got = matrix_from_pose(msg.world_from_object, name="world_from_object")
    truth = _world_from_object()
    rot = Rotation.from_matrix(got[:3, :3].T @ truth[:3, :3]).magnitude()
    return float(np.linalg.norm(got[:3, 3] - truth[:3, 3])), float(np.degrees(rot))


@pytest.fixture(scope="module")
def stub(channel: grpc.Channel) -> Any:
    return grasp_planner_pb2_grpc.GraspPlannerStub(channel)


@pytest.mark.parametrize(("az", "el", "r"), [(30.0, 25.0, 1.4), (200.0, 40.0, 2.2)])
def test_known_pose_renders_recover_their_pose_over_grpc(
    stub: Any, object_id: str, chair: Any, az: float, el: float, r: float
) -> None:
    """Measured: 1-4 mm, 0.1-0.4 deg colour only; with depth ~0.1 mm, 0.02 deg."""
    rgb, depth, pose = _frame(chair, az, el, r)
    wfc = _world_from_object() @ pose
    resp = stub.Locate(_request(object_id, rgb, SPOT_HAND_CAMERA, wfc), timeout=300)
    t, deg = _errors(resp)
    assert t <= 0.01 * r and deg <= 2.0, (t, deg)
    assert resp.inliers >= 15 and not resp.depth_refined
    assert resp.references.kind == "references"
    with_depth = stub.Locate(_request(object_id, rgb, SPOT_HAND_CAMERA, wfc, depth), timeout=60)
    t, deg = _errors(with_depth)
    assert with_depth.depth_refined and with_depth.depth_inlier_fraction >= 0.9
    assert t <= 0.005 and deg <= 0.5, (t, deg)


def test_a_resized_frame_with_scaled_intrinsics_gives_the_same_pose(
    stub: Any, object_id: str, chair: Any
) -> None:
    rgb, _, pose = _frame(chair, 30.0, 25.0, 1.4)
    wfc = _world_from_object() @ pose
    full = stub.Locate(_request(object_id, rgb, SPOT_HAND_CAMERA, wfc), timeout=300)
    k = SPOT_HAND_CAMERA.scaled(0.8)
    small = np.asarray(Image.fromarray(rgb).resize((k.width, k.height), Image.Resampling.LANCZOS))
    resized = stub.Locate(_request(object_id, small, k, wfc), timeout=60)
    a = matrix_from_pose(full.world_from_object, name="a")
    b = matrix_from_pose(resized.world_from_object, name="b")
    assert np.linalg.norm(a[:3, 3] - b[:3, 3]) <= 0.014  # 1% of the distance
    assert np.degrees(Rotation.from_matrix(a[:3, :3].T @ b[:3, :3]).magnitude()) <= 1.0


def test_a_blank_frame_and_another_object_are_refused_with_the_reason(
    stub: Any, engine: Any, object_id: str, chair: Any
) -> None:
    import trimesh

    blank = np.full((480, 640, 3), 255, np.uint8)
    with pytest.raises(grpc.RpcError) as err:
        stub.Locate(_request(object_id, blank, SPOT_HAND_CAMERA, np.eye(4)), timeout=300)
    assert err.value.code() == grpc.StatusCode.FAILED_PRECONDITION
    assert "no reliable pose: 0 inliers" in err.value.details()
    # Another object, rendered as the service would render it (its own procedural texture).
    other = trimesh.creation.cylinder(radius=0.25, height=0.7, sections=32)
    rgb, depth = render(
        other,
        SPOT_HAND_CAMERA,
        look_at(np.array([1.2, 0.6, 0.8]), np.zeros(3)),
        cell=texture_cell(other),
        **LIGHT,
    )
    for d in (None, depth):
        with pytest.raises(grpc.RpcError) as err:
            stub.Locate(_request(object_id, rgb, SPOT_HAND_CAMERA, np.eye(4), d), timeout=60)
        assert err.value.code() == grpc.StatusCode.FAILED_PRECONDITION
        assert "no reliable pose" in err.value.details()


def test_bad_frames_are_invalid_argument_and_store_nothing(
    stub: Any, object_id: str, chair: Any, stored: Any
) -> None:
    rgb, depth, pose = _frame(chair, 30.0, 25.0, 1.4)
    stub.Locate(_request(object_id, rgb, SPOT_HAND_CAMERA, pose), timeout=300)  # references made
    before = stored()
    cases = {
        "image: not a readable": lambda r: setattr(r, "image", b"not a png"),
        "intrinsics are for 320x240": lambda r: (
            setattr(r.intrinsics, "width", 320),
            setattr(r.intrinsics, "height", 240),
        ),
        "focal lengths": lambda r: setattr(r.intrinsics, "fx", 0.0),
        "depth: 320x240 px": lambda r: setattr(r, "depth", encode_depth_png(depth[::2, ::2])),
        "world_from_camera": lambda r: setattr(r.world_from_camera.orientation, "w", 7.0),
        "image: required": lambda r: r.ClearField("image"),
    }
    for reason, spoil in cases.items():
        req = _request(object_id, rgb, SPOT_HAND_CAMERA, pose)
        spoil(req)
        with pytest.raises(grpc.RpcError) as err:
            stub.Locate(req, timeout=60)
        assert err.value.code() == grpc.StatusCode.INVALID_ARGUMENT, reason
        assert reason in err.value.details()
    missing = _request("mesh:sha256:" + "0" * 64, rgb, SPOT_HAND_CAMERA, pose)
    with pytest.raises(grpc.RpcError) as err:
        stub.Locate(missing, timeout=60)
    assert err.value.code() == grpc.StatusCode.NOT_FOUND
    assert stored() == before


def test_the_rest_route_agrees_with_the_rpc(
    stub: Any, client: Any, object_id: str, chair: Any
) -> None:
    rgb, depth, pose = _frame(chair, 300.0, 15.0, 1.8)
    req = _request(object_id, rgb, SPOT_HAND_CAMERA, _world_from_object() @ pose, depth)
    via_grpc = json_format.MessageToDict(stub.Locate(req, timeout=300))
    body = json_format.MessageToDict(req)
    del body["objectId"]
    r = client.post(f"/v1/objects/{object_id}:locate", json=body)
    assert r.status_code == 200, r.text
    via_rest = r.json()
    for d in (via_grpc, via_rest):
        d.pop("seconds")
    assert via_rest == via_grpc
    blank = dict(body, image=base64.b64encode(_png(np.full_like(rgb, 255))).decode())
    blank.pop("depth")
    r = client.post(f"/v1/objects/{object_id}:locate", json=blank)
    assert r.status_code == 409 and "no reliable pose" in r.json()["error"]["message"]
    r = client.post(f"/v1/objects/{object_id}:locate", json=dict(body, image="%%%"))
    assert r.status_code == 400


def test_the_async_robot_client_locates_as_the_sync_one(
    grpc_server: Any, object_id: str, chair: Any
) -> None:
    """The robot clients (sync and asyncio) over the real server: the same pose and
    confidence for a frame with depth, and the same typed refusal for a blank one."""
    import asyncio

    from sqgrasp.core.errors import FailedPrecondition
    from sqgrasp.robot.aio_client import AsyncGraspPlannerClient
    from sqgrasp.robot.camera import CameraFrame
    from sqgrasp.robot.client import GraspPlannerClient
    from sqgrasp.robot.connection import ConnectionConfig

    rgb, depth, pose = _frame(chair, 120.0, 30.0, 1.6)
    wfc = _world_from_object() @ pose
    frame = CameraFrame(rgb, SPOT_HAND_CAMERA, wfc, depth)
    blank = CameraFrame(np.full_like(rgb, 255), SPOT_HAND_CAMERA, wfc)
    config = ConnectionConfig(address=f"127.0.0.1:{grpc_server[1]}", timeout_s=10.0)
    with GraspPlannerClient(config=config) as sync_client:
        want = sync_client.locate(object_id, frame)

    async def main() -> tuple[Any, str]:
        async with AsyncGraspPlannerClient(config=config) as client:
            got = await client.locate(object_id, frame)
            with pytest.raises(FailedPrecondition) as refused:
                await client.locate(object_id, blank)
            return got, str(refused.value)

    got, reason = asyncio.run(asyncio.wait_for(main(), timeout=300))
    truth = _world_from_object()
    assert got.depth_refined and want.depth_refined
    assert np.linalg.norm(got.world_from_object[:3, 3] - truth[:3, 3]) <= 0.005
    np.testing.assert_allclose(got.world_from_object, want.world_from_object, atol=1e-9)
    assert (got.inliers, got.matches) == (want.inliers, want.matches)
    assert got.depth_inlier_fraction == want.depth_inlier_fraction
    assert got.latency_s > 0 and got.server_seconds > 0
    assert "no reliable pose: 0 inliers" in reason

"""One pose rule at every boundary (REST, gRPC, CLI argument, engine): a 90-degree rotation
comes back as it went in, and a pose out of range or with a non-unit quaternion is refused
naming its field, storing nothing (``core.transforms.pose_matrix`` / ``check_transform``)."""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import grpc
import numpy as np
import pytest

from sqgrasp.cli_args import pose_arg, pose_text
from sqgrasp.core.errors import InvalidInput
from sqgrasp.core.transforms import grasp_rotation_distance, matrix_from_pq, pq_from_matrix
from superq.v1 import grasp_planner_pb2, grasp_planner_pb2_grpc

H = math.sqrt(0.5)
# 90 degrees about z, (w, x, y, z) = (cos 45, 0, 0, sin 45): maps object +x to world +y.
WORLD_FROM_OBJECT = matrix_from_pq((2.0, -1.0, 0.3), (H, 0.0, 0.0, H))
OBJECT_FROM_GRIPPER = matrix_from_pq((0.8, 0.0, 0.4), (0.0, 0.0, 0.0, 1.0))


def _wire(t: np.ndarray) -> dict[str, Any]:
    p, q = pq_from_matrix(t)
    return {
        "position": dict(zip("xyz", p.tolist(), strict=True)),
        "orientation": dict(zip("wxyz", q.tolist(), strict=True)),
    }


def _matrix(pose: dict[str, Any]) -> np.ndarray:
    p, o = pose["position"], pose["orientation"]
    return matrix_from_pq([p.get(k, 0.0) for k in "xyz"], [o.get(k, 0.0) for k in "wxyz"])


class BadPose(NamedTuple):
    """A pose out of range or with a bad quaternion, and how each boundary refuses it."""

    override: dict[str, Any]  # the pose fields replaced in a good wire pose
    rest: tuple[str, str]  # the field and a fragment of REST's message (the body model's check)
    grpc: tuple[str, str]  # the same in gRPC's (the core's pose check)


BAD = [
    BadPose(
        {"position": {"x": 1e308, "y": 0, "z": 0}},
        ("gripper_pose.position.x", "less than or equal to 10000"),
        ("gripper_pose.position.x", "beyond"),
    ),
    BadPose(
        {"position": {"x": 0, "y": 0, "z": -2e4}},
        ("gripper_pose.position.z", "greater than or equal to -10000"),
        ("gripper_pose.position.z", "beyond"),
    ),
    BadPose(
        {"orientation": {"w": 0.3, "x": 0.3}},
        ("gripper_pose.orientation", "largest |component|"),
        ("gripper_pose.orientation", "(w, x, y, z)"),
    ),
    BadPose(
        {"orientation": {"w": 1.5, "x": 0.5}},
        ("gripper_pose.orientation.w", "less than or equal to 1.001"),
        ("gripper_pose.orientation", "expected a unit quaternion"),
    ),
    BadPose(
        {"orientation": {"w": 1e308, "x": 1e308}},
        ("gripper_pose.orientation.w", "less than or equal to 1.001"),
        ("gripper_pose.orientation", "not finite"),
    ),
    BadPose(
        {"orientation": {}},
        ("gripper_pose.orientation", "zero or unset orientation"),
        ("gripper_pose.orientation", "norm 0"),
    ),
]


def test_rest_round_trip_of_a_90_degree_turn(client: Any, object_id: str) -> None:
    url = f"/v1/objects/{object_id}/grasps:nearest"
    in_object = client.post(url, json={"gripperPose": _wire(OBJECT_FROM_GRIPPER), "k": 5})
    in_world = client.post(
        url,
        json={
            "gripperPose": _wire(WORLD_FROM_OBJECT @ OBJECT_FROM_GRIPPER),
            "worldFromObject": _wire(WORLD_FROM_OBJECT),
            "k": 5,
        },
    )
    assert in_object.status_code == in_world.status_code == 200, in_world.text
    go, gw = in_object.json()["grasps"], in_world.json()["grasps"]
    assert len(go) == len(gw) >= 1
    for a, b in zip(go, gw, strict=True):
        np.testing.assert_allclose(
            _matrix(b["pose"]), WORLD_FROM_OBJECT @ _matrix(a["pose"]), atol=1e-9
        )


@pytest.mark.parametrize("bad", BAD)
def test_rest_refuses_a_bad_pose_naming_the_field(
    client: Any, object_id: str, stored: Any, bad: BadPose
) -> None:
    field, reason = bad.rest
    before = stored()
    pose = {**_wire(OBJECT_FROM_GRIPPER), **bad.override}
    r = client.post(f"/v1/objects/{object_id}/grasps:nearest", json={"gripperPose": pose})
    assert r.status_code == 400, r.text
    body = r.json()["error"]
    assert body["code"] == "INVALID_ARGUMENT" and field in body["message"], body
    assert reason in body["message"] and "Infinity" not in r.text
    assert stored() == before


def test_rest_refuses_a_bad_world_from_object(client: Any, object_id: str) -> None:
    r = client.post(
        f"/v1/objects/{object_id}/grasps:nearest",
        json={
            "gripperPose": _wire(OBJECT_FROM_GRIPPER),
            "worldFromObject": {"position": {"y": -1e308}, "orientation": {"w": 1}},
        },
    )
    assert r.status_code == 400 and "world_from_object.position.y" in r.text, r.text


@pytest.mark.parametrize("bad", BAD)
def test_grpc_refuses_a_bad_pose_naming_the_field(
    channel: grpc.Channel, object_id: str, bad: BadPose
) -> None:
    from google.protobuf import json_format

    field, reason = bad.grpc
    planner = grasp_planner_pb2_grpc.GraspPlannerStub(channel)
    req = json_format.ParseDict(
        {"objectId": object_id, "gripperPose": {**_wire(OBJECT_FROM_GRIPPER), **bad.override}},
        grasp_planner_pb2.NearestGraspsRequest(),
    )
    with pytest.raises(grpc.RpcError) as err:
        planner.NearestGrasps(req, timeout=10)
    assert err.value.code() == grpc.StatusCode.INVALID_ARGUMENT
    assert field in err.value.details() and reason in err.value.details()


def test_rest_and_grpc_refuse_a_scaled_quaternion_alike(
    client: Any, channel: grpc.Channel, object_id: str
) -> None:
    """(w, x, y, z) = (1, 0, 0, 1), norm sqrt 2, within the component bounds the OpenAPI
    states: both protocols refuse it naming the field with the order hint (never rescaled
    silently); its unit version (the 90-degree turn about z) is answered."""
    from google.protobuf import json_format

    h = float(np.sqrt(0.5))
    scaled = {"position": {"x": 0.1}, "orientation": {"w": 1.0, "z": 1.0}}
    unit = {"position": {"x": 0.1}, "orientation": {"w": h, "z": h}}
    url = f"/v1/objects/{object_id}/grasps:nearest"
    a = client.post(url, json={"gripperPose": scaled, "k": 3})
    assert a.status_code == 400, a.text
    assert (
        "gripper_pose.orientation: expected a unit quaternion" in a.text and "scalar-last" in a.text
    )
    assert client.post(url, json={"gripperPose": unit, "k": 3}).status_code == 200
    planner = grasp_planner_pb2_grpc.GraspPlannerStub(channel)
    with pytest.raises(grpc.RpcError) as err:
        planner.NearestGrasps(
            json_format.ParseDict(
                {"objectId": object_id, "gripperPose": scaled, "k": 3},
                grasp_planner_pb2.NearestGraspsRequest(),
            ),
            timeout=10,
        )
    assert err.value.code() == grpc.StatusCode.INVALID_ARGUMENT
    assert "gripper_pose.orientation: expected a unit quaternion" in err.value.details()


def test_cli_pose_round_trip_of_a_90_degree_turn() -> None:
    t = pose_arg(pose_text(WORLD_FROM_OBJECT))
    np.testing.assert_allclose(t, WORLD_FROM_OBJECT, atol=1e-4)
    np.testing.assert_allclose(t[:3, :3] @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-4)


def test_engine_round_trip_of_a_90_degree_turn(engine: Any, object_id: str) -> None:
    pose = matrix_from_pq((0.8, 0.0, 0.4), (H, 0.0, 0.0, H))
    found = engine.nearest_grasps(object_id, pose, k=5)
    assert found.grasps
    for g in found.grasps:
        assert g.translation_distance == pytest.approx(
            np.linalg.norm(g.object_from_grasp[:3, 3] - pose[:3, 3]), abs=1e-12
        )
        assert g.rotation_distance == pytest.approx(
            float(grasp_rotation_distance(pose[:3, :3], g.object_from_grasp[:3, :3])), abs=1e-9
        )


@pytest.mark.parametrize(
    ("pose", "fragment"),
    [
        (np.diag([1.0, 1.0, 1.0, 1.0])[:3], "one (4, 4) transform"),
        (np.diag([1.0, 1.0, -1.0, 1.0]), "reflection"),
        (np.diag([1.0, 1.0, 1.0, 2.0]), "last row"),
        (matrix_from_pq((0.0, 1e308, 0.0), (1.0, 0.0, 0.0, 0.0)), "beyond"),
        (np.full((4, 4), np.inf), "not finite"),
    ],
)
def test_engine_refuses_a_bad_pose_naming_it(
    engine: Any, object_id: str, pose: np.ndarray, fragment: str
) -> None:
    with pytest.raises(InvalidInput, match="object_from_gripper") as err:
        engine.nearest_grasps(object_id, pose)
    assert fragment in str(err.value)

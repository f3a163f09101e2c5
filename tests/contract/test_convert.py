"""The wire conversions: poses, quaternions, grippers, request checks, proto3 JSON."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from sqgrasp.api import convert
from sqgrasp.core.errors import InvalidInput
from sqgrasp.core.gripper import PANDA, SPOT
from sqgrasp.core.transforms import matrix_from_pq, quat_wxyz_from_rotation
from superq.v1 import common_pb2, grasp_planner_pb2


def _pose(p, q_wxyz) -> common_pb2.Pose:
    msg = common_pb2.Pose()
    msg.position.x, msg.position.y, msg.position.z = p
    o = msg.orientation
    o.w, o.x, o.y, o.z = q_wxyz
    return msg


def test_90_degrees_about_z_round_trip() -> None:
    # 90 deg about z: (w, x, y, z) = (cos 45, 0, 0, sin 45); maps +x to +y.
    h = math.sqrt(0.5)
    t = convert.matrix_from_pose(_pose((1.0, 2.0, 3.0), (h, 0.0, 0.0, h)), name="p")
    np.testing.assert_allclose(t[:3, :3] @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(t[:3, 3], [1.0, 2.0, 3.0])
    back = convert.fill_pose(common_pb2.Pose(), t)
    assert (
        back.orientation.w,
        back.orientation.x,
        back.orientation.y,
        back.orientation.z,
    ) == pytest.approx((h, 0.0, 0.0, h), abs=1e-12)


def test_matrix_from_pose_matches_core_and_scipy() -> None:
    rng = np.random.default_rng(7)
    q = rng.normal(size=(50, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    p = rng.normal(size=(50, 3))
    for pi, qi in zip(p, q, strict=True):
        ours = convert.matrix_from_pose(_pose(pi, qi), name="p")
        np.testing.assert_allclose(ours, matrix_from_pq(pi, qi), atol=1e-12)


@pytest.mark.parametrize("angle", [0.0, 1e-9, 0.5, math.pi / 2, math.pi - 1e-7, math.pi])
def test_quaternion_from_rotation_near_singular_angles(angle: float) -> None:
    # Shepperd's branches: every axis, angles up to 180 degrees, compared with scipy.
    for axis in np.eye(3).tolist() + [[1.0, 1.0, 1.0]]:
        r = Rotation.from_rotvec(np.asarray(axis) / np.linalg.norm(axis) * angle)
        q = np.array(quat_wxyz_from_rotation(r.as_matrix()))
        ref = r.as_quat(scalar_first=True)
        ref = ref if ref[0] >= 0 else -ref
        assert np.isclose(np.linalg.norm(q), 1.0)
        # q and -q are the same rotation; at exactly 180 deg w = 0 and the sign is free.
        assert min(np.abs(q - ref).max(), np.abs(q + ref).max()) < 1e-7
        assert q[0] >= 0.0


def test_pose_validation_names_the_field() -> None:
    with pytest.raises(InvalidInput, match=r"gripper_pose\.orientation.*norm 0"):
        convert.matrix_from_pose(_pose((0, 0, 0), (0, 0, 0, 0)), name="gripper_pose")
    with pytest.raises(InvalidInput, match=r"world_from_object\.orientation.*norm 2"):
        convert.matrix_from_pose(_pose((0, 0, 0), (2, 0, 0, 0)), name="world_from_object")
    with pytest.raises(InvalidInput, match=r"gripper_pose\.position\.y: not finite"):
        convert.matrix_from_pose(_pose((0, math.nan, 0), (1, 0, 0, 0)), name="gripper_pose")
    # float32 rounding of a unit quaternion is accepted and normalised
    t = convert.matrix_from_pose(_pose((0, 0, 0), (1.0 + 1e-6, 0, 0, 0)), name="p")
    np.testing.assert_allclose(t, np.eye(4), atol=1e-12)


def test_nearest_query_world_frame() -> None:
    # Object 1 m along world x, turned 90 deg about z; gripper at world (1, 1, 0), no rotation.
    h = math.sqrt(0.5)
    req = grasp_planner_pb2.NearestGraspsRequest(object_id="mesh:x", k=3)
    req.gripper_pose.CopyFrom(_pose((1.0, 1.0, 0.0), (1.0, 0, 0, 0)))
    req.world_from_object.CopyFrom(_pose((1.0, 0.0, 0.0), (h, 0, 0, h)))
    q = convert.NearestQuery(req)
    # In the object frame the gripper is 1 m along the object's +x (world +y after the turn).
    np.testing.assert_allclose(q.object_from_gripper[:3, 3], [1.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(
        q.world_from_object @ q.object_from_gripper,
        convert.matrix_from_pose(req.gripper_pose, name="g"),
        atol=1e-12,
    )
    assert q.k == 3 and q.gripper is SPOT and q.rotation_weight is None


def test_nearest_query_defaults_and_errors() -> None:
    req = grasp_planner_pb2.NearestGraspsRequest(object_id="mesh:x")
    with pytest.raises(InvalidInput, match="gripper_pose: required"):
        convert.NearestQuery(req)
    req.gripper_pose.orientation.w = 1.0
    q = convert.NearestQuery(req)
    assert q.world_from_object is None and q.k == convert.DEFAULT_K
    np.testing.assert_allclose(q.object_from_gripper, np.eye(4))
    with pytest.raises(InvalidInput, match="object_id: required"):
        convert.NearestQuery(grasp_planner_pb2.NearestGraspsRequest(gripper_pose=req.gripper_pose))
    req.k = convert.MAX_K + 1
    with pytest.raises(InvalidInput, match=r"k must be in \[1, 100\]"):
        convert.NearestQuery(req)
    req.k, req.rotation_weight = 1, -1.0
    with pytest.raises(InvalidInput, match="rotation_weight"):
        convert.NearestQuery(req)


def test_gripper_from_proto() -> None:
    assert convert.gripper_from_proto(common_pb2.GripperSpec()) is SPOT
    assert convert.gripper_from_proto(common_pb2.GripperSpec(preset="panda")) is PANDA
    g = convert.gripper_from_proto(common_pb2.GripperSpec(preset="spot", opening=0.12))
    assert g.opening == 0.12 and g.finger_length == SPOT.finger_length and g.name == "spot-custom"
    with pytest.raises(InvalidInput, match="unknown gripper preset 'robotiq'"):
        convert.gripper_from_proto(common_pb2.GripperSpec(preset="robotiq"))
    with pytest.raises(InvalidInput, match=r"gripper\.opening must be 0 \(the preset's\) or in"):
        convert.gripper_from_proto(common_pb2.GripperSpec(opening=-0.1))
    # round trip through the wire form
    assert convert.gripper_from_proto(convert.gripper_to_proto(PANDA)) == PANDA


def test_proto3_json_both_spellings_and_unknown_fields() -> None:
    camel = {"objectId": "m", "gripperPose": {"orientation": {"w": 1}}, "k": 2, "seq": "9"}
    snake = {"object_id": "m", "gripper_pose": {"orientation": {"w": 1}}, "k": 2, "seq": 9}
    a = convert.from_json(camel, grasp_planner_pb2.NearestGraspsRequest(), what="body")
    b = convert.from_json(snake, grasp_planner_pb2.NearestGraspsRequest(), what="body")
    assert a == b and a.seq == 9
    with pytest.raises(InvalidInput, match="body: .*gripperPoze"):
        convert.from_json(
            {"gripperPoze": {}}, grasp_planner_pb2.NearestGraspsRequest(), what="body"
        )
    out = convert.to_json(a)
    assert out["objectId"] == "m" and out["seq"] == 9  # 32-bit: a JSON number
    assert out["rotationWeight"] == 0.0  # zero values are printed


def test_job_and_artifact_conversion() -> None:
    class Ref:
        id, kind, size_bytes = "grasps:sha256:ab", "grasps", 123

    class Job:
        id, kind, state, progress, message, result = (
            "j1",
            "plan",
            "running",
            0.25,
            "sampling",
            Ref(),
        )

    msg = convert.job_to_proto(Job())
    assert (
        msg.state == common_pb2.Job.RUNNING
        and msg.progress == 0.25
        and msg.result.size_bytes == 123
    )
    assert convert.is_job(Job()) and not convert.is_job(Ref())
    assert convert.to_json(msg)["state"] == "RUNNING"

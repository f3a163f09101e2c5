"""A minimal real GraspPlanner gRPC server over ``sqgrasp.core`` for the robot-side tests.

It serves one object with a known grasp set: a horizontal bar along the object's y axis, 0.45 m
above the ground, with top-down grasps, front grasps and one grasp from below along it. The
ranking is translation + 0.1 m/rad x rotation distance (with the roll twin), like the service.
It can be stopped and restarted on the same port, which is what the reconnection tests need.
"""

from __future__ import annotations

import socket
import threading
import time
from concurrent import futures

import grpc
import numpy as np

from sqgrasp.core.transforms import grasp_rotation_distance, invert_transform
from sqgrasp.robot.frames import matrix_from_pose_msg, pose_msg_from_matrix
from superq.v1 import common_pb2, grasp_planner_pb2, grasp_planner_pb2_grpc


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


BAR_ID = "mesh:sha256:bar"
BAR_HEIGHT = 0.45
HALF_FINGER = 0.045  # the bar sits half a finger length in front of the palm
BAR_YS = np.round(np.arange(-0.3, 0.301, 0.1), 3)

# Grasp-frame rotations [x y z] as columns: approach x, closing z.
TOP_DOWN = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])  # x = -Z, z = +X
FRONT = np.eye(3)  # x = +X (toward the bar), z = +Z (jaws close vertically)
FROM_BELOW = np.array([[0.0, 0.0, 1.0], [0.0, -1.0, 0.0], [1.0, 0.0, 0.0]])  # x = +Z


def _grasp(rot: np.ndarray, origin: tuple[float, float, float]) -> np.ndarray:
    t = np.eye(4)
    t[:3, :3] = rot
    t[:3, 3] = origin
    return t


def bar_grasps() -> np.ndarray:
    """(n, 4, 4) object_from_grasp of the bar: 7 top-down, 7 front, 1 from below."""
    top = [_grasp(TOP_DOWN, (0.0, y, BAR_HEIGHT + HALF_FINGER)) for y in BAR_YS]
    front = [_grasp(FRONT, (-HALF_FINGER, y, BAR_HEIGHT)) for y in BAR_YS]
    below = [_grasp(FROM_BELOW, (0.0, 0.0, BAR_HEIGHT - HALF_FINGER))]
    return np.stack(top + front + below)


class BarPlanner(grasp_planner_pb2_grpc.GraspPlannerServicer):
    def __init__(self) -> None:
        self.grasps = bar_grasps()
        self.requests = 0
        self.delay_s = 0.0

    def _nearest(
        self, req: grasp_planner_pb2.NearestGraspsRequest, context: grpc.ServicerContext
    ) -> grasp_planner_pb2.NearestGraspsResponse:
        t0 = time.perf_counter()
        self.requests += 1
        if req.object_id != BAR_ID:
            context.abort(grpc.StatusCode.NOT_FOUND, f"unknown object {req.object_id!r}")
        gripper = matrix_from_pose_msg(req.gripper_pose)
        world_from_object = (
            matrix_from_pose_msg(req.world_from_object)
            if req.HasField("world_from_object")
            else np.eye(4)
        )
        object_from_gripper = invert_transform(world_from_object) @ gripper
        trans = np.linalg.norm(self.grasps[:, :3, 3] - object_from_gripper[:3, 3], axis=1)
        rot = grasp_rotation_distance(object_from_gripper[:3, :3], self.grasps[:, :3, :3])
        weight = req.rotation_weight or 0.1
        score = trans + weight * rot
        k = req.k or 5
        if self.delay_s:
            time.sleep(self.delay_s)
        resp = grasp_planner_pb2.NearestGraspsResponse(
            seq=req.seq, object_id=req.object_id, superquadrics_tried=[0]
        )
        for i in np.argsort(score, kind="stable")[:k]:
            resp.grasps.add(
                pose=pose_msg_from_matrix(world_from_object @ self.grasps[i]),
                superquadric_index=0,
                translation_distance=float(trans[i]),
                rotation_distance=float(rot[i]),
                valid=True,
                reason="valid",
                score=float(score[i]),
            )
        resp.server_seconds = time.perf_counter() - t0
        return resp

    def NearestGrasps(self, request, context):  # noqa: N802 (gRPC method name)
        return self._nearest(request, context)

    def StreamNearestGrasps(self, request_iterator, context):  # noqa: N802
        for req in request_iterator:
            yield self._nearest(req, context)

    def PlanGrasps(self, request, context):  # noqa: N802
        if request.object_id != BAR_ID:
            context.abort(grpc.StatusCode.NOT_FOUND, f"unknown object {request.object_id!r}")
        n = len(self.grasps)
        summary = grasp_planner_pb2.GraspSetSummary(
            object_id=BAR_ID,
            grasp_set_id="grasps:bar",
            candidates=n,
            valid=n,
            superquadrics=1,
            artifact=common_pb2.ArtifactRef(id="grasps:bar"),
        )
        return grasp_planner_pb2.PlanGraspsResponse(summary=summary)


class RestartableServer:
    """The planner on a fixed loopback port; ``stop`` and ``start`` keep the port."""

    def __init__(self) -> None:
        self.port = free_port()
        self.address = f"127.0.0.1:{self.port}"
        self.planner = BarPlanner()
        self._server: grpc.Server | None = None
        self._lock = threading.Lock()

    def start(self) -> None:
        with self._lock:
            server = grpc.server(futures.ThreadPoolExecutor(max_workers=4))
            grasp_planner_pb2_grpc.add_GraspPlannerServicer_to_server(self.planner, server)
            if server.add_insecure_port(self.address) != self.port:
                raise RuntimeError(f"could not bind {self.address}")
            server.start()
            self._server = server

    def stop(self) -> None:
        with self._lock:
            if self._server is not None:
                self._server.stop(grace=None).wait()
                self._server = None

"""What the robot receives: nearest grasps in its world frame, each tied to the pose it answers.

``SeqBook`` is the bookkeeping shared by the sync and asyncio streams: every request gets a
``seq``; a response is delivered only when its ``seq`` is pending and newer than everything
delivered before, so a late or replayed answer can never stand in for a newer pose. After a
reconnect only the newest pending request is sent again; the older ones are superseded (the
robot has moved on since).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from superq.v1 import decomposer_pb2, grasp_planner_pb2

from ..core.errors import InvalidInput
from ..core.transforms import check_transform
from .frames import matrix_from_pose_msg, pose_msg_from_matrix, world_from_gripper_of_hand

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class GraspAnswer:
    """One grasp of an answer, in the world frame of the request.

    Attributes
    ----------
    world_from_grasp : (4, 4) float
        The grasp frame (+x approach, z closing) in the world [m].
    """

    world_from_grasp: FloatArray
    superquadric_index: int
    translation_distance: float  # [m] from the gripper to the grasp origin
    rotation_distance: float  # [rad], minimum over the roll twins
    score: float
    reason: str


@dataclass(frozen=True)
class Answer:
    """The service's answer to one streamed pose.

    Attributes
    ----------
    seq : int
        The request's sequence number (echoed by the server).
    world_from_hand : (4, 4) float
        The hand pose this answer is for.
    world_from_object : (4, 4) float
        The object pose sent with it.
    grasps : list of GraspAnswer
        Nearest first.
    latency_s : float
        Client-side time from sending the request to receiving its answer [s].
    server_seconds : float
        Time the server reported spending on it [s].
    """

    seq: int
    world_from_hand: FloatArray
    world_from_object: FloatArray
    grasps: list[GraspAnswer]
    latency_s: float
    server_seconds: float
    superquadrics_tried: tuple[int, ...] = ()

    @property
    def world_from_grasps(self) -> FloatArray:
        """(k, 4, 4) float: the grasps' poses, nearest first."""
        if not self.grasps:
            return np.zeros((0, 4, 4))
        return np.stack([g.world_from_grasp for g in self.grasps])


def as_pose(value: ArrayLike | None, name: str) -> FloatArray:
    """A validated copy of a (4, 4) pose; None is the identity (object frame = world)."""
    return np.eye(4) if value is None else check_transform(value, name=name).copy()


def upload_request(
    mesh_path: str | Path | None,
    mesh_bytes: bytes | None,
    file_type: str | None,
    scale: float,
    up_axis: str = "",
) -> decomposer_pb2.UploadMeshRequest | None:
    """The UploadMesh request for a mesh given as a file or as bytes; None when neither.
    up_axis: the file's up axis (x, y, z, -x, -y, -z; "" = z), turned to the object's +z."""
    if mesh_path is not None:
        path = Path(mesh_path)
        mesh_bytes = path.read_bytes()
        file_type = file_type or path.suffix.lstrip(".")
    if mesh_bytes is None:
        return None
    if not file_type:
        raise InvalidInput("file_type is needed with mesh_bytes (obj, ply, stl, off, glb)")
    return decomposer_pb2.UploadMeshRequest(
        data=mesh_bytes, format=file_type, scale=scale, up_axis=up_axis
    )


def plan_request(object_id: str, gripper: str) -> grasp_planner_pb2.PlanGraspsRequest:
    req = grasp_planner_pb2.PlanGraspsRequest(object_id=object_id)
    req.gripper.preset = gripper
    return req


def build_request(
    object_id: str,
    seq: int,
    world_from_hand: FloatArray,
    world_from_object: FloatArray,
    k: int,
    gripper: str = "spot",
    rotation_weight: float = 0.0,
) -> grasp_planner_pb2.NearestGraspsRequest:
    """The wire request for one hand pose.

    ``world_from_object`` is always sent (the identity when the object frame is the world), so
    the server answers ``world_from_grasp`` and the robot never has to convert back.
    """
    if k < 1:
        raise InvalidInput(f"k must be >= 1, got {k}")
    req = grasp_planner_pb2.NearestGraspsRequest(
        object_id=object_id,
        gripper_pose=pose_msg_from_matrix(world_from_gripper_of_hand(world_from_hand)),
        world_from_object=pose_msg_from_matrix(world_from_object),
        k=k,
        seq=seq,
        rotation_weight=rotation_weight,
    )
    req.gripper.preset = gripper
    return req


def nearest_request(
    object_id: str,
    world_from_hand: ArrayLike,
    world_from_object: ArrayLike | None,
    k: int,
    gripper: str,
) -> tuple[grasp_planner_pb2.NearestGraspsRequest, FloatArray, FloatArray]:
    """The unary NearestGrasps request (seq 0) for a hand pose, with the two poses (4, 4)
    checked as sent (``world_from_object`` None: the identity)."""
    hand = as_pose(world_from_hand, "world_from_hand")
    obj = as_pose(world_from_object, "world_from_object")
    return build_request(object_id, 0, hand, obj, k, gripper), hand, obj


def answer_from_response(
    resp: grasp_planner_pb2.NearestGraspsResponse,
    world_from_hand: FloatArray,
    world_from_object: FloatArray,
    latency_s: float,
) -> Answer:
    grasps = [
        GraspAnswer(
            world_from_grasp=matrix_from_pose_msg(g.pose),
            superquadric_index=int(g.superquadric_index),
            translation_distance=float(g.translation_distance),
            rotation_distance=float(g.rotation_distance),
            score=float(g.score),
            reason=g.reason,
        )
        for g in resp.grasps
    ]
    return Answer(
        seq=int(resp.seq),
        world_from_hand=world_from_hand,
        world_from_object=world_from_object,
        grasps=grasps,
        latency_s=latency_s,
        server_seconds=float(resp.server_seconds),
        superquadrics_tried=tuple(int(i) for i in resp.superquadrics_tried),
    )


@dataclass
class _Pending:
    request: grasp_planner_pb2.NearestGraspsRequest
    world_from_hand: FloatArray
    world_from_object: FloatArray
    sent_at: float


@dataclass
class SeqBook:
    """Pending requests by seq; not thread-safe by itself (callers hold their lock)."""

    next_seq: int = 1
    pending: dict[int, _Pending] = field(default_factory=dict)
    last_delivered: int = 0
    superseded: set[int] = field(default_factory=set)
    dropped: int = 0  # responses thrown away: unknown, replayed or older than a delivered one

    def add(
        self,
        object_id: str,
        world_from_hand: FloatArray,
        world_from_object: FloatArray,
        k: int,
        gripper: str,
        rotation_weight: float,
    ) -> grasp_planner_pb2.NearestGraspsRequest:
        seq = self.next_seq
        self.next_seq += 1
        req = build_request(
            object_id, seq, world_from_hand, world_from_object, k, gripper, rotation_weight
        )
        self.pending[seq] = _Pending(req, world_from_hand, world_from_object, time.perf_counter())
        return req

    def resend_after_reconnect(self) -> grasp_planner_pb2.NearestGraspsRequest | None:
        """Keep only the newest pending request (to send again); the older are superseded."""
        if not self.pending:
            return None
        newest = max(self.pending)
        for seq in [s for s in self.pending if s != newest]:
            self.superseded.add(seq)
            del self.pending[seq]
        entry = self.pending[newest]
        entry.sent_at = time.perf_counter()
        return entry.request

    def deliver(self, resp: grasp_planner_pb2.NearestGraspsResponse) -> Answer | None:
        """The answer for a response, or None when it must not be delivered."""
        now = time.perf_counter()
        entry = self.pending.pop(resp.seq, None)
        if entry is None or resp.seq <= self.last_delivered:
            self.dropped += 1
            return None
        # Responses come in order: anything older still pending was lost with a connection.
        for seq in [s for s in self.pending if s < resp.seq]:
            self.superseded.add(seq)
            del self.pending[seq]
        self.last_delivered = resp.seq
        return answer_from_response(
            resp, entry.world_from_hand, entry.world_from_object, now - entry.sent_at
        )


class StreamState:
    """What the sync and the asyncio nearest-grasps streams both hold: the object and the
    query's k, gripper and rotation weight, the :class:`SeqBook`, the error that ended the
    stream, whether it was closed, the open call and the reconnection count."""

    def __init__(self, object_id: str, k: int, gripper: str, rotation_weight: float) -> None:
        if k < 1:
            raise InvalidInput(f"k must be >= 1, got {k}")
        self.object_id = object_id
        self.k = k
        self.gripper = gripper
        self.rotation_weight = rotation_weight
        self._book = SeqBook()
        self._error: Exception | None = None
        self._closed = False
        self._call: Any = None
        self.reconnects = 0

    def _new_request(
        self, world_from_hand: FloatArray, world_from_object: FloatArray
    ) -> grasp_planner_pb2.NearestGraspsRequest:
        """The stream's next request (a new seq) for two checked poses (4, 4)."""
        return self._book.add(
            self.object_id,
            world_from_hand,
            world_from_object,
            self.k,
            self.gripper,
            self.rotation_weight,
        )

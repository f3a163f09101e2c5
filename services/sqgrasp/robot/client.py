"""Synchronous client of ``superq.v1.GraspPlanner`` for a robot program.

Typical use::

    with GraspPlannerClient("grasps.local:50051") as client:
        object_id = client.ensure_object(mesh_path="chair.obj")
        with client.stream(object_id, k=5) as stream:
            for world_from_hand in robot_hand_poses():        # at the robot's rate
                answer = stream.query(world_from_hand, world_from_object)
                grasps = answer.world_from_grasps              # (k, 4, 4), world frame

``NearestStream`` keeps one bidirectional stream open in a background thread, reconnects with
backoff when the server goes away, and matches every answer to its request by ``seq``.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from collections.abc import Iterable, Iterator
from pathlib import Path
from queue import Queue
from typing import Any

import grpc
import numpy as np
from numpy.typing import ArrayLike, NDArray

from superq.v1 import (
    decomposer_pb2,
    decomposer_pb2_grpc,
    grasp_planner_pb2,
    grasp_planner_pb2_grpc,
)

from ..core.errors import InvalidInput
from .answers import (
    Answer,
    StreamState,
    answer_from_response,
    as_pose,
    nearest_request,
    plan_request,
    upload_request,
)
from .camera import LOCATE_TIMEOUT_S, CameraFrame, Located, locate_request, located_from_response
from .connection import (
    RETRYABLE_CODES,
    ConnectionConfig,
    ServiceUnavailable,
    open_channel,
    typed_error,
)

log = logging.getLogger(__name__)
FloatArray = NDArray[np.float64]

_END = None  # sentinel that ends a request iterator


class Superseded(LookupError):
    """The request was dropped because a newer pose replaced it while the stream reconnected."""


class NearestStream(StreamState):
    """One ``StreamNearestGrasps`` stream, kept open across server restarts.

    Thread-safe: ``submit``/``query`` may be called from the robot's control thread while the
    stream's own thread reads answers.
    """

    def __init__(
        self,
        client: GraspPlannerClient,
        object_id: str,
        k: int = 5,
        gripper: str = "spot",
        rotation_weight: float = 0.0,
        history: int = 256,
    ) -> None:
        super().__init__(object_id, k, gripper, rotation_weight)
        self._client = client
        self._cond = threading.Condition()
        self._outbox: Queue[grasp_planner_pb2.NearestGraspsRequest | None] = Queue()
        self._answers: dict[int, Answer] = {}
        self._order: deque[int] = deque(maxlen=history)
        self._latest: Answer | None = None
        self._thread = threading.Thread(
            target=self._run, name=f"sq-stream-{object_id[:16]}", daemon=True
        )
        self._thread.start()

    # --- robot side -----------------------------------------------------------------------

    def submit(self, world_from_hand: ArrayLike, world_from_object: ArrayLike | None = None) -> int:
        """Send a hand pose (and the object pose) without waiting; returns its ``seq``."""
        hand = as_pose(world_from_hand, "world_from_hand")
        obj = as_pose(world_from_object, "world_from_object")
        with self._cond:
            self._raise_if_failed()
            req = self._new_request(hand, obj)
            self._outbox.put(req)
            return req.seq

    def get(self, seq: int, timeout: float | None = None) -> Answer:
        """The answer to exactly request ``seq``.

        Raises
        ------
        Superseded
            When a newer pose replaced this request during a reconnection.
        TimeoutError
            When no answer came within ``timeout`` (default: the connection's ``timeout_s``).
        """
        timeout = self._client.config.timeout_s if timeout is None else timeout
        deadline = time.monotonic() + timeout
        with self._cond:
            while True:
                if seq in self._answers:
                    return self._answers[seq]
                if seq in self._book.superseded:
                    raise Superseded(f"request seq {seq} was superseded by a newer pose")
                self._raise_if_failed()
                left = deadline - time.monotonic()
                if left <= 0:
                    raise TimeoutError(f"no answer for seq {seq} within {timeout} s")
                self._cond.wait(left)

    def query(
        self,
        world_from_hand: ArrayLike,
        world_from_object: ArrayLike | None = None,
        timeout: float | None = None,
    ) -> Answer:
        """Send a pose and wait for its own answer."""
        return self.get(self.submit(world_from_hand, world_from_object), timeout)

    def latest(self, newer_than: int = 0) -> Answer | None:
        """The most recent answer, if its seq is above ``newer_than``."""
        with self._cond:
            self._raise_if_failed()
            a = self._latest
            return a if a is not None and a.seq > newer_than else None

    def follow(
        self, poses: Iterable[tuple[ArrayLike, ArrayLike | None]], timeout: float | None = None
    ) -> Iterator[Answer]:
        """Stream ``(world_from_hand, world_from_object)`` pairs and yield each one's answer.

        A pose whose request was superseded by a reconnection yields nothing; the next pose's
        answer follows as usual, so the robot always acts on its freshest pose.
        """
        for hand, obj in poses:
            try:
                yield self.query(hand, obj, timeout)
            except Superseded:
                continue

    @property
    def dropped(self) -> int:
        """Responses that arrived but were not delivered (stale or unknown seq)."""
        with self._cond:
            return self._book.dropped

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._outbox.put(_END)
            call = self._call
            self._cond.notify_all()
        if call is not None:
            call.cancel()
        self._thread.join(timeout=5.0)

    def __enter__(self) -> NearestStream:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --- stream thread ----------------------------------------------------------------------

    def _raise_if_failed(self) -> None:
        if self._error is not None:
            raise self._error
        if self._closed:
            raise ServiceUnavailable("stream is closed")

    def _requests(self, outbox: Queue) -> Iterator[grasp_planner_pb2.NearestGraspsRequest]:
        while True:
            req = outbox.get()
            if req is _END:
                return
            yield req

    def _run(self) -> None:
        delays = self._client.config.backoff.delays()
        stub = self._client.planner
        first = True
        while True:
            with self._cond:
                if self._closed:
                    return
                # A fresh outbox per connection; the newest unanswered pose goes out again.
                self._outbox.put(_END)
                self._outbox = Queue()
                if not first:
                    resend = self._book.resend_after_reconnect()
                    if resend is not None:
                        self._outbox.put(resend)
                    self._cond.notify_all()  # waiters on superseded seqs
                outbox = self._outbox
                self._call = call = stub.StreamNearestGrasps(self._requests(outbox))
            first = False
            try:
                for resp in call:
                    with self._cond:
                        ans = self._book.deliver(resp)
                        if ans is None:
                            continue
                        self._store(ans)
                    delays = self._client.config.backoff.delays()  # healthy again: reset
            except grpc.RpcError as err:
                with self._cond:
                    if self._closed:
                        return
                if err.code() not in RETRYABLE_CODES:
                    self._fail(typed_error(err, f"StreamNearestGrasps({self.object_id})"))
                    return
                log.info("stream lost (%s: %s); reconnecting", err.code().name, err.details())
            else:
                with self._cond:
                    if self._closed:
                        return
                log.info("stream ended by the server; reconnecting")
            delay = next(delays, None)
            if delay is None:
                self._fail(
                    ServiceUnavailable(
                        f"grasp service at {self._client.config.address} unreachable after "
                        f"{self._client.config.backoff.max_attempts} attempts"
                    )
                )
                return
            with self._cond:
                self._cond.wait_for(lambda: self._closed, timeout=delay)
                self.reconnects += 1

    def _store(self, ans: Answer) -> None:
        if len(self._order) == self._order.maxlen:
            self._answers.pop(self._order[0], None)
        self._order.append(ans.seq)
        self._answers[ans.seq] = ans
        self._latest = ans
        self._cond.notify_all()

    def _fail(self, err: Exception) -> None:
        with self._cond:
            self._error = err
            self._cond.notify_all()


class GraspPlannerClient:
    """Blocking client: object set-up, unary queries and streams.

    Parameters
    ----------
    address : str, optional
        ``host:port``; overrides ``config.address``.
    config : ConnectionConfig, optional
        TLS, token, deadlines and backoff (default: from the ``SQ_ROBOT_*`` environment).
    """

    def __init__(self, address: str | None = None, config: ConnectionConfig | None = None) -> None:
        self.config = ConnectionConfig.resolve(address, config)
        self.channel = open_channel(self.config)
        self.planner = grasp_planner_pb2_grpc.GraspPlannerStub(self.channel)
        self.decomposer = decomposer_pb2_grpc.DecomposerStub(self.channel)

    def wait_ready(self, timeout: float | None = None) -> None:
        """Block until the channel connects (raises ServiceUnavailable after ``timeout``)."""
        try:
            grpc.channel_ready_future(self.channel).result(
                timeout=self.config.timeout_s if timeout is None else timeout
            )
        except grpc.FutureTimeoutError:
            raise ServiceUnavailable(
                f"grasp service at {self.config.address} not reachable"
            ) from None

    def _unary(self, method: Any, request: Any, what: str, timeout: float | None = None) -> Any:
        """``method(request)`` with the deadline (default: the connection's ``timeout_s``),
        waiting for the channel; a failure as the typed error naming ``what``."""
        deadline = self.config.timeout_s if timeout is None else timeout
        try:
            return method(request, timeout=deadline, wait_for_ready=True)
        except grpc.RpcError as err:
            raise typed_error(err, what) from None

    def upload_mesh(
        self, data: bytes, file_type: str, scale: float = 1.0
    ) -> decomposer_pb2.UploadMeshResponse:
        req = decomposer_pb2.UploadMeshRequest(data=data, format=file_type, scale=scale)
        return self._unary(self.decomposer.UploadMesh, req, "UploadMesh")

    def get_mesh(self, mesh_id: str) -> decomposer_pb2.UploadMeshResponse:
        return self._unary(
            self.decomposer.GetMesh,
            decomposer_pb2.GetMeshRequest(mesh_id=mesh_id),
            f"GetMesh({mesh_id})",
        )

    def plan(self, object_id: str, gripper: str = "spot") -> grasp_planner_pb2.GraspSetSummary:
        req = plan_request(object_id, gripper)
        return self._unary(self.planner.PlanGrasps, req, f"PlanGrasps({object_id})").summary

    def ensure_object(
        self,
        object_id: str | None = None,
        mesh_path: str | Path | None = None,
        mesh_bytes: bytes | None = None,
        file_type: str | None = None,
        scale: float = 1.0,
        gripper: str = "spot",
        up_axis: str = "",
        plan: bool = True,
    ) -> str:
        """Make sure the service knows the object and has its grasps; returns the object id.

        Name an existing ``object_id``, or give a mesh (file or bytes + type) to upload. With
        ``plan`` the validated grasp set is built now (it is cached server-side), so the first
        streamed answer does not pay for planning.
        """
        upload = upload_request(mesh_path, mesh_bytes, file_type, scale, up_axis)
        if upload is not None:
            object_id = (self._unary(self.decomposer.UploadMesh, upload, "UploadMesh")).mesh_id
        if not object_id:
            raise InvalidInput("ensure_object needs an object_id or a mesh")
        if plan:
            self.plan(object_id, gripper)
        else:
            self.get_mesh(object_id)
        return object_id

    def nearest(
        self,
        object_id: str,
        world_from_hand: ArrayLike,
        world_from_object: ArrayLike | None = None,
        k: int = 5,
        gripper: str = "spot",
    ) -> Answer:
        """One unary NearestGrasps query; grasps come back in the world frame."""
        req, hand, obj = nearest_request(object_id, world_from_hand, world_from_object, k, gripper)
        t0 = time.perf_counter()
        resp = self._unary(self.planner.NearestGrasps, req, f"NearestGrasps({object_id})")
        return answer_from_response(resp, hand, obj, time.perf_counter() - t0)

    def locate(
        self,
        object_id: str,
        frame: CameraFrame,
        timeout: float = LOCATE_TIMEOUT_S,
    ) -> Located:
        """The object's pose from one camera frame (``Locate``); FailedPrecondition with the
        service's figures when it finds no reliable pose. The first call on an object makes
        its references on the service (tens of seconds), hence the longer deadline."""
        req = locate_request(object_id, frame)
        t0 = time.perf_counter()
        resp = self._unary(self.planner.Locate, req, f"Locate({object_id})", timeout)
        return located_from_response(resp, time.perf_counter() - t0)

    def stream(
        self, object_id: str, k: int = 5, gripper: str = "spot", rotation_weight: float = 0.0
    ) -> NearestStream:
        return NearestStream(self, object_id, k, gripper, rotation_weight)

    def close(self) -> None:
        self.channel.close()

    def __enter__(self) -> GraspPlannerClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

"""asyncio client of ``superq.v1.GraspPlanner``: the same surface as ``client.py``, awaitable.

Typical use::

    async with AsyncGraspPlannerClient("grasps.local:50051") as client:
        object_id = await client.ensure_object(mesh_path="chair.obj")
        async with client.stream(object_id, k=5) as stream:
            async for answer in stream.follow(hand_and_object_poses()):   # async iterator
                ...

The stream reconnects with backoff when the server goes away; answers are matched to their
requests by ``seq`` through the same ``SeqBook`` as the sync client.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
from collections.abc import AsyncIterable, AsyncIterator
from pathlib import Path
from typing import Any

import grpc
from numpy.typing import ArrayLike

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
from .client import Superseded
from .connection import (
    RETRYABLE_CODES,
    ConnectionConfig,
    ServiceUnavailable,
    open_aio_channel,
    typed_error,
)

log = logging.getLogger(__name__)


class AsyncNearestStream(StreamState):
    """One ``StreamNearestGrasps`` stream on an asyncio loop, kept open across restarts."""

    def __init__(
        self,
        client: AsyncGraspPlannerClient,
        object_id: str,
        k: int = 5,
        gripper: str = "spot",
        rotation_weight: float = 0.0,
    ) -> None:
        super().__init__(object_id, k, gripper, rotation_weight)
        self._client = client
        self._waiters: dict[int, asyncio.Future[Answer]] = {}
        self._connected = asyncio.Event()
        self._task: asyncio.Task[None] | None = None

    async def start(self) -> AsyncNearestStream:
        self._task = asyncio.get_running_loop().create_task(self._run())
        return self

    async def submit(
        self, world_from_hand: ArrayLike, world_from_object: ArrayLike | None = None
    ) -> int:
        """Send a pose without waiting for its answer; returns its ``seq``."""
        if self._error is not None:
            raise self._error
        req = self._new_request(
            as_pose(world_from_hand, "world_from_hand"),
            as_pose(world_from_object, "world_from_object"),
        )
        self._waiters[req.seq] = asyncio.get_running_loop().create_future()
        call = self._call
        if call is not None and self._connected.is_set():
            try:
                await call.write(req)
            except (grpc.RpcError, asyncio.InvalidStateError) as err:
                # The reader notices the broken stream and resends the newest pose.
                log.debug("write failed (%s); left for the reconnect", err)
        return req.seq

    async def get(self, seq: int, timeout: float | None = None) -> Answer:
        """The answer to request ``seq`` (Superseded / TimeoutError as in the sync client)."""
        fut = self._waiters.get(seq)
        if fut is None:
            raise Superseded(f"request seq {seq} is unknown or was superseded")
        timeout = self._client.config.timeout_s if timeout is None else timeout
        try:
            return await asyncio.wait_for(asyncio.shield(fut), timeout)
        except TimeoutError:
            raise TimeoutError(f"no answer for seq {seq} within {timeout} s") from None
        finally:
            if fut.done():
                self._waiters.pop(seq, None)

    async def query(
        self,
        world_from_hand: ArrayLike,
        world_from_object: ArrayLike | None = None,
        timeout: float | None = None,
    ) -> Answer:
        return await self.get(await self.submit(world_from_hand, world_from_object), timeout)

    async def follow(
        self, poses: AsyncIterable[tuple[ArrayLike, ArrayLike | None]], timeout: float | None = None
    ) -> AsyncIterator[Answer]:
        """Yield the answer of each ``(world_from_hand, world_from_object)``; superseded skipped."""
        async for hand, obj in poses:
            try:
                yield await self.query(hand, obj, timeout)
            except Superseded:
                continue

    async def close(self) -> None:
        self._closed = True
        if self._call is not None:
            with contextlib.suppress(grpc.RpcError, asyncio.InvalidStateError):
                await self._call.done_writing()
            self._call.cancel()
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
        self._fail_waiters(ServiceUnavailable("stream is closed"))

    async def __aenter__(self) -> AsyncNearestStream:
        return await self.start()

    async def __aexit__(self, *exc: object) -> None:
        await self.close()

    def _fail_waiters(self, err: Exception) -> None:
        for fut in self._waiters.values():
            if not fut.done():
                fut.set_exception(err)
                fut.exception()  # mark retrieved: a waiter may never come back for it

    def _supersede(self) -> None:
        for seq in list(self._book.superseded):
            fut = self._waiters.pop(seq, None)
            if fut is not None and not fut.done():
                fut.set_exception(Superseded(f"request seq {seq} was superseded by a newer pose"))
                fut.exception()

    async def _run(self) -> None:
        delays = self._client.config.backoff.delays()
        first = True
        while not self._closed:
            call = self._client.planner.StreamNearestGrasps()
            self._call = call
            try:
                if not first:
                    self._book.resend_after_reconnect()
                    self._supersede()
                # Poses submitted while no stream was open: after a reconnect only the newest.
                sent_upto = 0
                for seq in sorted(self._book.pending):
                    await call.write(self._book.pending[seq].request)
                    sent_upto = seq
                first = False
                self._connected.set()
                for seq in sorted(s for s in self._book.pending if s > sent_upto):
                    await call.write(self._book.pending[seq].request)  # came in during the writes
                while True:
                    resp = await call.read()
                    if resp is grpc.aio.EOF:
                        break
                    ans = self._book.deliver(resp)
                    self._supersede()
                    if ans is None:
                        continue
                    fut = self._waiters.get(ans.seq)
                    if fut is not None and not fut.done():
                        fut.set_result(ans)
                    delays = self._client.config.backoff.delays()
            except grpc.RpcError as err:
                if self._closed:
                    return
                if err.code() not in RETRYABLE_CODES:
                    self._error = typed_error(err, f"StreamNearestGrasps({self.object_id})")
                    self._fail_waiters(self._error)
                    return
                log.info("stream lost (%s); reconnecting", err.code().name)
            self._connected.clear()
            first = False
            if self._closed:
                return
            delay = next(delays, None)
            if delay is None:
                self._error = ServiceUnavailable(
                    f"grasp service at {self._client.config.address} unreachable"
                )
                self._fail_waiters(self._error)
                return
            await asyncio.sleep(delay)
            self.reconnects += 1


class AsyncGraspPlannerClient:
    """asyncio twin of ``GraspPlannerClient``."""

    def __init__(self, address: str | None = None, config: ConnectionConfig | None = None) -> None:
        self.config = ConnectionConfig.resolve(address, config)
        self.channel = open_aio_channel(self.config)
        self.planner = grasp_planner_pb2_grpc.GraspPlannerStub(self.channel)
        self.decomposer = decomposer_pb2_grpc.DecomposerStub(self.channel)

    async def _unary(
        self, method: Any, request: Any, what: str, timeout: float | None = None
    ) -> Any:
        """As ``GraspPlannerClient._unary``, awaited."""
        deadline = self.config.timeout_s if timeout is None else timeout
        try:
            return await method(request, timeout=deadline, wait_for_ready=True)
        except grpc.RpcError as err:
            raise typed_error(err, what) from None

    async def upload_mesh(
        self, data: bytes, file_type: str, scale: float = 1.0
    ) -> decomposer_pb2.UploadMeshResponse:
        req = decomposer_pb2.UploadMeshRequest(data=data, format=file_type, scale=scale)
        return await self._unary(self.decomposer.UploadMesh, req, "UploadMesh")

    async def plan(
        self, object_id: str, gripper: str = "spot"
    ) -> grasp_planner_pb2.GraspSetSummary:
        req = plan_request(object_id, gripper)
        return (await self._unary(self.planner.PlanGrasps, req, f"PlanGrasps({object_id})")).summary

    async def ensure_object(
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
        """As ``GraspPlannerClient.ensure_object``."""
        upload = upload_request(mesh_path, mesh_bytes, file_type, scale, up_axis)
        if upload is not None:
            object_id = (
                await self._unary(self.decomposer.UploadMesh, upload, "UploadMesh")
            ).mesh_id
        if not object_id:
            raise InvalidInput("ensure_object needs an object_id or a mesh")
        if plan:
            await self.plan(object_id, gripper)
        else:
            await self._unary(
                self.decomposer.GetMesh, decomposer_pb2.GetMeshRequest(mesh_id=object_id), "GetMesh"
            )
        return object_id

    async def nearest(
        self,
        object_id: str,
        world_from_hand: ArrayLike,
        world_from_object: ArrayLike | None = None,
        k: int = 5,
        gripper: str = "spot",
    ) -> Answer:
        req, hand, obj = nearest_request(object_id, world_from_hand, world_from_object, k, gripper)
        t0 = time.perf_counter()
        resp = await self._unary(self.planner.NearestGrasps, req, f"NearestGrasps({object_id})")
        return answer_from_response(resp, hand, obj, time.perf_counter() - t0)

    async def locate(
        self,
        object_id: str,
        frame: CameraFrame,
        timeout: float = LOCATE_TIMEOUT_S,
    ) -> Located:
        """As ``GraspPlannerClient.locate``: the object's pose from one camera frame, or
        FailedPrecondition with the service's figures. The frame's PNG encoding (tens of ms
        for 640 x 480 with depth) runs in a worker thread, off the event loop."""
        req = await asyncio.to_thread(locate_request, object_id, frame)
        t0 = time.perf_counter()
        resp = await self._unary(self.planner.Locate, req, f"Locate({object_id})", timeout)
        return located_from_response(resp, time.perf_counter() - t0)

    def stream(
        self, object_id: str, k: int = 5, gripper: str = "spot", rotation_weight: float = 0.0
    ) -> AsyncNearestStream:
        """Use as ``async with client.stream(...) as s``."""
        return AsyncNearestStream(self, object_id, k, gripper, rotation_weight)

    async def close(self) -> None:
        await self.channel.close()

    async def __aenter__(self) -> AsyncGraspPlannerClient:
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()

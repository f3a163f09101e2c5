"""gRPC servicers of the three services: thin asyncio adapters from messages to the Engine.

They run on the server's event loop (``grpc.aio``). A method whose body may block (the store,
decoding, inline decompositions and plans) is a plain function run on the bounded blocking
pool by :func:`_in_pool`; only nearest queries on an object whose index is in memory, the
parsing of requests and the writing of answers run on the loop itself.

Errors are mapped at one boundary, :func:`_abort`, through the table in
:mod:`sqgrasp.api.errors`; an admission limit answers RESOURCE_EXHAUSTED naming its setting.
"""

from __future__ import annotations

import asyncio
import functools
import logging
import time
from collections.abc import AsyncIterator, Callable
from typing import TYPE_CHECKING, Any, TypeVar

import grpc

from superq.v1 import (
    common_pb2,
    decomposer_pb2,
    decomposer_pb2_grpc,
    grasp_planner_pb2,
    grasp_planner_pb2_grpc,
    model_builder_pb2,
    model_builder_pb2_grpc,
)

from ..concurrency import Slots
from ..core.errors import InvalidInput
from . import convert
from .admission import AnswerTurns, BlockingPool, ServerLimits, WriteWatch
from .errors import INTERNAL, status_of
from .model_input import images_from_chunks, options_from_proto

if TYPE_CHECKING:
    from .engine_port import EngineAPI

log = logging.getLogger(__name__)

F = TypeVar("F", bound=Callable[..., Any])

# How long a WatchJob stream stays open without a state change before the server ends it;
# clients re-watch. Bounded so an abandoned watch does not hold a stream slot forever.
WATCH_TIMEOUT_S = 600.0
# WatchJob re-reads the job this often (on the blocking pool: one short read per watcher).
WATCH_POLL_S = 0.2


class Runtime:
    """What the servicers of one server share: the engine, the limits, the blocking pool,
    the answer turns (cached queries, in batches on the loop) and the open-stream slots."""

    def __init__(self, engine: EngineAPI, limits: ServerLimits, pool: BlockingPool) -> None:
        self.engine = engine
        self.limits = limits
        self.pool = pool
        self.turns = AnswerTurns()
        self.streams = Slots(
            limits.max_open_streams,
            "open streams (StreamNearestGrasps, WatchJob)",
            "SQ_MAX_OPEN_STREAMS",
        )


async def _abort(context: grpc.aio.ServicerContext, err: BaseException, prefix: str = "") -> None:
    """Abort the RPC with the status the error maps to (raises)."""
    if isinstance(err, grpc.aio.AbortError):
        raise err  # already aborted with its own status
    status = status_of(err)
    if status is INTERNAL:
        log.error("internal error in %s", prefix or "rpc", exc_info=err)
        await context.abort(INTERNAL.grpc_code, f"{prefix}internal error: {type(err).__name__}")
    await context.abort(status.grpc_code, f"{prefix}{err}")


def _pooled(method: F, with_client: bool) -> F:
    @functools.wraps(method)
    async def wrapper(self: Any, request: Any, context: grpc.aio.ServicerContext) -> Any:
        args = (convert.client_of_peer(context.peer()),) if with_client else ()
        try:
            return await self.rt.pool.run(method, self, request, *args)
        except Exception as err:  # noqa: BLE001 - the boundary: anything else is INTERNAL
            await _abort(context, err)

    return wrapper  # type: ignore[return-value]


def _in_pool(method: F) -> F:
    """A unary RPC whose body is a plain (blocking) function: it runs on the blocking pool,
    its typed errors mapped to statuses."""
    return _pooled(method, with_client=False)


def _in_pool_for_client(method: F) -> F:
    """As :func:`_in_pool`, the body also given the caller's address (``client``: what the
    engine's limit on heavy jobs counts by)."""
    return _pooled(method, with_client=True)


class _Servicer:
    def __init__(self, runtime: Runtime) -> None:
        self.rt = runtime
        self.engine = runtime.engine


class _JobsMixin:
    engine: EngineAPI
    rt: Runtime

    @_in_pool
    def GetJob(self, request: common_pb2.GetJobRequest) -> common_pb2.Job:  # noqa: N802
        return convert.job_to_proto(
            self.engine.get_job(convert.require_id(request.job_id, "job_id"))
        )


class DecomposerServicer(_JobsMixin, _Servicer, decomposer_pb2_grpc.DecomposerServicer):
    @_in_pool
    def UploadMesh(
        self, request: decomposer_pb2.UploadMeshRequest
    ) -> decomposer_pb2.UploadMeshResponse:  # noqa: N802
        if not request.data:
            raise InvalidInput("data: required (the mesh file's bytes)")
        if not request.format:
            raise InvalidInput("format: required (obj, ply, stl, off, glb)")
        scale = request.scale if request.scale != 0.0 else 1.0
        to_object = (
            convert.matrix_from_pose(request.object_from_mesh, name="object_from_mesh")
            if request.HasField("object_from_mesh")
            else None
        )
        rec = self.engine.upload_mesh(
            request.data, request.format, scale, request.up_axis or None, to_object
        )
        return convert.mesh_to_proto(rec)

    @_in_pool
    def GetMesh(self, request: decomposer_pb2.GetMeshRequest) -> decomposer_pb2.UploadMeshResponse:  # noqa: N802
        return convert.mesh_to_proto(
            self.engine.get_mesh(convert.require_id(request.mesh_id, "mesh_id"))
        )

    @_in_pool_for_client
    def Decompose(
        self, request: decomposer_pb2.DecomposeRequest, client: str
    ) -> decomposer_pb2.DecomposeResponse:  # noqa: N802
        mesh_id = convert.require_id(request.mesh_id, "mesh_id")
        rec = self.engine.decompose(
            mesh_id,
            resolution=convert.resolution_from_request(request.parameters),
            as_job=request.parameters.as_job,
            client=client,
        )
        return convert.decompose_to_proto(rec)

    @_in_pool
    def GetSuperquadrics(
        self, request: decomposer_pb2.GetSuperquadricsRequest
    ) -> decomposer_pb2.SuperquadricSet:  # noqa: N802
        mesh_id = convert.require_id(request.mesh_id, "mesh_id")
        rec = self.engine.get_superquadrics(
            mesh_id, resolution=convert.resolution_from_request(request.parameters)
        )
        return convert.sqset_to_proto(rec)


class GraspPlannerServicer(_JobsMixin, _Servicer, grasp_planner_pb2_grpc.GraspPlannerServicer):
    @_in_pool_for_client
    def PlanGrasps(
        self, request: grasp_planner_pb2.PlanGraspsRequest, client: str
    ) -> grasp_planner_pb2.PlanGraspsResponse:  # noqa: N802
        object_id = convert.require_id(request.object_id, "object_id")
        gripper = convert.gripper_from_proto(request.gripper)
        rec = self.engine.plan_grasps(object_id, gripper, as_job=request.as_job, client=client)
        return convert.plan_to_proto(rec, include_candidates=request.include_candidates)

    async def _nearest(
        self, request: grasp_planner_pb2.NearestGraspsRequest
    ) -> grasp_planner_pb2.NearestGraspsResponse:
        """One answer: on the loop in its turn when the object's index is in memory, else on
        the pool (which loads it, or plans the grasps first if none are stored)."""
        t0 = time.perf_counter()
        q = convert.NearestQuery(request)
        query = functools.partial(q.ask, self.engine)
        index = self.engine.loaded_index(q.object_id, q.gripper)
        if index is not None:
            result = await self.rt.turns.run(functools.partial(query, index=index))
        else:
            result = await self.rt.pool.run(query)
        msg = grasp_planner_pb2.NearestGraspsResponse(seq=request.seq, object_id=q.object_id)
        convert.fill_nearest(msg, result, q.world_from_object)
        msg.server_seconds = time.perf_counter() - t0
        return msg

    async def NearestGrasps(  # noqa: N802
        self, request: grasp_planner_pb2.NearestGraspsRequest, context: grpc.aio.ServicerContext
    ) -> grasp_planner_pb2.NearestGraspsResponse:
        try:
            return await self._nearest(request)
        except Exception as err:  # noqa: BLE001 - the boundary
            await _abort(context, err)
            raise  # unreachable: abort raises

    @_in_pool
    def Locate(self, request: grasp_planner_pb2.LocateRequest) -> grasp_planner_pb2.LocateResponse:  # noqa: N802
        object_id, frame = convert.locate_input_from_proto(request)
        return convert.locate_to_proto(self.engine.locate(object_id, frame))

    async def StreamNearestGrasps(  # noqa: N802
        self,
        request_iterator: AsyncIterator[grasp_planner_pb2.NearestGraspsRequest],
        context: grpc.aio.ServicerContext,
    ) -> None:
        """One answer per request, in order: one task reads requests into a bounded inbox,
        this one answers them in turn and writes each answer before the next.

        Flow control: the inbox holds ``max_inflight_per_stream`` requests; when it is full
        the reader stops reading, so a client that sends faster than it reads is held back by
        HTTP/2 flow control, and one that reads no answer for ``stream_write_timeout_s``
        loses the stream (RESOURCE_EXHAUSTED). Server memory per stream is bounded either way.
        A bad request ends the stream with its status; the message names the request's seq.
        """
        try:
            with self.rt.streams.take():
                await self._answer_stream(request_iterator, context)
        except Exception as err:  # noqa: BLE001 - the boundary (Overloaded: too many streams)
            await _abort(context, err)

    async def _answer_stream(
        self,
        request_iterator: AsyncIterator[grasp_planner_pb2.NearestGraspsRequest],
        context: grpc.aio.ServicerContext,
    ) -> None:
        limits = self.rt.limits
        inbox: asyncio.Queue[grasp_planner_pb2.NearestGraspsRequest | None] = asyncio.Queue(
            limits.max_inflight_per_stream
        )
        reader = asyncio.create_task(_read_into(request_iterator, inbox))
        loop = asyncio.get_running_loop()
        watch = WriteWatch(loop, limits.stream_write_timeout_s)
        try:
            while (request := await inbox.get()) is not None:  # None: the end of the requests
                try:
                    answer = await self._nearest(request)
                except Exception as err:  # noqa: BLE001 - expected ones map to 4xx codes
                    await _abort(context, err, prefix=f"seq {request.seq}: ")
                watch.since = loop.time()
                try:
                    await context.write(answer)
                except asyncio.CancelledError:
                    if not watch.expired:
                        raise
                    watch.task.uncancel()  # this cancel is the cut-off, answered below
                    await context.abort(
                        grpc.StatusCode.RESOURCE_EXHAUSTED,
                        f"seq {request.seq}: the client read no answer for "
                        f"{limits.stream_write_timeout_s:g} s with {inbox.qsize()} more requests "
                        f"waiting (at most {limits.max_inflight_per_stream}, "
                        "SQ_MAX_INFLIGHT_PER_STREAM; SQ_STREAM_WRITE_TIMEOUT_S): stream ended",
                    )
                watch.since = None
        finally:
            watch.close()
            reader.cancel()


async def _read_into(
    requests: AsyncIterator[grasp_planner_pb2.NearestGraspsRequest],
    inbox: asyncio.Queue[grasp_planner_pb2.NearestGraspsRequest | None],
) -> None:
    """Move a stream's requests into its bounded inbox (waiting while it is full), then None."""
    try:
        async for request in requests:
            await inbox.put(request)
    except Exception:  # noqa: BLE001 - the client went away: the answering side ends too
        log.debug("stream read ended", exc_info=True)
    await inbox.put(None)


class ModelBuilderServicer(_JobsMixin, _Servicer, model_builder_pb2_grpc.ModelBuilderServicer):
    async def BuildModel(  # noqa: N802
        self,
        request_iterator: AsyncIterator[model_builder_pb2.BuildModelChunk],
        context: grpc.aio.ServicerContext,
    ) -> common_pb2.Job:
        try:
            options: model_builder_pb2.BuildOptions | None = None
            chunks: list[model_builder_pb2.ImageChunk] = []
            i = 0
            async for chunk in request_iterator:
                part = chunk.WhichOneof("part")
                if part == "options":
                    if i != 0:
                        raise InvalidInput(
                            f"chunk {i}: options must be the first message of the stream"
                        )
                    options = chunk.options
                elif part == "image":
                    chunks.append(chunk.image)
                else:
                    raise InvalidInput(f"chunk {i}: empty (set options or image)")
                i += 1
            if options is None:
                raise InvalidInput(
                    "options: the first message of the stream must carry the options"
                )
            return await self.rt.pool.run(self._build_model, chunks, options)
        except Exception as err:  # noqa: BLE001 - the boundary
            await _abort(context, err)
            raise  # unreachable: abort raises

    def _build_model(
        self, chunks: list[model_builder_pb2.ImageChunk], options: model_builder_pb2.BuildOptions
    ) -> common_pb2.Job:
        job = self.engine.build_model(images_from_chunks(chunks), options_from_proto(options))
        return convert.job_to_proto(job)

    async def WatchJob(  # noqa: N802
        self, request: common_pb2.GetJobRequest, context: grpc.aio.ServicerContext
    ) -> AsyncIterator[common_pb2.Job]:
        """The job now and on every change until it is done (or WATCH_TIMEOUT_S passes)."""
        try:
            job_id = convert.require_id(request.job_id, "job_id")
            with self.rt.streams.take():
                deadline = time.monotonic() + WATCH_TIMEOUT_S
                last = None
                while True:
                    rec = await self.rt.pool.run(self.engine.get_job, job_id)
                    if rec != last:
                        yield convert.job_to_proto(rec)
                        last = rec
                    if rec.done or time.monotonic() >= deadline:
                        return
                    await asyncio.sleep(WATCH_POLL_S)
        except Exception as err:  # noqa: BLE001 - the boundary
            await _abort(context, err)

"""gRPC servicers of the three services: thin adapters from messages to the Engine.

Errors are mapped at one boundary, :func:`_rpc` (and :func:`_abort` for streams), through
the table in :mod:`sqgrasp.api.errors`.
"""

from __future__ import annotations

import functools
import logging
import time
from collections.abc import Callable, Iterator
from typing import Any, TypeVar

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

from ..core.errors import InvalidInput
from . import convert
from .errors import EXPECTED_ERRORS, INTERNAL, status_of
from .model_input import images_from_chunks, options_from_proto

log = logging.getLogger(__name__)

F = TypeVar("F", bound=Callable[..., Any])

# How long a WatchJob stream stays open without a state change before the server ends it;
# clients re-watch. Bounded so an abandoned watch does not hold a worker thread forever.
WATCH_TIMEOUT_S = 600.0


def _abort(context: grpc.ServicerContext, err: BaseException, prefix: str = "") -> None:
    """Abort the RPC with the status the error maps to (raises)."""
    status = status_of(err)
    if status is INTERNAL:
        log.exception("internal error in %s", prefix or "rpc", exc_info=err)
        context.abort(INTERNAL.grpc_code, f"{prefix}internal error: {type(err).__name__}")
    context.abort(status.grpc_code, f"{prefix}{err}")


def _rpc(method: F) -> F:
    """Map the project's typed errors of a unary (or server-streaming) method to statuses."""

    @functools.wraps(method)
    def wrapper(self: Any, request: Any, context: grpc.ServicerContext) -> Any:
        try:
            return method(self, request, context)
        except EXPECTED_ERRORS as err:
            _abort(context, err)
        except Exception as err:  # noqa: BLE001 - the boundary: anything else is INTERNAL
            _abort(context, err)

    return wrapper  # type: ignore[return-value]


def _rpc_stream(method: F) -> F:
    """As :func:`_rpc` for methods that yield responses."""

    @functools.wraps(method)
    def wrapper(self: Any, request: Any, context: grpc.ServicerContext) -> Iterator[Any]:
        try:
            yield from method(self, request, context)
        except EXPECTED_ERRORS as err:
            _abort(context, err)
        except Exception as err:  # noqa: BLE001 - the boundary
            _abort(context, err)

    return wrapper  # type: ignore[return-value]


class _JobsMixin:
    engine: Any

    @_rpc
    def GetJob(
        self, request: common_pb2.GetJobRequest, context: grpc.ServicerContext
    ) -> common_pb2.Job:  # noqa: N802
        return convert.job_to_proto(
            self.engine.get_job(convert.require_id(request.job_id, "job_id"))
        )


class DecomposerServicer(_JobsMixin, decomposer_pb2_grpc.DecomposerServicer):
    def __init__(self, engine: Any) -> None:
        self.engine = engine

    @_rpc
    def UploadMesh(
        self, request: decomposer_pb2.UploadMeshRequest, context: grpc.ServicerContext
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

    @_rpc
    def GetMesh(
        self, request: decomposer_pb2.GetMeshRequest, context: grpc.ServicerContext
    ) -> decomposer_pb2.UploadMeshResponse:  # noqa: N802
        return convert.mesh_to_proto(
            self.engine.get_mesh(convert.require_id(request.mesh_id, "mesh_id"))
        )

    @_rpc
    def Decompose(
        self, request: decomposer_pb2.DecomposeRequest, context: grpc.ServicerContext
    ) -> decomposer_pb2.DecomposeResponse:  # noqa: N802
        mesh_id = convert.require_id(request.mesh_id, "mesh_id")
        rec = self.engine.decompose(
            mesh_id,
            resolution=convert.resolution_from_request(request.parameters),
            as_job=request.parameters.as_job,
        )
        return convert.decompose_to_proto(rec)

    @_rpc
    def GetSuperquadrics(
        self, request: decomposer_pb2.GetSuperquadricsRequest, context: grpc.ServicerContext
    ) -> decomposer_pb2.SuperquadricSet:  # noqa: N802
        mesh_id = convert.require_id(request.mesh_id, "mesh_id")
        rec = self.engine.get_superquadrics(
            mesh_id, resolution=convert.resolution_from_request(request.parameters)
        )
        return convert.sqset_to_proto(rec)


class GraspPlannerServicer(_JobsMixin, grasp_planner_pb2_grpc.GraspPlannerServicer):
    def __init__(self, engine: Any) -> None:
        self.engine = engine

    @_rpc
    def PlanGrasps(
        self, request: grasp_planner_pb2.PlanGraspsRequest, context: grpc.ServicerContext
    ) -> grasp_planner_pb2.PlanGraspsResponse:  # noqa: N802
        object_id = convert.require_id(request.object_id, "object_id")
        gripper = convert.gripper_from_proto(request.gripper)
        rec = self.engine.plan_grasps(object_id, gripper, as_job=request.as_job)
        return convert.plan_to_proto(rec, include_candidates=request.include_candidates)

    def _answer(
        self, request: grasp_planner_pb2.NearestGraspsRequest
    ) -> grasp_planner_pb2.NearestGraspsResponse:
        t0 = time.perf_counter()
        q = convert.NearestQuery(request)
        result = self.engine.nearest_grasps(
            q.object_id,
            q.object_from_gripper,
            k=q.k,
            gripper=q.gripper,
            rotation_weight=q.rotation_weight,
            pose_checked=True,
        )
        msg = grasp_planner_pb2.NearestGraspsResponse(seq=request.seq, object_id=q.object_id)
        convert.fill_nearest(msg, result, q.world_from_object)
        msg.server_seconds = time.perf_counter() - t0
        return msg

    @_rpc
    def NearestGrasps(
        self, request: grasp_planner_pb2.NearestGraspsRequest, context: grpc.ServicerContext
    ) -> grasp_planner_pb2.NearestGraspsResponse:  # noqa: N802
        return self._answer(request)

    def StreamNearestGrasps(  # noqa: N802
        self,
        request_iterator: Iterator[grasp_planner_pb2.NearestGraspsRequest],
        context: grpc.ServicerContext,
    ) -> Iterator[grasp_planner_pb2.NearestGraspsResponse]:
        """One answer per request, in order (a plain loop: the order is the iteration's).

        A bad request ends the stream with its status; the message names the request's seq.
        """
        for request in request_iterator:
            try:
                yield self._answer(request)
            except Exception as err:  # noqa: BLE001 - the boundary (expected ones map to 4xx codes)
                _abort(context, err, prefix=f"seq {request.seq}: ")


class ModelBuilderServicer(_JobsMixin, model_builder_pb2_grpc.ModelBuilderServicer):
    def __init__(self, engine: Any) -> None:
        self.engine = engine

    def BuildModel(  # noqa: N802
        self,
        request_iterator: Iterator[model_builder_pb2.BuildModelChunk],
        context: grpc.ServicerContext,
    ) -> common_pb2.Job:
        try:
            options: model_builder_pb2.BuildOptions | None = None
            chunks: list[model_builder_pb2.ImageChunk] = []
            for i, chunk in enumerate(request_iterator):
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
            if options is None:
                raise InvalidInput(
                    "options: the first message of the stream must carry the options"
                )
            job = self.engine.build_model(images_from_chunks(chunks), options_from_proto(options))
            return convert.job_to_proto(job)
        except Exception as err:  # noqa: BLE001 - the boundary
            _abort(context, err)
            raise  # unreachable: abort raises

    @_rpc_stream
    def WatchJob(
        self, request: common_pb2.GetJobRequest, context: grpc.ServicerContext
    ) -> Iterator[common_pb2.Job]:  # noqa: N802
        job_id = convert.require_id(request.job_id, "job_id")
        for rec in self.engine.watch_job(job_id, timeout=WATCH_TIMEOUT_S):
            if not context.is_active():
                return
            yield convert.job_to_proto(rec)

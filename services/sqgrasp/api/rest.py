"""The REST app: the same operations as gRPC, JSON = the proto3 JSON mapping of the messages.

Each route validates its body with a strict model generated from the proto
(:mod:`sqgrasp.api.schemas`), parses it into the proto message with ``json_format`` and goes
through the same conversions as the gRPC servicers (:mod:`sqgrasp.api.convert`), so a REST
answer is ``MessageToDict`` of the gRPC answer for the same request.
"""

from __future__ import annotations

import logging
import re
import time
from collections.abc import Sequence
from typing import TYPE_CHECKING, Annotated, Any

from fastapi import APIRouter, FastAPI, Path, Query, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, Response
from google.protobuf.message import Message
from prometheus_client import (
    CONTENT_TYPE_LATEST,
    CollectorRegistry,
    Counter,
    Histogram,
    generate_latest,
)
from pydantic import BaseModel
from starlette.concurrency import run_in_threadpool
from starlette.exceptions import HTTPException as StarletteHTTPException

import sqgrasp
from superq.v1 import common_pb2, decomposer_pb2, grasp_planner_pb2, model_builder_pb2

from ..core.constants import DEFAULT_RESOLUTION, MAX_RESOLUTION, MIN_RESOLUTION
from ..core.errors import InvalidInput, SQGraspError
from ..jobs.records import KINDS as JOB_KINDS
from ..settings import UPLOAD_LIMIT_BYTES
from ..viewer.routes import viewer_router
from . import SERVICES, convert, upload_form
from .auth import install_token_auth
from .body_limit import ASGIApp, BodyLimit, Receive, Scope, Send
from .body_limit import Message as AsgiMessage
from .docs_pages import install_docs
from .errors import INTERNAL, retry_after_s, status_of
from .model_input import images_from_request, options_from_proto
from .schemas import ErrorBody, MeshId, Status, model_for, request_dict

if TYPE_CHECKING:
    from .engine_port import EngineAPI

log = logging.getLogger(__name__)

# --- models (generated from the proto descriptors) ------------------------------------------
MeshOut = model_for(decomposer_pb2.UploadMeshResponse.DESCRIPTOR, request=False)
SuperquadricSetOut = model_for(decomposer_pb2.SuperquadricSet.DESCRIPTOR, request=False)
DecomposeOut = model_for(decomposer_pb2.DecomposeResponse.DESCRIPTOR, request=False)
DecomposeBody = model_for(
    decomposer_pb2.DecomposeParameters.DESCRIPTOR, request=True, name="DecomposeParametersIn"
)
PlanBody = model_for(
    grasp_planner_pb2.PlanGraspsRequest.DESCRIPTOR,
    request=True,
    exclude=("object_id",),
    name="PlanGraspsBody",
)
PlanOut = model_for(grasp_planner_pb2.PlanGraspsResponse.DESCRIPTOR, request=False)
NearestBody = model_for(
    grasp_planner_pb2.NearestGraspsRequest.DESCRIPTOR,
    request=True,
    exclude=("object_id",),
    required=("gripper_pose",),
    name="NearestGraspsBody",
)
NearestOut = model_for(grasp_planner_pb2.NearestGraspsResponse.DESCRIPTOR, request=False)
LocateBody = model_for(
    grasp_planner_pb2.LocateRequest.DESCRIPTOR,
    request=True,
    exclude=("object_id",),
    required=("image", "intrinsics", "world_from_camera"),
    name="LocateBody",
)
LocateOut = model_for(grasp_planner_pb2.LocateResponse.DESCRIPTOR, request=False)
BuildModelBody = model_for(
    model_builder_pb2.BuildModelRequest.DESCRIPTOR, request=True, required=("options", "images")
)
JobOut = model_for(common_pb2.Job.DESCRIPTOR, request=False)

# Path ids, as the store and the job queue spell them (documented in OpenAPI, checked by FastAPI).
ObjectId = Annotated[
    str,
    Path(
        pattern=r"^mesh:sha256:[0-9a-f]{64}$",
        description="the object's mesh id: mesh:sha256:<64 hex>",
    ),
]
JobId = Annotated[
    str,
    Path(
        pattern=rf"^({'|'.join(JOB_KINDS)})-[0-9a-f]{{32}}$",
        description="a job id: <kind>-<32 hex>",
    ),
]

_ERRORS: dict[int | str, dict[str, Any]] = {
    400: {
        "model": ErrorBody,
        "description": "invalid request (INVALID_ARGUMENT): the message names the field, or says "
        "the body is not JSON or not a multipart form",
    },
    401: {
        "model": ErrorBody,
        "description": "no or a wrong bearer token (when the service has one: SQ_API_TOKEN)",
    },
    403: {"model": ErrorBody, "description": "the token lacks this route's scope (build)"},
    404: {"model": ErrorBody, "description": "no such mesh, object or job"},
    409: {"model": ErrorBody, "description": "not in a state to serve this (FAILED_PRECONDITION)"},
    413: {"model": ErrorBody, "description": "over a size limit (RESOURCE_EXHAUSTED)"},
    503: {
        "model": ErrorBody,
        "description": "the artifact store or job broker is unreachable (UNAVAILABLE); "
        "nothing changed, retry after Retry-After seconds",
        "headers": {
            "Retry-After": {"description": "seconds to wait", "schema": {"type": "integer"}}
        },
    },
}
_JOB_ACCEPTED: dict[int | str, dict[str, Any]] = {
    202: {"description": "queued as a job: the body holds `job` (poll GET /v1/jobs/{id})"},
    429: {
        "model": ErrorBody,
        "description": "this client already has its limit of heavy jobs queued or running "
        "(RESOURCE_EXHAUSTED); retry after Retry-After seconds",
        "headers": {
            "Retry-After": {"description": "seconds to wait", "schema": {"type": "integer"}}
        },
    },
}


def _json(msg: Message, status_code: int = 200) -> JSONResponse:
    return JSONResponse(convert.to_json(msg), status_code=status_code)


def _error(
    status: int,
    code: str,
    message: str,
    details: list[dict[str, Any]] | None = None,
    headers: dict[str, str] | None = None,
) -> JSONResponse:
    body: dict[str, Any] = {"error": {"code": code, "message": message}}
    if details is not None:
        body["error"]["details"] = details
    return JSONResponse(body, status_code=status, headers=headers)


def _client(request: Request) -> str:
    """Who is asking, for the per-client limit on heavy jobs: the peer's address."""
    return convert.client_of_peer(request.client.host if request.client else "unknown")


def _parse(body: BaseModel, msg: convert.M, what: str) -> convert.M:
    return convert.from_json(request_dict(body), msg, what=what)


# --- routers -----------------------------------------------------------------------------
def _decomposition_router(engine: EngineAPI) -> APIRouter:
    r = APIRouter(prefix="/v1/meshes", tags=["decomposition"], responses=_ERRORS)

    @r.post(
        "",
        status_code=201,
        response_model=MeshOut,
        summary="Upload a mesh",
        openapi_extra={"requestBody": upload_form.OPENAPI_REQUEST_BODY},
    )
    async def upload_mesh(request: Request) -> Response:
        form = await request.form()
        upload = upload_form.parse(form)
        data = await upload.file.read()
        rec = await run_in_threadpool(
            engine.upload_mesh,
            data,
            upload.file_type,
            upload.scale,
            upload.up_axis,
            upload.object_from_mesh,
        )
        return _json(convert.mesh_to_proto(rec), 201)

    @r.get("/{mesh_id}", response_model=MeshOut, summary="A mesh's id and stats")
    def get_mesh(mesh_id: MeshId) -> Response:
        return _json(convert.mesh_to_proto(engine.get_mesh(mesh_id)))

    @r.post(
        "/{mesh_id}/superquadrics",
        response_model=DecomposeOut,
        responses=_JOB_ACCEPTED,
        summary="Decompose a mesh into superquadrics (inline, or a job for big meshes)",
    )
    def decompose(
        request: Request,
        mesh_id: MeshId,
        body: DecomposeBody | None = None,  # type: ignore[valid-type]
    ) -> Response:
        params = (
            _parse(body, decomposer_pb2.DecomposeParameters(), "body")
            if body
            else decomposer_pb2.DecomposeParameters()
        )
        rec = engine.decompose(
            mesh_id,
            resolution=convert.resolution_from_request(params),
            as_job=params.as_job,
            client=_client(request),
        )
        return _json(convert.decompose_to_proto(rec), 202 if convert.is_job(rec) else 200)

    @r.get(
        "/{mesh_id}/superquadrics",
        response_model=SuperquadricSetOut,
        summary="A computed superquadric set",
    )
    def get_superquadrics(
        mesh_id: MeshId,
        resolution: Annotated[
            int,
            Query(
                ge=0,
                le=MAX_RESOLUTION,
                description=f"SDF samples per axis: 0 (the default, {DEFAULT_RESOLUTION}) or "
                f"{MIN_RESOLUTION}..{MAX_RESOLUTION}",
                # 1..MIN_RESOLUTION - 1 is refused by resolution_from_request (400).
                json_schema_extra={
                    "anyOf": [{"const": 0}, {"minimum": MIN_RESOLUTION}],
                },
            ),
        ] = 0,
    ) -> Response:
        params = decomposer_pb2.DecomposeParameters(resolution=resolution)
        rec = engine.get_superquadrics(mesh_id, resolution=convert.resolution_from_request(params))
        return _json(convert.sqset_to_proto(rec))

    return r


def _grasp_router(engine: EngineAPI) -> APIRouter:
    r = APIRouter(prefix="/v1/objects", tags=["grasp"], responses=_ERRORS)

    @r.post(
        "/{object_id}/grasps",
        response_model=PlanOut,
        responses=_JOB_ACCEPTED,
        summary="Plan and validate grasps for an object (named by its mesh id)",
    )
    def plan_grasps(
        request: Request,
        object_id: ObjectId,
        body: PlanBody | None = None,  # type: ignore[valid-type]
    ) -> Response:
        req = (
            _parse(body, grasp_planner_pb2.PlanGraspsRequest(), "body")
            if body
            else grasp_planner_pb2.PlanGraspsRequest()
        )
        rec = engine.plan_grasps(
            object_id,
            convert.gripper_from_proto(req.gripper),
            as_job=req.as_job,
            client=_client(request),
        )
        msg = convert.plan_to_proto(rec, include_candidates=req.include_candidates)
        return _json(msg, 202 if convert.is_job(rec) else 200)

    @r.post(
        "/{object_id}/grasps:nearest",
        response_model=NearestOut,
        summary="The nearest validated grasps to a gripper pose",
    )
    async def nearest_grasps(object_id: ObjectId, body: NearestBody) -> Response:  # type: ignore[valid-type]
        """On the event loop when the object's index is in memory (a query that never
        blocks: no thread hop, ~0.1 ms), else on a worker thread (store reads, index
        builds, maybe planning), as the gRPC servicer does."""
        t0 = time.perf_counter()
        req = _parse(body, grasp_planner_pb2.NearestGraspsRequest(), "body")
        q = convert.NearestQuery(req, object_id=object_id)
        index = engine.loaded_index(q.object_id, q.gripper)
        if index is not None:
            result = q.ask(engine, index=index)
        else:
            result = await run_in_threadpool(q.ask, engine)
        msg = grasp_planner_pb2.NearestGraspsResponse(seq=req.seq, object_id=q.object_id)
        convert.fill_nearest(msg, result, q.world_from_object)
        msg.server_seconds = time.perf_counter() - t0
        return _json(msg)

    @r.post(
        "/{object_id}:locate",
        response_model=LocateOut,
        summary="The object's world pose from one camera frame (image, intrinsics, camera "
        "pose; optional depth and mask). The first call on an object makes its references "
        "(10-30 s); 409 with the figures when no reliable pose is found",
    )
    def locate(object_id: ObjectId, body: LocateBody) -> Response:  # type: ignore[valid-type]
        req = _parse(body, grasp_planner_pb2.LocateRequest(), "body")
        req.object_id = object_id
        oid, frame = convert.locate_input_from_proto(req)
        return _json(convert.locate_to_proto(engine.locate(oid, frame)))

    return r


def _model_router(engine: EngineAPI) -> APIRouter:
    r = APIRouter(prefix="/v1/models", tags=["model"], responses=_ERRORS)

    @r.post("", status_code=202, response_model=JobOut, summary="Build a model from images (a job)")
    def build_model(body: BuildModelBody) -> Response:  # type: ignore[valid-type]
        req = _parse(body, model_builder_pb2.BuildModelRequest(), "body")
        if not req.HasField("options"):
            raise InvalidInput("options: required")
        job = engine.build_model(images_from_request(req), options_from_proto(req.options))
        return _json(convert.job_to_proto(job), 202)

    return r


def _jobs_router(engine: EngineAPI) -> APIRouter:
    r = APIRouter(prefix="/v1/jobs", tags=["jobs"], responses=_ERRORS)

    @r.get("/{job_id}", response_model=JobOut, summary="A job's state and progress")
    def get_job(job_id: JobId) -> Response:
        return _json(convert.job_to_proto(engine.get_job(job_id)))

    return r


# --- operations: health, readiness, metrics --------------------------------------------------
def _ops_router(engine: EngineAPI, registry: CollectorRegistry) -> APIRouter:
    r = APIRouter(tags=["operations"])

    @r.get("/healthz", response_model=Status, summary="The process is up")
    def healthz() -> dict[str, str]:
        return {"status": "ok"}

    @r.get(
        "/readyz",
        response_model=Status,
        responses={503: {"model": ErrorBody}},
        summary="The artifact store is reachable",
    )
    def readyz() -> Any:
        try:
            ready = bool(engine.ready())
        except Exception:  # noqa: BLE001 - a failing ping means "not ready"
            log.warning("readiness check failed", exc_info=True)
            ready = False
        if ready:
            return {"status": "ready"}
        return _error(
            503, "UNAVAILABLE", "artifact store not reachable", headers={"retry-after": "1"}
        )

    @r.get(
        "/metrics",
        response_class=Response,
        summary="Prometheus metrics",
        responses={200: {"content": {CONTENT_TYPE_LATEST: {}}}},
    )
    def metrics() -> Response:
        return Response(generate_latest(registry), media_type=CONTENT_TYPE_LATEST)

    return r


def _install_metrics(app: FastAPI, registry: CollectorRegistry) -> None:
    requests = Counter(
        "sqgrasp_http_requests",
        "HTTP requests answered",
        ["method", "route", "status"],
        registry=registry,
    )
    latency = Histogram(
        "sqgrasp_http_request_seconds",
        "HTTP request latency",
        ["method", "route"],
        registry=registry,
        buckets=(0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1, 2.5, 5, 10, 30, 60),
    )

    app.add_middleware(_Observe, requests=requests, latency=latency)


class _Observe:
    """ASGI middleware: counts and times every HTTP request by method, route template and
    status. Plain ASGI, not ``@app.middleware("http")``: Starlette's BaseHTTPMiddleware
    runs the app in a task of its own and streams the answer through a memory channel, the
    largest part of a small request's framework cost. As before, a request whose route
    raised an error no handler answers is not counted (the server's error middleware,
    outside this one, answers it)."""

    def __init__(self, app: ASGIApp, requests: Counter, latency: Histogram) -> None:
        self.app, self.requests, self.latency = app, requests, latency

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] == "http":
            await self._observed(scope, receive, send)
        else:  # lifespan, websockets: not requests
            await self.app(scope, receive, send)

    async def _observed(self, scope: Scope, receive: Receive, send: Send) -> None:
        t0 = time.perf_counter()
        status = 500

        async def sent(message: AsgiMessage) -> None:
            nonlocal status
            if message["type"] == "http.response.start":
                status = int(message["status"])
            await send(message)

        await self.app(scope, receive, sent)
        # The route template (the router put it in the scope), not the raw path: ids must
        # not explode the label set.
        name = getattr(scope.get("route"), "path", "unmatched")
        method = scope["method"]
        self.latency.labels(method, name).observe(time.perf_counter() - t0)
        self.requests.labels(method, name, str(status)).inc()


_FIELD_PART = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
_CAMEL_HUMP = re.compile(r"(?<=[a-z0-9])(?=[A-Z])")


def field_name(loc: Sequence[Any]) -> str:
    """A validation error's location as the proto names the field, as gRPC's messages do:
    ``("body", "gripperPose", "orientation")`` -> ``gripper_pose.orientation``, list indices
    as ``images[2]``; the request part (body, query, path) and pydantic's union-branch tags
    (``literal[0]``, ``constrained-int``) left out."""
    out = ""
    for i, part in enumerate(loc):
        if isinstance(part, int):
            out += f"[{part}]"
        elif i == 0 and part in ("body", "query", "path", "header", "cookie"):
            continue
        elif _FIELD_PART.match(str(part)):
            name = _CAMEL_HUMP.sub("_", str(part)).lower()
            out += f".{name}" if out else name
    return out or str(loc[0] if loc else "body")


def _install_error_handlers(app: FastAPI) -> None:
    @app.exception_handler(SQGraspError)
    async def domain_error(_request: Request, err: SQGraspError) -> JSONResponse:
        # Handled here (not by the catch-all below, which Starlette re-raises to the server),
        # so the keep-alive connection stays usable after a 4xx or a 503.
        status = status_of(err)
        wait = retry_after_s(err)
        headers = None if wait is None else {"retry-after": str(wait)}
        return _error(status.http_status, status.name, str(err), headers=headers)

    @app.exception_handler(RequestValidationError)
    async def validation_error(_request: Request, err: RequestValidationError) -> JSONResponse:
        details = [
            {
                "field": field_name(e.get("loc", ())),
                "message": e.get("msg", ""),
                "type": e.get("type", ""),
            }
            for e in err.errors()
        ]
        # A union's branches each report (resolution: "should be 0", "should be >= 8"): one
        # line per field, its reasons joined by "or".
        reasons: dict[str, list[str]] = {}
        for d in details:
            reasons.setdefault(d["field"], []).append(d["message"])
        summary = (
            "; ".join(f"{f}: {' or '.join(dict.fromkeys(m))}" for f, m in list(reasons.items())[:5])
            or "invalid request"
        )
        return _error(400, "INVALID_ARGUMENT", summary, details)

    @app.exception_handler(StarletteHTTPException)
    async def http_error(_request: Request, err: StarletteHTTPException) -> JSONResponse:
        codes = {404: "NOT_FOUND", 405: "UNIMPLEMENTED", 413: "RESOURCE_EXHAUSTED"}
        return _error(
            err.status_code,
            codes.get(err.status_code, "INVALID_ARGUMENT" if err.status_code < 500 else "INTERNAL"),
            str(err.detail),
            # Starlette's own headers (a 405's Allow, which RFC 9110 requires) are kept.
            headers=dict(err.headers) if err.headers else None,
        )

    @app.exception_handler(Exception)
    async def internal_error(_request: Request, err: Exception) -> JSONResponse:
        log.exception("internal error", exc_info=err)
        return _error(INTERNAL.http_status, INTERNAL.name, f"internal error: {type(err).__name__}")


def _install_openapi(app: FastAPI, models: Sequence[type[BaseModel]]) -> None:
    """app.openapi() as FastAPI makes it, plus the component schemas of ``models``: a
    request body written by hand (the upload form) refers to them, and FastAPI adds only the
    models its routes' signatures name."""
    base = app.openapi

    def openapi() -> dict[str, Any]:
        if app.openapi_schema is None:
            schema = base()
            components = schema.setdefault("components", {}).setdefault("schemas", {})
            for model in models:
                js = model.model_json_schema(ref_template="#/components/schemas/{model}")
                for name, sub in js.pop("$defs", {}).items():
                    components.setdefault(name, sub)
                components.setdefault(model.__name__, js)
        return app.openapi_schema  # type: ignore[return-value]

    app.openapi = openapi  # type: ignore[method-assign]


def create_app(
    engine: EngineAPI,
    services: Sequence[str] = SERVICES,
    registry: CollectorRegistry | None = None,
    token: str | None = None,
    query_token: str | None = None,
) -> FastAPI:
    """The REST app for ``services`` over ``engine``.

    Parameters
    ----------
    engine : the Engine every route calls.
    services : any of ``("decomposition", "grasp", "model")``; job and operations routes are
        always there.
    registry : the prometheus registry /metrics exports (share it with the gRPC server to
        export its metrics too); default a new one.
    token : when set, every route but health, readiness, metrics and docs needs
        ``Authorization: Bearer <token>`` (:mod:`sqgrasp.api.auth`); ``query_token`` grants
        the query scope only.
    """
    unknown = [s for s in services if s not in SERVICES]
    if unknown or not services:
        raise InvalidInput(
            f"services must be a non-empty subset of {SERVICES}, got {list(services)}"
        )
    app = FastAPI(
        title="SuperQ-GRASP",
        version=sqgrasp.__version__,
        description="Mesh -> superquadrics -> validated grasps for large objects. JSON bodies are the "
        "proto3 JSON mapping of the superq.v1 messages (camelCase; snake_case accepted).\n\n"
        "**Units and frames.** Metres and radians everywhere (no field is in degrees). "
        "A pose `a_from_b` is `{position: {x, y, z}, orientation: {w, x, y, z}}`: position in "
        "metres, orientation a unit quaternion with the scalar `w` first, as named fields. A "
        "quaternion whose norm is more than 1e-3 off 1 (a ROS-order x, y, z, w one read as "
        "w, x, y, z, say), an unset or zero orientation included, is refused (400) naming the "
        "field with a hint about the order; the API never rescales one silently. The object frame is the "
        "uploaded mesh after its `scale`, `up_axis` turn and `object_from_mesh`, z up. Grasp "
        "frame: origin at the palm centre, +x approach, z the jaw closing axis. Counts are JSON "
        "numbers.",
        docs_url=None,
        redoc_url=None,
    )
    install_docs(app)
    _install_openapi(app, upload_form.REFERENCED_MODELS)
    registry = registry if registry is not None else CollectorRegistry()
    _install_error_handlers(app)
    _install_metrics(app, registry)
    if token is not None:
        # Installed after the metrics: runs before them, so refused calls are not counted.
        install_token_auth(app, token, query_token)
    app.include_router(_ops_router(engine, registry))
    builders = {
        "decomposition": _decomposition_router,
        "grasp": _grasp_router,
        "model": _model_router,
    }
    for name in services:
        app.include_router(builders[name](engine))
    app.include_router(_jobs_router(engine))
    app.include_router(viewer_router(engine))
    # Added last, so it runs first: an oversized body is refused before anything reads it.
    app.add_middleware(BodyLimit, limit_for=body_limit)
    app.state.engine = engine
    return app


# A mesh upload may carry a file as large as the mesh intake takes, plus the multipart
# framing (settings.UPLOAD_LIMIT_BYTES, gRPC's message limit too); every other body is JSON
# (model building's base64 images are the largest).
UPLOAD_BODY_LIMIT = UPLOAD_LIMIT_BYTES
JSON_BODY_LIMIT = 64 * 1024 * 1024


def body_limit(path: str) -> int:
    """The request-body limit (bytes) of a path."""
    return UPLOAD_BODY_LIMIT if path == "/v1/meshes" else JSON_BODY_LIMIT

"""REST routes of the viewer: the page, its script, an object's mesh for display, and the
live feed of the gripper poses clients query with.

The page reads everything else through the public REST API (superquadrics, grasp
candidates, jobs), so it shows exactly what any client gets. The page and the script are
static and hold no data; the geometry and live routes are API calls like any other (they
need the bearer token when the server has one; the page asks for it, and reads the live
feed with fetch rather than EventSource so that it can send the header).
"""

from __future__ import annotations

import json
from collections.abc import AsyncIterator
from pathlib import Path as FilePath
from typing import Annotated, Any

from fastapi import APIRouter, Query, Request
from fastapi.responses import FileResponse, JSONResponse, StreamingResponse
from starlette.concurrency import run_in_threadpool

from superq.v1 import common_pb2, grasp_planner_pb2

from ..api import convert
from ..api.schemas import ErrorBody, MeshId
from .live import LiveQuery
from .scene import MAX_DISPLAY_FACES, display_mesh

#: How long the live route waits for a query before it sends an SSE comment (keeps proxies
#: and the page's reader from timing out, and lets the route notice a closed page).
LIVE_KEEPALIVE_S = 10.0


def live_event(q: LiveQuery) -> str:
    """One server-sent event: the gripper pose (object frame) and its nearest grasps, as the
    proto3 JSON of a NearestGraspsResponse plus ``gripperPose``."""
    msg = grasp_planner_pb2.NearestGraspsResponse(seq=q.seq % 2**32, object_id=q.object_id)
    convert.fill_nearest(msg, q.result, None)
    body = convert.to_json(msg)
    body["gripperPose"] = convert.to_json(
        convert.fill_pose(common_pb2.Pose(), q.object_from_gripper)
    )
    return f"id: {q.seq}\nevent: query\ndata: {json.dumps(body)}\n\n"


STATIC = FilePath(__file__).resolve().parent / "static"


def viewer_router(engine: Any) -> APIRouter:
    r = APIRouter(tags=["viewer"])

    @r.get(
        "/viewer", response_class=FileResponse, summary="The 3-D viewer (open ?object=<mesh id>)"
    )
    def page() -> FileResponse:
        return FileResponse(STATIC / "viewer.html", media_type="text/html")

    @r.get("/viewer/viewer.js", response_class=FileResponse, include_in_schema=False)
    def script() -> FileResponse:
        return FileResponse(STATIC / "viewer.js", media_type="text/javascript")

    @r.get(
        "/viewer/meshes/{mesh_id}/geometry",
        summary="A mesh's vertices and faces for display",
        responses={
            404: {"model": ErrorBody, "description": "no such mesh"},
            422: {
                "model": ErrorBody,
                "description": "invalid request: the message names the field",
            },
        },
    )
    async def geometry(
        mesh_id: MeshId, max_faces: Annotated[int, Query(ge=100, le=MAX_DISPLAY_FACES)] = 50_000
    ) -> JSONResponse:
        def build() -> dict[str, Any]:
            mesh = engine.load_mesh(mesh_id)
            v, f, decimated = display_mesh(mesh, max_faces)
            return {
                "mesh_id": mesh_id,
                "vertices": v.ravel().round(6).tolist(),
                "faces": f.ravel().tolist(),
                "faces_in_mesh": int(len(mesh.faces)),
                "decimated": decimated,
            }

        return JSONResponse(await run_in_threadpool(build))

    @r.get(
        "/viewer/objects/{mesh_id}/live",
        summary="Server-sent events: each gripper pose an object is queried with, and its answer",
        description="One `query` event per answered nearest-grasps call on this server (REST or "
        "gRPC, unary or streamed): `data` is the NearestGraspsResponse JSON (object frame) with "
        "`gripperPose` (object_from_gripper: metres, unit quaternion w x y z). A reader slower "
        "than the stream gets the newest answer only. The latest answer is sent on connect.",
        response_class=StreamingResponse,
        # Not in the OpenAPI schema: an endless stream, which schema-driven clients and
        # fuzzers would wait on for ever (the README documents it).
        include_in_schema=False,
    )
    async def live(mesh_id: MeshId, request: Request) -> StreamingResponse:
        feed = engine.live

        async def events() -> AsyncIterator[str]:
            last = 0
            q = feed.latest(mesh_id)
            while not await request.is_disconnected():
                if q is not None:
                    last = q.seq
                    yield live_event(q)
                else:
                    yield ": waiting for a query\n\n"
                q = await run_in_threadpool(feed.wait, mesh_id, last, LIVE_KEEPALIVE_S)

        return StreamingResponse(
            events(), media_type="text/event-stream", headers={"cache-control": "no-store"}
        )

    return r

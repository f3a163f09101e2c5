"""REST routes of the viewer: the page, its scripts and the three.js files it imports, an
object's mesh for display, and the live feed of the gripper poses clients query with.

three.js comes from the npm registry at set-up (package-lock.json; ``npm ci`` then
``npm run build`` copy it into ``static/vendor/``, which is git-ignored and shipped as package
data), and is served from this origin: the page needs no network. Without those files the
page answers 503 with a page that says how to install them.

The page reads everything else through the public REST API (superquadrics, grasp
candidates, jobs), so it shows exactly what any client gets. The page and the script are
static and hold no data; the geometry and live routes are API calls like any other (they
need the bearer token when the server has one; the page asks for it, and reads the live
feed with fetch rather than EventSource so that it can send the header).
"""

from __future__ import annotations

import html
import json
import logging
from collections.abc import AsyncIterator
from pathlib import Path as FilePath
from typing import Annotated, Any

from fastapi import APIRouter, HTTPException, Query, Request
from fastapi.responses import FileResponse, HTMLResponse, JSONResponse, Response, StreamingResponse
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
#: The page's own scripts (ES modules), by URL name under /viewer/.
PAGE_SCRIPTS = ("viewer.js", "geometry.mjs")
#: What scripts/build_viewer_assets.mjs puts in ``static/vendor/``: the three.js modules the
#: page imports (through its import map), their licence, and the manifest (version, sha256).
VENDOR_FILES = ("three.module.js", "three.core.js", "OrbitControls.js", "three.LICENSE.txt")
SETUP_HINT = (
    "run scripts/bootstrap.sh (or make setup; scripts/viewer_assets.sh alone does this step) in "
    "the repository: it installs three.js from the npm registry with `npm ci` "
    "(package-lock.json) and copies it into the package with `npm run build`"
)
log = logging.getLogger(__name__)


def missing_assets(static: FilePath) -> list[str]:
    """The vendor files (names under ``static/vendor/``) that are not there."""
    return [n for n in (*VENDOR_FILES, "manifest.json") if not (static / "vendor" / n).is_file()]


def assets_missing_page(static: FilePath, missing: list[str]) -> str:
    """The page /viewer answers (503) when three.js is not installed."""
    where = html.escape(str(static / "vendor"))
    names = ", ".join(html.escape(n) for n in missing)
    return (
        "<!doctype html><html lang='en'><head><meta charset='utf-8'>"
        "<title>SuperQ-GRASP viewer: not installed</title></head><body "
        "style='font: 15px system-ui, sans-serif; margin: 2em; max-width: 46em'>"
        "<h1>The viewer's three.js files are not installed</h1>"
        f"<p>Missing from <code>{where}</code>: {names}.</p>"
        f"<p>To install them, {html.escape(SETUP_HINT)}, then reload this page (no server "
        "restart needed). The REST and gRPC APIs work without them.</p></body></html>"
    )


def viewer_router(engine: Any, static: FilePath | None = None) -> APIRouter:
    """The viewer's routes; ``static``: the folder of its files, STATIC (read at this call,
    so tests can point it elsewhere) when None."""
    static = STATIC if static is None else static
    r = APIRouter(tags=["viewer"])
    if missing_assets(static):  # said once at start-up as well as on the page
        log.warning("viewer: three.js is not installed in %s; %s", static / "vendor", SETUP_HINT)

    @r.get(
        "/viewer",
        response_class=FileResponse,
        summary="The 3-D viewer (open ?object=<mesh id>)",
        responses={
            503: {"description": "three.js is not installed: a page says how to install it"}
        },
    )
    def page() -> Response:
        missing = missing_assets(static)
        if missing:
            return HTMLResponse(assets_missing_page(static, missing), status_code=503)
        return FileResponse(static / "viewer.html", media_type="text/html")

    @r.get("/viewer/{name}", response_class=FileResponse, include_in_schema=False)
    def script(name: str) -> Response:
        if name not in PAGE_SCRIPTS:
            raise _not_found(f"no viewer script {name!r}")
        return FileResponse(static / name, media_type="text/javascript")

    @r.get("/viewer/vendor/{name}", response_class=FileResponse, include_in_schema=False)
    def vendor(name: str) -> Response:
        if name not in (*VENDOR_FILES, "manifest.json"):
            raise _not_found(f"no vendor file {name!r}")
        path = static / "vendor" / name
        if not path.is_file():
            raise _not_found(f"{name} is not installed: {SETUP_HINT}")
        kind = "text/javascript" if name.endswith(".js") else None
        return FileResponse(path, media_type=kind)

    @r.get(
        "/viewer/meshes/{mesh_id}/geometry",
        summary="A mesh's vertices and faces for display",
        responses={
            404: {"model": ErrorBody, "description": "no such mesh"},
            400: {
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


def _not_found(message: str) -> HTTPException:
    """A 404 (the app's error handler gives it the ErrorBody shape)."""
    return HTTPException(status_code=404, detail=message)

"""REST routes of the viewer: the page, its script, and an object's mesh for display.

The page reads everything else through the public REST API (superquadrics, grasp
candidates, jobs), so it shows exactly what any client gets. The page and the script are
static and hold no data; the geometry route is an API call like any other (it needs the
bearer token when the server has one; the page asks for it).
"""

from __future__ import annotations

from pathlib import Path as FilePath
from typing import Annotated, Any

from fastapi import APIRouter, Query
from fastapi.responses import FileResponse, JSONResponse
from starlette.concurrency import run_in_threadpool

from ..api.schemas import ErrorBody, MeshId
from .scene import MAX_DISPLAY_FACES, display_mesh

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

    return r

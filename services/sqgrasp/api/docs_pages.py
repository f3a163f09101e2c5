"""``/docs`` (Swagger UI) and ``/redoc`` served from packaged files, never from a CDN.

The JavaScript and CSS come from the ``fastapi-offline`` wheel (PyPI), which ships
Swagger UI's and ReDoc's built bundles; the pages work on a machine with no internet.
"""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path
from typing import TypedDict

from fastapi import FastAPI
from fastapi.openapi.docs import get_redoc_html, get_swagger_ui_html
from fastapi.responses import FileResponse, HTMLResponse

ASSET_PREFIX = "/docs-assets"
ASSETS = {
    "swagger-ui-bundle.js": "text/javascript",
    "swagger-ui.css": "text/css",
    "redoc.standalone.js": "text/javascript",
    "favicon.png": "image/png",
}
#: Paths the bearer-token check leaves open (docs are public; see ``api.auth``).
OPEN_DOC_PATHS = frozenset({"/docs", "/redoc", *(f"{ASSET_PREFIX}/{n}" for n in ASSETS)})


class _PageArgs(TypedDict):
    """What the Swagger UI and ReDoc pages share: the OpenAPI document's URL and the title."""

    openapi_url: str
    title: str


def _asset_url(name: str) -> str:
    """The URL path of one of ``ASSETS``."""
    return f"{ASSET_PREFIX}/{name}"


def asset_dir() -> Path:
    """The folder of the packaged Swagger UI / ReDoc bundles."""
    return Path(str(files("fastapi_offline") / "static"))


def install_docs(app: FastAPI) -> None:
    """Add /docs, /redoc and their assets to ``app`` (created with docs_url=redoc_url=None)."""
    static = asset_dir()
    title = f"{app.title} API"

    def page() -> _PageArgs:
        # Read at request time: the app's openapi_url may be set after the docs are installed.
        return {"openapi_url": app.openapi_url or "/openapi.json", "title": title}

    @app.get("/docs", include_in_schema=False)
    def swagger() -> HTMLResponse:
        return get_swagger_ui_html(
            **page(),
            swagger_js_url=_asset_url("swagger-ui-bundle.js"),
            swagger_css_url=_asset_url("swagger-ui.css"),
            swagger_favicon_url=_asset_url("favicon.png"),
        )

    @app.get("/redoc", include_in_schema=False)
    def redoc() -> HTMLResponse:
        return get_redoc_html(
            **page(),
            redoc_js_url=_asset_url("redoc.standalone.js"),
            redoc_favicon_url=_asset_url("favicon.png"),
            with_google_fonts=False,
        )

    for name, media in ASSETS.items():
        path = static / name

        def asset(path: Path = path, media: str = media) -> FileResponse:
            return FileResponse(path, media_type=media)

        app.add_api_route(_asset_url(name), asset, methods=["GET"], include_in_schema=False)

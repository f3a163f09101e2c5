"""Bearer-token authentication for the gRPC services and the REST app.

With ``SQ_API_TOKEN`` set, every call must carry ``authorization: Bearer <token>`` (gRPC
metadata or HTTP header); the robot client sends it from ``SQ_ROBOT_TOKEN``. Health,
readiness, reflection, metrics, the API docs and the viewer's static page stay open: load balancers, orchestrators and
Prometheus probe them without credentials, and they reveal nothing about stored objects.
Tokens are compared in constant time. The settings refuse a token without TLS (a token over
plaintext leaks), so a token-protected deployment also serves gRPC and HTTPS with
``SQ_TLS_CERT_FILE`` / ``SQ_TLS_KEY_FILE``.
"""

from __future__ import annotations

import hmac
from collections.abc import Awaitable, Callable
from typing import Any

import grpc
from fastapi import FastAPI, Request
from fastapi.responses import JSONResponse, Response

from .docs_pages import OPEN_DOC_PATHS

# gRPC methods anyone may call: health checks and server reflection.
OPEN_GRPC_PREFIXES = ("/grpc.health.v1.Health/", "/grpc.reflection.")
# REST paths anyone may call.
# The viewer's page and script are static and hold no data (the page sends the token on its calls).
OPEN_PATHS = frozenset(
    {
        "/healthz",
        "/readyz",
        "/metrics",
        "/openapi.json",
        "/docs/oauth2-redirect",
        "/viewer",
        "/viewer/viewer.js",
        *OPEN_DOC_PATHS,
    }
)
_CHALLENGE = {"www-authenticate": 'Bearer realm="sqgrasp"'}


def bearer_matches(header: str | None, token: str) -> bool:
    """Is ``header`` (an ``authorization`` value) ``Bearer <token>``? Constant-time."""
    if not header:
        return False
    scheme, _, value = header.partition(" ")
    return scheme.lower() == "bearer" and hmac.compare_digest(
        value.strip().encode(), token.encode()
    )


class TokenInterceptor(grpc.aio.ServerInterceptor):
    """Rejects calls without the right bearer token with UNAUTHENTICATED (health and
    reflection excepted)."""

    def __init__(self, token: str) -> None:
        self._token = token

        async def deny(request: Any, context: grpc.aio.ServicerContext) -> Any:
            await context.abort(
                grpc.StatusCode.UNAUTHENTICATED,
                "missing or wrong bearer token (authorization metadata)",
            )

        self._deny_unary = grpc.unary_unary_rpc_method_handler(deny)
        self._deny_stream = grpc.stream_stream_rpc_method_handler(deny)
        self._deny_unary_stream = grpc.unary_stream_rpc_method_handler(deny)
        self._deny_stream_unary = grpc.stream_unary_rpc_method_handler(deny)

    async def intercept_service(
        self, continuation: Callable[[Any], Awaitable[Any]], details: Any
    ) -> Any:
        handler = await continuation(details)
        if handler is None or details.method.startswith(OPEN_GRPC_PREFIXES):
            return handler  # unknown methods get grpc's UNIMPLEMENTED
        if bearer_matches(
            dict(details.invocation_metadata or ()).get("authorization"), self._token
        ):
            return handler
        if handler.request_streaming and handler.response_streaming:
            return self._deny_stream
        if handler.request_streaming:
            return self._deny_stream_unary
        if handler.response_streaming:
            return self._deny_unary_stream
        return self._deny_unary


def install_token_auth(app: FastAPI, token: str) -> None:
    """HTTP middleware: 401 with the API's error body unless the bearer token is right."""

    @app.middleware("http")
    async def _require_token(
        request: Request, call_next: Callable[[Request], Awaitable[Response]]
    ) -> Response:
        if request.url.path in OPEN_PATHS or bearer_matches(
            request.headers.get("authorization"), token
        ):
            return await call_next(request)
        body = {
            "error": {
                "code": "UNAUTHENTICATED",
                "message": "missing or wrong bearer token (Authorization header)",
            }
        }
        return JSONResponse(body, status_code=401, headers=_CHALLENGE)

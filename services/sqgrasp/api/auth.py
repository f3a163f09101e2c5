"""Bearer-token authentication for the gRPC services and the REST app.

With ``SQ_API_TOKEN`` set, every call must carry ``authorization: Bearer <token>`` (gRPC
metadata or HTTP header); the robot client sends it from ``SQ_ROBOT_TOKEN``. Health,
readiness, reflection, metrics, the API docs and the viewer's static page stay open: load balancers, orchestrators and
Prometheus probe them without credentials, and they reveal nothing about stored objects.
Two scopes: ``query`` (every read, NearestGrasps, StreamNearestGrasps: what a robot needs)
and ``build`` (upload, decompose, plan, build models: what writes the store, and costs CPU).
``SQ_API_TOKEN`` grants both; ``SQ_API_QUERY_TOKEN``, when set, grants ``query`` only, and a
build call made with it is refused PERMISSION_DENIED / 403. Messages never echo a token.
Tokens are compared in constant time. The settings refuse a token without TLS (a token over
plaintext leaks), so a token-protected deployment also serves gRPC and HTTPS with
``SQ_TLS_CERT_FILE`` / ``SQ_TLS_KEY_FILE``.
"""

from __future__ import annotations

import hmac
from collections.abc import Awaitable, Callable

import grpc
from fastapi import FastAPI, Request
from fastapi.responses import JSONResponse, Response
from google.protobuf.message import Message

from .body_limit import ASGIApp, Receive, Scope, Send
from .docs_pages import OPEN_DOC_PATHS

#: What a grpc.aio server interceptor is handed: resolves a call to its method handler (None:
#: no such method). The metrics interceptor takes it too.
Continuation = Callable[[grpc.HandlerCallDetails], Awaitable[grpc.RpcMethodHandler | None]]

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

QUERY, BUILD = "query", "build"
# gRPC methods (by their last path segment) that need the build scope; everything else a
# token may call is a query.
BUILD_RPCS = frozenset({"UploadMesh", "Decompose", "PlanGrasps", "BuildModel"})
# REST: POSTs write or compute, except the nearest query; every GET is a read.
QUERY_POST_SUFFIX = "/grasps:nearest"
_DENIED = "this token grants the query scope only; {what} needs the build scope (SQ_API_TOKEN)"


def rpc_scope(method: str) -> str:
    """The scope a gRPC method (``/superq.v1.Decomposer/UploadMesh``) needs."""
    return BUILD if method.rsplit("/", 1)[-1] in BUILD_RPCS else QUERY


def http_scope(method: str, path: str) -> str:
    """The scope a REST call needs."""
    if method in ("GET", "HEAD", "OPTIONS") or path.endswith(QUERY_POST_SUFFIX):
        return QUERY
    return BUILD


class Tokens:
    """The configured tokens: ``token`` (both scopes) and optionally ``query_token``."""

    def __init__(self, token: str, query_token: str | None = None) -> None:
        self.token = token
        self.query_token = query_token

    def scopes(self, header: str | None) -> frozenset[str] | None:
        """The scopes an ``authorization`` header grants; None if it carries no valid token."""
        if bearer_matches(header, self.token):
            return frozenset({QUERY, BUILD})
        if self.query_token is not None and bearer_matches(header, self.query_token):
            return frozenset({QUERY})
        return None


def bearer_matches(header: str | None, token: str) -> bool:
    """Is ``header`` (an ``authorization`` value) ``Bearer <token>``? Constant-time."""
    if not header:
        return False
    scheme, _, value = header.partition(" ")
    return scheme.lower() == "bearer" and hmac.compare_digest(
        value.strip().encode(), token.encode()
    )


def _denying(code: grpc.StatusCode, message: str) -> dict[tuple[bool, bool], grpc.RpcMethodHandler]:
    """Handlers of each streaming shape that abort with ``code``."""

    async def deny(request: Message, context: grpc.aio.ServicerContext) -> None:
        await context.abort(code, message)

    return {
        (False, False): grpc.unary_unary_rpc_method_handler(deny),
        (True, True): grpc.stream_stream_rpc_method_handler(deny),
        (False, True): grpc.unary_stream_rpc_method_handler(deny),
        (True, False): grpc.stream_unary_rpc_method_handler(deny),
    }


class TokenInterceptor(grpc.aio.ServerInterceptor):
    """Rejects calls without a valid bearer token with UNAUTHENTICATED, and build calls made
    with the query token with PERMISSION_DENIED (health and reflection excepted)."""

    def __init__(self, token: str, query_token: str | None = None) -> None:
        self._tokens = Tokens(token, query_token)
        self._unauthenticated = _denying(
            grpc.StatusCode.UNAUTHENTICATED,
            "missing or wrong bearer token (authorization metadata)",
        )
        self._denied = _denying(grpc.StatusCode.PERMISSION_DENIED, _DENIED.format(what="this call"))

    async def intercept_service(
        self, continuation: Continuation, details: grpc.HandlerCallDetails
    ) -> grpc.RpcMethodHandler | None:
        handler = await continuation(details)
        if handler is None or details.method.startswith(OPEN_GRPC_PREFIXES):
            return handler  # unknown methods get grpc's UNIMPLEMENTED
        scopes = self._tokens.scopes(dict(details.invocation_metadata or ()).get("authorization"))
        if scopes is not None and rpc_scope(details.method) in scopes:
            return handler
        deny = self._unauthenticated if scopes is None else self._denied
        return deny[(handler.request_streaming, handler.response_streaming)]


def install_token_auth(app: FastAPI, token: str, query_token: str | None = None) -> None:
    """HTTP middleware: 401 with the API's error body unless a bearer token is right, 403
    for a build route called with the query token."""
    app.add_middleware(_TokenAuth, tokens=Tokens(token, query_token))


class _TokenAuth:
    """The ASGI middleware of :func:`install_token_auth`. Plain ASGI, not
    ``@app.middleware("http")``, whose BaseHTTPMiddleware ran every request in a task of its
    own and streamed its answer through a memory channel."""

    def __init__(self, app: ASGIApp, tokens: Tokens) -> None:
        self.app, self.tokens = app, tokens

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        refusal = self._refusal(Request(scope)) if scope["type"] == "http" else None
        await (self.app if refusal is None else refusal)(scope, receive, send)

    def _refusal(self, request: Request) -> Response | None:
        """The 401 or 403 answer to a request, or None when it may go on."""
        path = request.url.path
        if path in OPEN_PATHS:
            return None
        scopes = self.tokens.scopes(request.headers.get("authorization"))
        if scopes is not None and http_scope(request.method, path) in scopes:
            return None
        if scopes is None:
            body = {
                "error": {
                    "code": "UNAUTHENTICATED",
                    "message": "missing or wrong bearer token (Authorization header)",
                }
            }
            return JSONResponse(body, status_code=401, headers=_CHALLENGE)
        what = f"{request.method} {path}"
        body = {"error": {"code": "PERMISSION_DENIED", "message": _DENIED.format(what=what)}}
        return JSONResponse(body, status_code=403)

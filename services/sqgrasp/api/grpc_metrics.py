"""Prometheus metrics of the gRPC side, exported on the REST app's ``/metrics``.

``sqgrasp serve`` builds one ``CollectorRegistry`` and hands it to both the gRPC server
(this interceptor) and the REST app, so one scrape shows both protocols:

- ``sqgrasp_grpc_requests_total{method, code}``: finished RPCs by status code;
- ``sqgrasp_grpc_request_seconds{method}``: RPC duration (a stream counts once, whole);
- ``sqgrasp_grpc_stream_messages_total{method}``: responses sent on server streams (for
  StreamNearestGrasps: the answers).
"""

from __future__ import annotations

import inspect
import time
from collections.abc import Callable
from typing import Any

import grpc
from google.protobuf.message import Message
from prometheus_client import CollectorRegistry, Counter, Histogram

from .auth import Continuation

_BUCKETS = (
    0.0005,
    0.001,
    0.0025,
    0.005,
    0.01,
    0.025,
    0.05,
    0.1,
    0.25,
    0.5,
    1,
    2.5,
    5,
    10,
    30,
    60,
    300,
)


def _code(context: grpc.aio.ServicerContext, failed: bool) -> str:
    code = context.code() if hasattr(context, "code") else None
    if isinstance(code, int) and not isinstance(code, grpc.StatusCode):
        code = _BY_VALUE.get(code)
    if code is None or code == grpc.StatusCode.OK:
        return "UNKNOWN" if failed else "OK"
    return str(code.name)


_BY_VALUE = {c.value[0]: c for c in grpc.StatusCode}


class _CountingContext:
    """The servicer context of a stream handler that writes its answers with
    ``context.write``: counts each write, passes everything else through."""

    def __init__(self, context: grpc.aio.ServicerContext, sent: Counter) -> None:
        self._context = context
        self._sent = sent

    async def write(self, message: Message) -> None:
        await self._context.write(message)
        self._sent.inc()

    def __getattr__(self, name: str) -> Any:
        return getattr(self._context, name)


class MetricsInterceptor(grpc.aio.ServerInterceptor):
    """Counts and times every RPC of the (asyncio) server it is installed on."""

    def __init__(self, registry: CollectorRegistry) -> None:
        self.requests = Counter(
            "sqgrasp_grpc_requests", "gRPC calls finished", ["method", "code"], registry=registry
        )
        self.seconds = Histogram(
            "sqgrasp_grpc_request_seconds",
            "gRPC call duration",
            ["method"],
            registry=registry,
            buckets=_BUCKETS,
        )
        self.messages = Counter(
            "sqgrasp_grpc_stream_messages",
            "responses sent on server streams",
            ["method"],
            registry=registry,
        )

    def _finish(
        self, method: str, context: grpc.aio.ServicerContext, t0: float, failed: bool
    ) -> None:
        self.seconds.labels(method).observe(time.perf_counter() - t0)
        self.requests.labels(method, _code(context, failed)).inc()

    def _unary(self, method: str, behaviour: Callable[..., Any]) -> Callable[..., Any]:
        async def call(request: Any, context: grpc.aio.ServicerContext) -> Any:
            t0, failed = time.perf_counter(), True
            try:
                out = await behaviour(request, context)
                failed = False
                return out
            finally:
                self._finish(method, context, t0, failed)

        return call

    def _streaming(self, method: str, behaviour: Callable[..., Any]) -> Callable[..., Any]:
        sent = self.messages.labels(method)
        if inspect.isasyncgenfunction(behaviour):

            async def generate(request: Any, context: grpc.aio.ServicerContext) -> Any:
                t0, failed = time.perf_counter(), True
                try:
                    async for response in behaviour(request, context):
                        sent.inc()
                        yield response
                    failed = False
                finally:
                    self._finish(method, context, t0, failed)

            return generate

        async def write(request: Any, context: grpc.aio.ServicerContext) -> None:
            t0, failed = time.perf_counter(), True
            try:
                await behaviour(request, _CountingContext(context, sent))
                failed = False
            finally:
                self._finish(method, context, t0, failed)

        return write

    async def intercept_service(
        self, continuation: Continuation, handler_call_details: grpc.HandlerCallDetails
    ) -> grpc.RpcMethodHandler | None:
        handler = await continuation(handler_call_details)
        if handler is None:
            return None
        method = handler_call_details.method
        kw = {
            "request_deserializer": handler.request_deserializer,
            "response_serializer": handler.response_serializer,
        }
        if handler.unary_unary:
            return grpc.unary_unary_rpc_method_handler(
                self._unary(method, handler.unary_unary), **kw
            )
        if handler.stream_unary:
            return grpc.stream_unary_rpc_method_handler(
                self._unary(method, handler.stream_unary), **kw
            )
        if handler.unary_stream:
            return grpc.unary_stream_rpc_method_handler(
                self._streaming(method, handler.unary_stream), **kw
            )
        return grpc.stream_stream_rpc_method_handler(
            self._streaming(method, handler.stream_stream), **kw
        )

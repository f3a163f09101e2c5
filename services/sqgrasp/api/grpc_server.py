"""The gRPC server: the chosen services, the standard health service and reflection.

Health is real: a service reports SERVING only while ``engine.ready()`` (the store answers a
ping). Readiness is re-checked on each health Check/Watch (at most once a second), so a
load balancer sees the store going away, and everything turns NOT_SERVING for good when
:func:`stop_server` begins a graceful shutdown.
"""

from __future__ import annotations

import logging
import threading
import time
import weakref
from collections.abc import Sequence
from concurrent import futures
from typing import Any

import grpc
from grpc_health.v1 import health, health_pb2, health_pb2_grpc
from grpc_reflection.v1alpha import reflection

from superq.v1 import (
    decomposer_pb2,
    decomposer_pb2_grpc,
    grasp_planner_pb2,
    grasp_planner_pb2_grpc,
    model_builder_pb2,
    model_builder_pb2_grpc,
)

from ..core.errors import InvalidInput
from . import SERVICES
from .auth import TokenInterceptor
from .grpc_metrics import MetricsInterceptor
from .grpc_servicers import DecomposerServicer, GraspPlannerServicer, ModelBuilderServicer

log = logging.getLogger(__name__)

# service name -> (full proto name, servicer class, add-to-server function)
_REGISTRY: dict[str, tuple[str, Any, Any]] = {
    "decomposition": (
        decomposer_pb2.DESCRIPTOR.services_by_name["Decomposer"].full_name,
        DecomposerServicer,
        decomposer_pb2_grpc.add_DecomposerServicer_to_server,
    ),
    "grasp": (
        grasp_planner_pb2.DESCRIPTOR.services_by_name["GraspPlanner"].full_name,
        GraspPlannerServicer,
        grasp_planner_pb2_grpc.add_GraspPlannerServicer_to_server,
    ),
    "model": (
        model_builder_pb2.DESCRIPTOR.services_by_name["ModelBuilder"].full_name,
        ModelBuilderServicer,
        model_builder_pb2_grpc.add_ModelBuilderServicer_to_server,
    ),
}

# A mesh upload is one message: allow what the store accepts (the engine enforces its limit).
DEFAULT_MAX_MESSAGE_BYTES = 256 * 1024 * 1024
# Each open stream holds a worker thread; 10 robot streams plus unary traffic fit easily.
DEFAULT_MAX_WORKERS = 32
READINESS_TTL_S = 1.0

_HEALTH: weakref.WeakKeyDictionary[Any, ReadinessHealth] = weakref.WeakKeyDictionary()


class ReadinessHealth(health.HealthServicer):
    """grpc.health.v1 over ``engine.ready()`` for the overall server ("") and each service."""

    def __init__(self, engine: Any, service_names: Sequence[str]) -> None:
        super().__init__()
        self._engine = engine
        self._names = ("", *service_names)
        self._checked_at = -float("inf")
        self._refresh_lock = threading.Lock()
        self.refresh(force=True)

    def refresh(self, force: bool = False) -> bool:
        """Ask the engine whether it is ready and publish the answer; returns it."""
        with self._refresh_lock:
            now = time.monotonic()
            if not force and now - self._checked_at < READINESS_TTL_S:
                return self._ready
            try:
                ready = bool(self._engine.ready())
            except Exception:  # noqa: BLE001 - a failing ping means "not ready", never a crash
                log.warning("readiness check failed", exc_info=True)
                ready = False
            self._checked_at, self._ready = now, ready
        status = (
            health_pb2.HealthCheckResponse.SERVING
            if ready
            else health_pb2.HealthCheckResponse.NOT_SERVING
        )
        for name in self._names:
            self.set(name, status)
        return ready

    def Check(self, request: Any, context: Any) -> Any:  # noqa: N802
        self.refresh()
        return super().Check(request, context)

    def Watch(self, request: Any, context: Any, send_response_callback: Any = None) -> Any:  # noqa: N802
        self.refresh()
        return super().Watch(request, context, send_response_callback)


def create_server(
    engine: Any,
    addr: str = "127.0.0.1:0",
    services: Sequence[str] = SERVICES,
    *,
    max_workers: int = DEFAULT_MAX_WORKERS,
    max_message_bytes: int = DEFAULT_MAX_MESSAGE_BYTES,
    registry: Any = None,
    token: str | None = None,
    tls: tuple[bytes, bytes] | None = None,
) -> tuple[grpc.Server, int]:
    """Build and start a gRPC server for ``services`` over ``engine``.

    Parameters
    ----------
    engine : the Engine every servicer calls.
    addr : "host:port"; port 0 picks a free one.
    services : any of ``("decomposition", "grasp", "model")``.
    registry : a prometheus ``CollectorRegistry`` to record RPC metrics in (the one the REST
        app's /metrics exports); None records none.
    token : when set, every call but health and reflection needs ``authorization: Bearer
        <token>`` (:mod:`sqgrasp.api.auth`).
    tls : (certificate chain, private key) PEM bytes: serve TLS instead of plaintext.

    Returns
    -------
    (server, port) : the started server and the port it is bound to. Stop it with
    :func:`stop_server` so health turns NOT_SERVING before in-flight calls drain.
    """
    unknown = [s for s in services if s not in _REGISTRY]
    if unknown or not services:
        raise InvalidInput(
            f"services must be a non-empty subset of {SERVICES}, got {list(services)}"
        )
    interceptors: list[grpc.ServerInterceptor] = (
        [] if registry is None else [MetricsInterceptor(registry)]
    )
    if token is not None:
        interceptors.append(TokenInterceptor(token))
    server = grpc.server(
        futures.ThreadPoolExecutor(max_workers=max_workers, thread_name_prefix="grpc"),
        interceptors=interceptors,
        options=[
            ("grpc.max_receive_message_length", max_message_bytes),
            ("grpc.max_send_message_length", max_message_bytes),
            # Two servers must never share a port by accident (tests bind port 0 in parallel).
            ("grpc.so_reuseport", 0),
        ],
    )
    full_names = []
    for name in services:
        full_name, servicer_cls, add = _REGISTRY[name]
        add(servicer_cls(engine), server)
        full_names.append(full_name)
    health_servicer = ReadinessHealth(engine, full_names)
    health_pb2_grpc.add_HealthServicer_to_server(health_servicer, server)
    reflection.enable_server_reflection(
        (
            *full_names,
            health_pb2.DESCRIPTOR.services_by_name["Health"].full_name,
            reflection.SERVICE_NAME,
        ),
        server,
    )
    if tls is None:
        port = server.add_insecure_port(addr)
    else:
        port = server.add_secure_port(addr, grpc.ssl_server_credentials([(tls[1], tls[0])]))
    if port == 0:
        raise RuntimeError(f"gRPC server could not bind {addr}")
    server.start()
    _HEALTH[server] = health_servicer
    log.info("gRPC serving %s on port %d", ", ".join(full_names), port)
    return server, port


def begin_shutdown(server: grpc.Server) -> None:
    """Turn every health status NOT_SERVING for good (the first step of a shutdown)."""
    health_servicer = _HEALTH.get(server)
    if health_servicer is not None:
        health_servicer.enter_graceful_shutdown()


def stop_server(server: grpc.Server, grace: float = 5.0) -> None:
    """Graceful shutdown: health NOT_SERVING, refuse new calls, let running ones finish."""
    begin_shutdown(server)
    _HEALTH.pop(server, None)
    server.stop(grace).wait(grace + 1.0)

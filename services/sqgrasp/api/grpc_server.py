"""The gRPC server: the chosen services, the standard health service and reflection.

It is a ``grpc.aio`` server on its own asyncio event loop, in one daemon thread of the
process: an open stream is a coroutine, not a thread, so thousands of idle streams cost
memory only and never starve health checks or other calls. Blocking work goes to a bounded
thread pool (:mod:`sqgrasp.api.admission`), so the loop itself only parses, ranks cached
queries and writes answers. :func:`create_server` returns a handle that synchronous code
(``sqgrasp serve``, the tests) starts and stops without touching asyncio.

Health is real: a service reports SERVING only while ``engine.ready()`` (the store answers
a ping); ``sqgrasp serve`` warms the replica (kernels, preloaded objects) before it binds.
Readiness is probed in the background twice a second, on a thread of its own, and a check
answers the last published status at once (a slow store never delays it, nor blocks the
loop), so a load balancer sees the store going away within a second; everything turns
NOT_SERVING for good when :func:`stop_server` begins a graceful shutdown.
"""

from __future__ import annotations

import asyncio
import logging
import threading
from collections.abc import Coroutine, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from typing import TYPE_CHECKING, Any, TypeVar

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
from ..settings import UPLOAD_LIMIT_BYTES
from . import SERVICES
from .admission import BlockingPool, ServerLimits
from .auth import TokenInterceptor
from .grpc_metrics import MetricsInterceptor
from .grpc_servicers import (
    DecomposerServicer,
    GraspPlannerServicer,
    ModelBuilderServicer,
    Runtime,
)

if TYPE_CHECKING:
    from prometheus_client import CollectorRegistry

    from .engine_port import EngineAPI

log = logging.getLogger(__name__)

T = TypeVar("T")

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

# A mesh upload is one message: the same limit as REST's upload body (settings).
DEFAULT_MAX_MESSAGE_BYTES = UPLOAD_LIMIT_BYTES
# Readiness is probed this often in the background; a status is at most this old (plus one
# probe) when a check reads it.
READINESS_TTL_S = 1.0
START_TIMEOUT_S = 30.0
# Accept the robot client's keepalive pings (robot/connection.py: every 10 s, also while a
# long call such as an object's first Locate or PlanGrasps sends no data). gRPC's default
# allows one every 5 min and answers more with GOAWAY "too_many_pings", failing the call.
KEEPALIVE_OPTIONS = (
    ("grpc.http2.min_ping_interval_without_data_ms", 5_000),
    ("grpc.keepalive_permit_without_calls", 1),
)


class ReadinessHealth(health.aio.HealthServicer):
    """grpc.health.v1 over ``engine.ready()`` for the server ("") and each service.

    A task on the server's loop probes ``engine.ready()`` on ``probe_pool`` twice per
    READINESS_TTL_S and publishes the answer; Check and Watch only read the published
    status, so a check never waits for the store (nor queues behind a slow ping).
    """

    def __init__(
        self,
        engine: EngineAPI,
        service_names: Sequence[str],
        probe_pool: ThreadPoolExecutor,
    ) -> None:
        super().__init__()
        self._engine = engine
        self._names = ("", *service_names)
        self._pool = probe_pool
        self._task: asyncio.Task[None] | None = None

    def _ask(self) -> bool:
        try:
            return bool(self._engine.ready())
        except Exception:  # noqa: BLE001 - a failing ping means "not ready", never a crash
            log.warning("readiness check failed", exc_info=True)
            return False

    async def refresh(self) -> bool:
        """Probe readiness once and publish it; returns it."""
        ready = await asyncio.get_running_loop().run_in_executor(self._pool, self._ask)
        status = (
            health_pb2.HealthCheckResponse.SERVING
            if ready
            else health_pb2.HealthCheckResponse.NOT_SERVING
        )
        for name in self._names:
            await self.set(name, status)
        return ready

    async def start(self) -> None:
        """Publish the first answer, then keep probing in the background."""
        await self.refresh()
        self._task = asyncio.get_running_loop().create_task(self._probe_forever())

    async def _probe_forever(self) -> None:
        while True:
            await asyncio.sleep(READINESS_TTL_S / 2)
            await self.refresh()

    async def enter_graceful_shutdown(self) -> None:
        if self._task is not None:
            self._task.cancel()
        await super().enter_graceful_shutdown()


class GrpcServer:
    """A started ``grpc.aio`` server and the loop thread it runs on.

    Attributes: ``port`` (bound), ``runtime`` (what the servicers share: the engine, the
    limits, the blocking pool, the open-stream slots).
    """

    def __init__(self) -> None:
        self.loop = asyncio.new_event_loop()
        self._thread = threading.Thread(
            target=self._run_loop, name="sqgrasp-grpc-loop", daemon=True
        )
        self.server: grpc.aio.Server | None = None
        self.health: ReadinessHealth | None = None
        self.runtime: Runtime | None = None
        self.port = 0
        self._probe_pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="sqgrasp-probe")
        self._stopped = False
        self._thread.start()

    def _run_loop(self) -> None:
        asyncio.set_event_loop(self.loop)
        self.loop.run_forever()

    def call(self, coro: Coroutine[Any, Any, T], timeout: float | None = None) -> T:
        """Run ``coro`` on the server's loop from another thread and wait for its result."""
        fut: Future[T] = asyncio.run_coroutine_threadsafe(coro, self.loop)
        return fut.result(timeout)

    def begin_shutdown(self) -> None:
        """Every health status NOT_SERVING for good (the first step of a shutdown)."""
        if self.health is not None and not self._stopped:
            self.call(self.health.enter_graceful_shutdown(), timeout=5.0)

    def stop(self, grace: float = 5.0) -> None:
        """Graceful shutdown: health NOT_SERVING, refuse new calls, let running ones finish
        for ``grace`` seconds, then end the loop thread."""
        if self._stopped:
            return
        self.begin_shutdown()
        self._stopped = True
        if self.server is not None:
            try:
                self.call(self.server.stop(grace), timeout=grace + 5.0)
            except Exception:  # noqa: BLE001 - shutting down anyway
                log.warning("gRPC server did not stop cleanly", exc_info=True)
        if self.runtime is not None:
            self.runtime.pool.shutdown()
            self.loop.call_soon_threadsafe(self.runtime.turns.close)
        self._probe_pool.shutdown(wait=False, cancel_futures=True)
        self.loop.call_soon_threadsafe(self.loop.stop)
        self._thread.join(timeout=5.0)


def create_server(
    engine: EngineAPI,
    addr: str = "127.0.0.1:0",
    services: Sequence[str] = SERVICES,
    *,
    max_message_bytes: int = DEFAULT_MAX_MESSAGE_BYTES,
    registry: CollectorRegistry | None = None,
    token: str | None = None,
    query_token: str | None = None,
    tls: tuple[bytes, bytes] | None = None,
    limits: ServerLimits | None = None,
) -> tuple[GrpcServer, int]:
    """Build and start a gRPC server for ``services`` over ``engine``.

    Parameters
    ----------
    engine : the Engine every servicer calls.
    addr : "host:port"; port 0 picks a free one.
    services : any of ``("decomposition", "grasp", "model")``.
    registry : a prometheus ``CollectorRegistry`` to record RPC metrics in (the one the REST
        app's /metrics exports); None records none.
    token : when set, every call but health and reflection needs ``authorization: Bearer
        <token>`` (:mod:`sqgrasp.api.auth`); ``query_token`` grants the query scope only.
    tls : (certificate chain, private key) PEM bytes: serve TLS instead of plaintext.
    limits : admission and flow-control limits; default ``ServerLimits()``.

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
    handle = GrpcServer()
    try:
        handle.call(
            _start(
                handle,
                engine,
                addr,
                services,
                max_message_bytes,
                registry,
                (token, query_token),
                tls,
                limits,
            ),
            timeout=START_TIMEOUT_S,
        )
    except BaseException:
        handle.stop(grace=0.0)
        raise
    return handle, handle.port


async def _start(
    handle: GrpcServer,
    engine: EngineAPI,
    addr: str,
    services: Sequence[str],
    max_message_bytes: int,
    registry: CollectorRegistry | None,
    tokens: tuple[str | None, str | None],
    tls: tuple[bytes, bytes] | None,
    limits: ServerLimits | None,
) -> None:
    token, query_token = tokens
    interceptors: list[grpc.aio.ServerInterceptor] = (
        [] if registry is None else [MetricsInterceptor(registry)]
    )
    if token is not None:
        interceptors.append(TokenInterceptor(token, query_token))
    server = grpc.aio.server(
        interceptors=interceptors,
        options=[
            ("grpc.max_receive_message_length", max_message_bytes),
            ("grpc.max_send_message_length", max_message_bytes),
            # Two servers must never share a port by accident (tests bind port 0 in parallel).
            ("grpc.so_reuseport", 0),
            *KEEPALIVE_OPTIONS,
        ],
    )
    limits = limits or ServerLimits()
    runtime = Runtime(engine, limits, BlockingPool(limits.blocking_threads))
    full_names = []
    for name in services:
        full_name, servicer_cls, add = _REGISTRY[name]
        add(servicer_cls(runtime), server)
        full_names.append(full_name)
    health_servicer = ReadinessHealth(engine, full_names, handle._probe_pool)  # noqa: SLF001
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
    await server.start()
    handle.server, handle.health, handle.runtime, handle.port = (
        server,
        health_servicer,
        runtime,
        port,
    )
    await health_servicer.start()
    log.info("gRPC serving %s on port %d", ", ".join(full_names), port)


def begin_shutdown(server: GrpcServer) -> None:
    """Turn every health status NOT_SERVING for good (the first step of a shutdown)."""
    server.begin_shutdown()


def stop_server(server: GrpcServer, grace: float = 5.0) -> None:
    """Graceful shutdown: health NOT_SERVING, refuse new calls, let running ones finish."""
    server.stop(grace)

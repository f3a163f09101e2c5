"""``sqgrasp serve``: the gRPC server and the REST app of one or all services, in one process.

Shutdown is graceful: on SIGTERM/SIGINT gRPC health turns NOT_SERVING at once (load
balancers stop sending), uvicorn stops accepting and finishes in-flight requests, then the
gRPC server stops with a grace period so running calls and streams complete.

A replica warms up in two steps: before its ports open it loads the nearest-query kernels
and the ``--preload`` objects' indexes (health cannot say SERVING before a query is fast);
then, in the background once gRPC health says SERVING, the indexes of the ``SQ_WARM_RECENT``
grasp sets most recently used on its store (by any replica: ``store.base`` records uses).
``/metrics`` says what was warmed (``sqgrasp_query_index_loads_total{cause}``,
``sqgrasp_warm_recent_objects``, ``sqgrasp_warm_recent_done``).
"""

from __future__ import annotations

import contextlib
import logging
import signal
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from types import FrameType
from typing import TYPE_CHECKING

import uvicorn
from prometheus_client import CollectorRegistry
from prometheus_client.core import CounterMetricFamily, GaugeMetricFamily, Metric
from prometheus_client.registry import Collector

from ..settings import redact_url
from . import SERVICES
from .admission import ServerLimits
from .grpc_server import begin_shutdown, create_server, stop_server
from .rest import create_app

if TYPE_CHECKING:
    from ..settings import Settings
    from .engine_port import EngineAPI

log = logging.getLogger(__name__)

DEFAULT_GRACE_S = 5.0


class _Uvicorn(uvicorn.Server):
    """uvicorn that tells us when a stop signal arrives and does not re-raise it on exit
    (the base class does, which would kill the process before gRPC has drained)."""

    def __init__(self, config: uvicorn.Config, on_signal: Callable[[], None]) -> None:
        super().__init__(config)
        self._on_signal = on_signal

    @contextlib.contextmanager
    def capture_signals(self) -> Iterator[None]:
        if threading.current_thread() is not threading.main_thread():
            yield
            return
        originals = {
            sig: signal.signal(sig, self._handle) for sig in (signal.SIGINT, signal.SIGTERM)
        }
        try:
            yield
        finally:
            for sig, handler in originals.items():
                signal.signal(sig, handler)

    def _handle(self, sig: int, frame: FrameType | None) -> None:
        log.info("signal %s: shutting down", signal.Signals(sig).name)
        self._on_signal()
        self.handle_exit(sig, frame)


def warm_replica(engine: EngineAPI, services: Sequence[str], preload: Sequence[str] = ()) -> None:
    """What a replica does before it serves: load the nearest-query kernels, then the query
    indexes of ``preload``."""
    from ..core import warmup

    t0 = time.perf_counter()
    # The query kernels only: a nearest answer takes ~0.1 ms, so loading them (~0.05-0.5 s)
    # on the first request would be most of its time. A decomposition takes seconds; its
    # kernels load on the first one (and all of them are compiled at set-up).
    if "grasp" in services:
        warmup.load_query_kernels()
    for object_id in preload:
        engine.warm_index(object_id)
    log.info("warm in %.2f s (%d objects preloaded)", time.perf_counter() - t0, len(preload))


class RecentWarmer:
    """Loads the query indexes of the ``n`` most recently used grasp sets on a daemon thread
    (``Engine.warm_recent``). ``done`` is set when the start-up warm has finished (or failed:
    an unreachable store is logged, the replica serves on cold); ``warmed`` lists the mesh
    ids it loaded.

    Then, every ``poll_s`` seconds (0: never), it reads the recently used list again and
    loads what it does not hold yet: an object another replica began to use after this one
    started is warm here within ``poll_s``, before its first query on this replica. Objects
    already in memory cost a look-up each (a re-check against the store at most once a
    second); ``later`` lists the mesh ids first loaded by these looks."""

    def __init__(self, engine: EngineAPI, n: int, poll_s: float = 0.0) -> None:
        self._engine = engine
        self.n = max(0, int(n))
        self.poll_s = max(0.0, float(poll_s))
        self.warmed: list[str] = []
        self.later: list[str] = []
        self.seconds = 0.0
        self.done = threading.Event()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="sqgrasp-warm", daemon=True)

    def start(self) -> RecentWarmer:
        if self.n == 0:
            self.done.set()
        else:
            self._thread.start()
        return self

    def stop(self, timeout: float = 5.0) -> None:
        """End the looks (before the engine closes)."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout)

    def _run(self) -> None:
        t0 = time.perf_counter()
        try:
            self.warmed = self._engine.warm_recent(self.n)
        except Exception:  # noqa: BLE001 - a hint only: the replica serves cold instead
            log.warning("warming the recently used objects failed", exc_info=True)
        finally:
            self.seconds = time.perf_counter() - t0
            self.done.set()
        log.info(
            "warmed %d recently used objects in %.2f s: %s",
            len(self.warmed),
            self.seconds,
            ", ".join(self.warmed) or "none in the store",
        )
        held = set(self.warmed)
        while self.poll_s > 0 and not self._stop.wait(self.poll_s):
            try:
                new = [m for m in self._engine.warm_recent(self.n) if m not in held]
            except Exception:  # noqa: BLE001 - the next look tries again
                log.warning("looking for newly used objects to warm failed", exc_info=True)
                continue
            if new:
                held.update(new)
                self.later.extend(new)
                log.info("warmed %d newly used objects: %s", len(new), ", ".join(new))


class WarmCollector(Collector):
    """The warm-up on ``/metrics``: index builds by cause, and the background warm's state."""

    def __init__(self, engine: EngineAPI, warmer: RecentWarmer) -> None:
        self._engine, self._warmer = engine, warmer

    def collect(self) -> Iterable[Metric]:
        loads = CounterMetricFamily(
            "sqgrasp_query_index_loads",
            "query indexes built, by cause: query (a request found none in memory), "
            "preload (--preload), recent (warmed as recently used)",
            labels=["cause"],
        )
        for cause, count in sorted(dict(self._engine.index_loads).items()):
            loads.add_metric([cause], count)
        yield loads
        yield GaugeMetricFamily(
            "sqgrasp_warm_recent_objects",
            "recently used objects whose indexes the start-up warm loaded",
            value=len(self._warmer.warmed),
        )
        yield GaugeMetricFamily(
            "sqgrasp_warm_recent_done",
            "1 once the background warm of recently used objects has finished",
            value=1.0 if self._warmer.done.is_set() else 0.0,
        )


def recent_warmer(engine: EngineAPI, settings: Settings, services: Sequence[str]) -> RecentWarmer:
    """The (not yet started) warmer of a replica: ``settings.warm_recent`` objects when it
    serves grasp queries, else none."""
    return RecentWarmer(
        engine, settings.warm_recent if "grasp" in services else 0, settings.warm_poll_s
    )


def serve(
    settings: Settings,
    services: Sequence[str] = SERVICES,
    grace: float = DEFAULT_GRACE_S,
    engine: EngineAPI | None = None,
    preload: Sequence[str] = (),
) -> int:
    """Run the chosen services until SIGTERM/SIGINT; returns the exit code.

    Parameters
    ----------
    settings : sqgrasp Settings (host, http_port, grpc_port, store, redis_url, ...).
    services : any of ``("decomposition", "grasp", "model")``.
    grace : seconds in-flight requests get to finish on shutdown.
    engine : an Engine to serve; default ``create_engine(settings)``.
    preload : object (mesh) ids whose query indexes are loaded before the ports open.
    """
    if engine is None:
        from ..engine import create_engine

        engine = create_engine(settings)
    # Warm before binding: once a port answers, a nearest query on a preloaded object takes
    # its usual fraction of a millisecond (health cannot say SERVING too early).
    warm_replica(engine, services, preload)
    warmer = recent_warmer(engine, settings, services)
    registry = CollectorRegistry()  # one /metrics for both protocols
    registry.register(WarmCollector(engine, warmer))
    tls = settings.tls_pair()
    grpc_server, grpc_port = create_server(
        engine,
        f"{settings.host}:{settings.grpc_port}",
        services,
        registry=registry,
        token=settings.api_token,
        query_token=settings.api_query_token,
        tls=tls,
        limits=ServerLimits.from_settings(settings),
    )
    # The recently used objects once gRPC health says SERVING, so their warm never delays it
    # (its thread would share the interpreter with the start-up); a query that comes first
    # waits for its object's index at most once (Engine._query_index holds a lock per set).
    warmer.start()
    app = create_app(
        engine,
        services,
        registry=registry,
        token=settings.api_token,
        query_token=settings.api_query_token,
    )
    config = uvicorn.Config(
        app,
        host=settings.host,
        port=settings.http_port,
        log_config=None,
        access_log=False,
        timeout_graceful_shutdown=int(max(grace, 1)),
        lifespan="off",
        ssl_certfile=settings.tls_cert_file,
        ssl_keyfile=settings.tls_key_file,
    )

    http = _Uvicorn(config, lambda: begin_shutdown(grpc_server))
    log.info(
        "serving %s: gRPC on %s:%d, HTTP%s on %s:%d, store %s%s",
        ",".join(services),
        settings.host,
        grpc_port,
        "S" if tls else "",
        settings.host,
        settings.http_port,
        redact_url(settings.store),
        ", bearer token required" if settings.api_token else "",
    )
    try:
        http.run()
    finally:
        stop_server(grpc_server, grace)
        warmer.stop()
        close = getattr(engine, "close", None)
        if callable(close):
            close()
        log.info("stopped")
    return 0 if http.started else 1

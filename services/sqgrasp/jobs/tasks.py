"""The RQ worker's entry point: ``rq_run``, enqueued by name (``rq_queue.TASK``).

It runs a job through the same ``base.run_job`` as the in-process queue, on this worker
process's Engine, and turns progress callbacks into RQ job-meta updates. Nothing in the
engine imports this module (the engine imports ``jobs.base``; this imports the engine).
"""

from __future__ import annotations

import logging
import threading
import time
from typing import Any

from ..engine import Engine, create_engine
from ..settings import Settings
from .base import run_job
from .records import error_message, ref_to_dict

log = logging.getLogger(__name__)

# Progress is written to Redis at most this often (plus the first and last update): the
# core may report every iteration, and each update is a Redis round trip.
META_UPDATE_INTERVAL_S = 0.2

_worker_engine: Engine | None = None
_worker_lock = threading.Lock()


def set_worker_engine(engine: Engine | None) -> None:
    """Install the Engine that ``rq_run`` uses in this worker process."""
    global _worker_engine
    with _worker_lock:
        _worker_engine = engine


def _engine() -> Engine:
    """The worker's Engine; built from ``SQ_*`` settings when started by a plain ``rq worker``."""
    global _worker_engine
    with _worker_lock:
        if _worker_engine is None:
            _worker_engine = create_engine(Settings(), inline_jobs=True)
        return _worker_engine


class _MetaProgress:
    """Progress callback that writes (progress, message) into the RQ job's meta, throttled."""

    def __init__(self, job: Any) -> None:
        self.job = job
        self.progress = 0.0
        self.last_write = 0.0

    def __call__(self, fraction: float, message: str) -> None:
        self.progress = max(self.progress, min(1.0, float(fraction)))
        now = time.monotonic()
        if now - self.last_write < META_UPDATE_INTERVAL_S and self.progress < 1.0:
            return
        self.last_write = now
        self.write(progress=self.progress, message=str(message))

    def write(self, **meta: Any) -> None:
        if self.job is None:
            return
        self.job.meta.update(meta)
        self.job.save_meta()


class _Lease:
    """Keeps a running RQ job visibly alive: a thread that sets the job's entries in RQ's
    started registry to expire ``dead_after_s`` from now, every ``heartbeat_s``.

    If this process dies (SIGKILL, OOM, power), the renewals stop and the entry expires
    within ``dead_after_s``; ``RQJobQueue.reap_dead_jobs`` then retries or fails the job.
    A thread rather than RQ's own heartbeat because ``SimpleWorker`` runs the job on its
    main thread and does not beat until the job returns. The worker (``cli.LeasedWorker``)
    opens the entry with the same ``dead_after_s``, so a worker killed before the first
    renewal is found too; the renewals also keep the execution record and the worker's
    registration alive for as long as the job runs.
    """

    def __init__(self, job: Any, heartbeat_s: float, dead_after_s: float) -> None:
        self.job = job
        self.heartbeat_s = heartbeat_s
        self.dead_after_s = dead_after_s
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="sqgrasp-lease", daemon=True)

    def renew(self) -> None:
        from rq.executions import Execution
        from rq.registry import StartedJobRegistry
        from rq.worker import Worker

        conn = self.job.connection
        key = StartedJobRegistry(self.job.origin, connection=conn).key
        # Members are "<job id>:<execution id>"; XX: never re-add an entry the end removed.
        members = [m for m, _ in conn.zscan_iter(key, match=f"{self.job.id}:*")]
        if not members:
            return
        ttl = int(self.dead_after_s)
        with conn.pipeline() as pipe:
            pipe.zadd(key, dict.fromkeys(members, time.time() + ttl), xx=True)
            for m in members:
                pipe.expire(Execution.from_composite_key(m.decode(), conn).key, ttl)
            if self.job.worker_name:
                pipe.expire(Worker.redis_worker_namespace_prefix + self.job.worker_name, ttl)
            pipe.execute()

    def _run(self) -> None:
        while not self._stop.wait(self.heartbeat_s):
            try:
                self.renew()
            except Exception as err:  # noqa: BLE001 - Redis away: the next beat tries again
                log.warning("job %s: lease renewal failed: %s", self.job.id, type(err).__name__)

    def __enter__(self) -> _Lease:
        if self.job is not None:
            self.renew()  # at once: RQ's own entry lasts the whole job timeout
            self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=self.heartbeat_s + 1)


def rq_run(kind: str, args: dict[str, Any]) -> dict[str, Any]:
    """RQ entry point (enqueued by name): run the job on this worker's Engine.

    Returns the result ArtifactRef as a dict (JSON-serialisable for RQ's JSONSerializer).
    """
    from rq import get_current_job

    engine = _engine()
    job = get_current_job()
    reporter = _MetaProgress(job)
    lease = _Lease(job, engine.settings.job_heartbeat_s, engine.settings.job_dead_after_s)
    try:
        with lease:
            ref = run_job(engine.execute, kind, args, reporter)
    except Exception as err:
        reporter.write(message=error_message(err))
        raise
    result = ref_to_dict(ref)
    reporter.write(progress=1.0, message="done", result=result)
    return result

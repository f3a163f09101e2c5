"""``sqgrasp worker``: an RQ worker process that runs sqgrasp jobs on a shared store."""

from __future__ import annotations

import argparse
import logging
from typing import Any

log = logging.getLogger(__name__)


def register(subparsers: Any) -> None:
    """Add the ``worker`` sub-command to the ``sqgrasp`` CLI."""
    p = subparsers.add_parser(
        "worker", help="run an RQ worker for decomposition/planning/model jobs"
    )
    p.add_argument("--redis-url", default=None, help="Redis broker (default $SQ_REDIS_URL)")
    p.add_argument(
        "--store",
        default=None,
        help="artifact store dir or redis:// URL, shared with the services (default $SQ_STORE)",
    )
    p.add_argument("--queue", default=None, help="queue name (default sqgrasp)")
    p.add_argument("--burst", action="store_true", help="exit when the queue is empty")
    p.add_argument("--max-jobs", type=int, default=None, help="exit after this many jobs")
    p.set_defaults(func=run_worker)


def run_worker(args: argparse.Namespace) -> int:
    """Build this worker's Engine on the shared store and work the queue."""
    from rq import Queue, SimpleWorker
    from rq.serializers import JSONSerializer

    from ..engine import create_engine
    from ..settings import load_settings, redact_url
    from .rq_queue import QUEUE_NAME, RQJobQueue
    from .tasks import set_worker_engine

    settings = load_settings(store=args.store, redis_url=args.redis_url)
    if not settings.redis_url:
        raise SystemExit("sqgrasp worker: needs --redis-url or SQ_REDIS_URL")
    # The worker computes jobs itself: its Engine must not enqueue them again.
    engine = create_engine(settings, inline_jobs=True)
    set_worker_engine(engine)
    import redis

    connection = redis.Redis.from_url(settings.redis_url)
    queue = Queue(args.queue or QUEUE_NAME, connection=connection, serializer=JSONSerializer)
    # SimpleWorker runs jobs in this process: no fork per job, so the worker's Engine (and
    # its store connection) is built once; run more worker processes to scale out.
    worker = leased_worker_class(SimpleWorker, settings.job_dead_after_s)(
        [queue], connection=connection, serializer=JSONSerializer
    )
    reaper = _Reaper(
        RQJobQueue(
            settings.redis_url,
            queue.name,
            dead_after_s=settings.job_dead_after_s,
            max_attempts=settings.job_max_attempts,
        ),
        interval_s=max(1.0, settings.job_dead_after_s / 5),
    )
    log.info("worker %s on %s, store %s", worker.name, queue.name, redact_url(settings.store))
    reaper.start()
    try:
        worker.work(burst=args.burst, max_jobs=args.max_jobs, logging_level=settings.log_level)
    finally:
        reaper.stop()
        set_worker_engine(None)
        engine.close()
    return 0


def leased_worker_class(base: Any, lease_s: int) -> Any:
    """``base`` (RQ's SimpleWorker) whose started-registry entry, execution record and
    registration last ``lease_s`` from the start of a job, not the job timeout (an hour):
    the job's lease (``tasks._Lease``) renews them while it runs."""

    class LeasedWorker(base):  # type: ignore[misc]
        def get_heartbeat_ttl(self, job: Any, working_time: float = 0.0) -> int:
            return int(lease_s)

    return LeasedWorker


class _Reaper:
    """A thread that retries or fails the jobs of dead workers every ``interval_s``
    (``RQJobQueue.reap_dead_jobs``), so a killed worker's job is taken over even while no
    client asks about it."""

    def __init__(self, jobs: Any, interval_s: float) -> None:
        import threading

        self.jobs = jobs
        self.interval_s = interval_s
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="sqgrasp-reaper", daemon=True)

    def _run(self) -> None:
        while not self._stop.wait(self.interval_s):
            try:
                self.jobs.reap_dead_jobs()
            except Exception as err:  # noqa: BLE001 - Redis away: try again next round
                log.warning("dead-job check failed: %s", type(err).__name__)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self.jobs.close()

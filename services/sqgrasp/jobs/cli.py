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
    from ..settings import load_settings
    from .rq_queue import QUEUE_NAME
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
    worker = SimpleWorker([queue], connection=connection, serializer=JSONSerializer)
    log.info("worker %s on %s, store %s", worker.name, queue.name, settings.store)
    try:
        worker.work(burst=args.burst, max_jobs=args.max_jobs, logging_level=settings.log_level)
    finally:
        set_worker_engine(None)
        engine.close()
    return 0

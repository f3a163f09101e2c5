"""A real RQ worker SIGKILLed mid-job: the job is found dead within its lease, retried on a
second worker, FAILED with the reason once its attempts are spent, and a resubmission then
starts a live job.

The services' side is a real Engine with the RQ queue (what ``sqgrasp serve`` builds with
``SQ_REDIS_URL``); the workers are ``python -m sqgrasp worker`` processes of this checkout.
The lease is short here (4 s, renewed every 1 s) so the suite stays fast; the defaults
(15 s, 2 s) are what docs/reliability.md measures.
"""

from __future__ import annotations

import time
from pathlib import Path

import pytest
import redis
from reliability_helpers import RedisServer, Workers, wait_for, worker_env
from rq import Worker
from rq.job import Job
from rq.serializers import JSONSerializer

from sqgrasp.core.mesh_io import mesh_to_bytes
from sqgrasp.core.shapes import box_chair
from sqgrasp.engine import create_engine
from sqgrasp.settings import Settings

pytestmark = [pytest.mark.integration, pytest.mark.slow]

LEASE = {"job_dead_after_s": 4, "job_heartbeat_s": 1.0, "job_max_attempts": 2}
WORKER_START_S = 90.0  # a cold worker imports torch, trimesh and the numba kernels


def _running_on(conn: redis.Redis, job_id: str) -> str | None:
    """The name of the worker running the job, once it runs."""
    job = Job.fetch(job_id, connection=conn, serializer=JSONSerializer)
    return job.worker_name if job.get_status() == "started" and job.worker_name else None


def _pid_of(conn: redis.Redis, worker_name: str) -> int:
    for w in Worker.all(connection=conn):
        if w.name == worker_name:
            return int(w.pid)
    raise AssertionError(f"worker {worker_name} is not registered")


def _wait_workers(conn: redis.Redis, n: int) -> None:
    wait_for(lambda: len(Worker.all(connection=conn)) >= n, WORKER_START_S, f"{n} workers")


def test_a_killed_workers_job_is_retried_then_failed_with_its_reason_then_resubmittable(
    redis_server: RedisServer, tmp_path: Path
) -> None:
    store = str(tmp_path / "store")
    settings = Settings(store=store, redis_url=redis_server.url, **LEASE)
    engine = create_engine(settings)
    conn = redis.Redis.from_url(redis_server.url)
    workers = Workers(tmp_path, worker_env(redis_server.url, store, **LEASE))
    try:
        mesh_id = engine.upload_mesh(mesh_to_bytes(box_chair(), "ply"), "ply").mesh_id
        workers.start()
        workers.start()
        _wait_workers(conn, 2)
        job = engine.decompose(mesh_id, as_job=True)
        assert job.state == "queued"

        # Attempt 1: kill the worker running it; the other one takes it over.
        first = wait_for(lambda: _running_on(conn, job.id), 60, "the job to start")
        workers.kill(_pid_of(conn, first))
        t_kill = time.monotonic()
        rec = wait_for(
            lambda: "worker died" in (r := engine.get_job(job.id)).message and r,
            30,
            "the dead job to be noticed",
        )
        noticed_s = time.monotonic() - t_kill
        # Queued for its retry, or already running it on the other worker: the reason stays.
        assert rec.state in ("queued", "running"), rec
        assert "on attempt 1 of 2" in rec.message, rec
        assert noticed_s <= LEASE["job_dead_after_s"] + 5, noticed_s
        second = wait_for(lambda: _running_on(conn, job.id), 60, "the retry to start")
        assert second != first

        # Attempt 2, the last: killed too, the job is FAILED and says why.
        workers.kill(_pid_of(conn, second))
        rec = wait_for(lambda: (r := engine.get_job(job.id)).state == "failed" and r, 30, "FAILED")
        assert rec.message.startswith("worker died mid-job (no heartbeat for 4 s)"), rec
        assert "attempt 2 of 2; giving up" in rec.message, rec

        # A resubmission is a live job: a new worker runs it to the end.
        again = engine.decompose(mesh_id, as_job=True)
        assert again.id == job.id and again.state == "queued", again
        workers.start()
        done = wait_for(
            lambda: (r := engine.get_job(job.id)).done and r, 120, "the resubmitted job"
        )
        assert done.state == "succeeded", (done, workers.log_tail())
        assert engine.get_superquadrics(mesh_id).superquadrics
    finally:
        workers.stop_all()
        engine.close()
        conn.close()

"""Jobs on RQ over Redis.

Why RQ (over arq, Dramatiq, Celery): the job code is plain synchronous numpy/trimesh work,
which RQ runs as-is (arq wants asyncio); Redis is our only broker and RQ needs nothing
else (Celery and Dramatiq bring broker abstractions we would not use); workers are
separate processes started with one command, so jobs scale out to more processes and
machines; and RQ's job ``meta`` is a natural home for progress and messages, read back by
any service with ``Job.fetch``. RQ 3's ``unique=True`` enqueue makes a derived job id
atomic, which is how duplicate submissions share one job.

Arguments and results travel as JSON (``JSONSerializer``), never pickle.

Liveness: RQ alone notices a killed worker's job only when the job's entry in the started
registry expires, i.e. after the job timeout (an hour). Here the job itself renews that
entry (``tasks._Lease``: every ``heartbeat_s``, to now + ``dead_after_s``), so a job whose
worker died expires within ``dead_after_s``; :meth:`RQJobQueue.reap_dead_jobs` (run by every
worker every few seconds and by the services when they read or submit a job) then lets
RQ's cleanup retry it (``Retry``, ``max_attempts`` runs in all) or fail it, with the reason
in the job's message. Jobs are therefore at-least-once: a job judged dead while its worker
still ran (a stall longer than ``dead_after_s``) runs twice, which is harmless because every
result is a put-if-absent of a content-addressed artifact.

A Redis that does not answer raises ``Unavailable`` (503 / UNAVAILABLE at the API).
"""

from __future__ import annotations

import functools
import logging
import threading
import time
from collections.abc import Callable
from typing import Any, TypeVar

import redis
from rq import Queue, Retry
from rq.exceptions import DuplicateJobError, NoSuchJobError
from rq.job import Job, JobStatus
from rq.registry import StartedJobRegistry
from rq.serializers import JSONSerializer

from ..core.errors import NotFound, Unavailable
from .base import JobQueue
from .records import JobRecord, JobState, job_id_for, ref_from_dict

log = logging.getLogger(__name__)

QUEUE_NAME = "sqgrasp"
TASK = "sqgrasp.jobs.tasks.rq_run"
RESULT_TTL_S = 7 * 24 * 3600
FAILURE_TTL_S = 24 * 3600
# The services look for dead jobs at most this often (each look is one ZRANGEBYSCORE).
REAP_INTERVAL_S = 1.0

F = TypeVar("F", bound=Callable[..., Any])


def broker_call(method: F) -> F:
    """Turn a Redis outage inside ``method`` into ``Unavailable`` (the broker's URL, which
    may hold a password, never reaches the message)."""

    @functools.wraps(method)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return method(*args, **kwargs)
        except (redis.ConnectionError, redis.TimeoutError) as err:
            raise Unavailable(
                f"job broker unavailable ({type(err).__name__}); retry shortly"
            ) from None

    return wrapper  # type: ignore[return-value]


_STATE: dict[str, JobState] = {
    JobStatus.QUEUED: "queued",
    JobStatus.DEFERRED: "queued",
    JobStatus.SCHEDULED: "queued",
    JobStatus.CREATED: "queued",
    JobStatus.STARTED: "running",
    JobStatus.FINISHED: "succeeded",
    JobStatus.FAILED: "failed",
    JobStatus.STOPPED: "failed",
    JobStatus.CANCELED: "failed",
}


class RQJobQueue(JobQueue):
    """Submit to and read jobs from RQ queue ``queue_name`` on ``redis_url``.

    dead_after_s : a running job whose lease is this old is dead (see the module docstring).
    max_attempts : runs of a job in all, the first included, before it is FAILED.
    """

    def __init__(
        self,
        redis_url: str,
        queue_name: str = QUEUE_NAME,
        job_timeout_s: int = 3600,
        dead_after_s: int = 15,
        max_attempts: int = 3,
    ) -> None:
        self.redis_url = redis_url
        self.connection = redis.Redis.from_url(redis_url)
        self.queue = Queue(queue_name, connection=self.connection, serializer=JSONSerializer)
        self.started = StartedJobRegistry(queue=self.queue)
        self.job_timeout_s = job_timeout_s
        self.dead_after_s = dead_after_s
        self.max_attempts = max_attempts
        self._reaped_at = -float("inf")
        self._reap_lock = threading.Lock()

    def ping(self) -> bool:
        try:
            return bool(self.connection.ping())
        except redis.RedisError:
            return False

    def _enqueue(self, kind: str, job_id: str, args: dict[str, Any]) -> Job:
        return self.queue.enqueue_call(
            TASK,
            args=[kind, args],
            job_id=job_id,
            unique=True,
            timeout=self.job_timeout_s,
            result_ttl=RESULT_TTL_S,
            failure_ttl=FAILURE_TTL_S,
            description=f"{kind} {job_id}",
            meta={"kind": kind, "progress": 0.0, "message": "queued"},
            retry=Retry(max=self.max_attempts - 1) if self.max_attempts > 1 else None,
        )

    def reap_dead_jobs(self) -> list[str]:
        """Retry or fail the running jobs whose lease expired (their worker died).

        Writes the reason into each job's message first, then lets RQ's own cleanup requeue
        it (retries left) or move it to FAILED. Returns the ids it found dead.
        """
        now = time.time()
        dead = []
        for job_id in self.started.get_expired_job_ids(now):
            try:
                job = Job.fetch(job_id, connection=self.connection, serializer=JSONSerializer)
            except NoSuchJobError:
                continue
            if job.get_status(refresh=False) != JobStatus.STARTED:
                continue
            left = int(job.retries_left or 0)
            attempt = self.max_attempts - left
            reason = (
                f"worker died mid-job (no heartbeat for {self.dead_after_s} s) on attempt "
                f"{attempt} of {self.max_attempts}"
            )
            job.meta["message"] = f"{reason}; retrying" if left > 0 else f"{reason}; giving up"
            # Kept through the retry (whose progress messages replace "message" at once).
            job.meta["retried_after"] = reason
            if left > 0:
                job.meta["progress"] = 0.0
            job.save_meta()
            log.warning("job %s: %s", job_id, job.meta["message"])
            dead.append(job_id)
        if dead:
            self.started.cleanup(now)
        return dead

    def _maybe_reap(self) -> None:
        with self._reap_lock:
            if time.monotonic() - self._reaped_at < REAP_INTERVAL_S:
                return
            self._reaped_at = time.monotonic()
        self.reap_dead_jobs()

    @broker_call
    def submit(self, kind: str, work_key: str, args: dict[str, Any]) -> JobRecord:
        job_id = job_id_for(kind, work_key)
        self._maybe_reap()  # a dead job must not be what a resubmission attaches to
        for _ in range(3):
            try:
                return self._record(self._enqueue(kind, job_id, args))
            except DuplicateJobError:
                pass
            try:
                job = Job.fetch(job_id, connection=self.connection, serializer=JSONSerializer)
            except NoSuchJobError:
                continue  # it expired between the two calls; enqueue again
            rec = self._record(job)
            if not rec.done:
                return rec
            # Finished or failed earlier, and the Engine found no artifact: run it again.
            job.delete()
        raise RuntimeError(
            f"could not enqueue job {job_id} (kept colliding with another submitter)"
        )

    @broker_call
    def get(self, job_id: str) -> JobRecord:
        self._maybe_reap()
        try:
            job = Job.fetch(job_id, connection=self.connection, serializer=JSONSerializer)
        except NoSuchJobError:
            raise NotFound(f"job {job_id!r} not found") from None
        except ValueError:
            raise NotFound(f"job {job_id!r} not found (not a job id)") from None
        return self._record(job)

    @staticmethod
    def _record(job: Job) -> JobRecord:
        status = job.get_status(refresh=False)
        state = _STATE.get(status, "queued")
        meta = job.meta or {}
        progress = float(meta.get("progress", 0.0))
        message = str(meta.get("message", ""))
        result = None
        if state == "succeeded":
            result = ref_from_dict(meta.get("result"))
            if result is None:
                rv = job.return_value()
                result = ref_from_dict(rv if isinstance(rv, dict) else None)
            progress = 1.0
        elif state == "failed" and not message.strip():
            res = job.latest_result()
            exc = getattr(res, "exc_string", None) or ""
            message = exc.strip().splitlines()[-1] if exc.strip() else f"job {status}"
        retried = meta.get("retried_after")
        if retried and state in ("queued", "running") and retried not in message:
            message = f"{message} (a retry: {retried})"
        return JobRecord(job.id, str(meta.get("kind", "")), state, progress, message, result)

    def close(self) -> None:
        self.connection.close()

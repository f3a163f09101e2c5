"""Jobs on RQ over Redis.

Why RQ (over arq, Dramatiq, Celery): the job code is plain synchronous numpy/trimesh work,
which RQ runs as-is (arq wants asyncio); Redis is our only broker and RQ needs nothing
else (Celery and Dramatiq bring broker abstractions we would not use); workers are
separate processes started with one command, so jobs scale out to more processes and
machines; and RQ's job ``meta`` is a natural home for progress and messages, read back by
any service with ``Job.fetch``. RQ 3's ``unique=True`` enqueue makes a derived job id
atomic, which is how duplicate submissions share one job.

Arguments and results travel as JSON (``JSONSerializer``), never pickle.
"""

from __future__ import annotations

import logging
from typing import Any

import redis
from rq import Queue
from rq.exceptions import DuplicateJobError, NoSuchJobError
from rq.job import Job, JobStatus
from rq.serializers import JSONSerializer

from ..core.errors import NotFound
from .base import JobQueue
from .records import JobRecord, JobState, job_id_for, ref_from_dict

log = logging.getLogger(__name__)

QUEUE_NAME = "sqgrasp"
TASK = "sqgrasp.jobs.tasks.rq_run"
RESULT_TTL_S = 7 * 24 * 3600
FAILURE_TTL_S = 24 * 3600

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
    """Submit to and read jobs from RQ queue ``queue_name`` on ``redis_url``."""

    def __init__(
        self, redis_url: str, queue_name: str = QUEUE_NAME, job_timeout_s: int = 3600
    ) -> None:
        self.redis_url = redis_url
        self.connection = redis.Redis.from_url(redis_url)
        self.queue = Queue(queue_name, connection=self.connection, serializer=JSONSerializer)
        self.job_timeout_s = job_timeout_s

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
        )

    def submit(self, kind: str, work_key: str, args: dict[str, Any]) -> JobRecord:
        job_id = job_id_for(kind, work_key)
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

    def get(self, job_id: str) -> JobRecord:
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
        return JobRecord(job.id, str(meta.get("kind", "")), state, progress, message, result)

    def close(self) -> None:
        self.connection.close()

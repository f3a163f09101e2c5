"""The job-queue interface the Engine uses, the in-process (embedded) implementation, and
``run_job``, the one code path of a job in both it and the RQ workers (``jobs.tasks``)."""

from __future__ import annotations

import logging
import queue
import threading
import time
from abc import ABC, abstractmethod
from collections.abc import Iterator
from typing import Any

from ..core.errors import FailedPrecondition, InvalidInput, NotFound
from ..store.base import ArtifactRef
from .records import KINDS, Executor, JobRecord, Progress, error_message, job_id_for

log = logging.getLogger(__name__)


def run_job(executor: Executor, kind: str, args: dict[str, Any], progress: Progress) -> ArtifactRef:
    """Run job ``kind`` with ``args``; returns the result ArtifactRef."""
    if kind not in KINDS:
        raise InvalidInput(f"unknown job kind {kind!r}; known: {KINDS}")
    t0 = time.perf_counter()
    progress(0.0, f"{kind} started")
    ref = executor(kind, args, progress)
    log.info("job %s done in %.2f s -> %s", kind, time.perf_counter() - t0, ref.id)
    return ref


class JobQueue(ABC):
    """submit / get / watch. ``bind`` gives an in-process queue the executor to run jobs with."""

    def bind(self, executor: Executor) -> None:  # noqa: B027 - optional hook, no-op by default
        """Called by the Engine with its ``execute``; queues that run jobs elsewhere ignore it."""

    @abstractmethod
    def submit(self, kind: str, work_key: str, args: dict[str, Any]) -> JobRecord:
        """Queue the work named by ``work_key`` (its result artifact id) unless it is already
        queued or running; returns that one job. A finished or failed job is run again (the
        Engine only submits work whose artifact is missing)."""

    @abstractmethod
    def get(self, job_id: str) -> JobRecord:
        """The job's current record; NotFound if unknown."""

    def watch(self, job_id: str, timeout: float, poll_s: float = 0.1) -> Iterator[JobRecord]:
        """Yield the record now and on every change until it is done or ``timeout`` s pass."""
        deadline = time.monotonic() + max(0.0, timeout)
        last: JobRecord | None = None
        while True:
            rec = self.get(job_id)
            if rec != last:
                yield rec
                last = rec
            if rec.done or time.monotonic() >= deadline:
                return
            self._wait_change(job_id, rec, min(poll_s, max(0.0, deadline - time.monotonic())))

    def _wait_change(self, job_id: str, current: JobRecord, timeout: float) -> None:
        time.sleep(timeout)

    def ping(self) -> bool:
        return True

    def close(self) -> None:  # noqa: B027 - optional hook
        """Release threads / connections."""


class InProcessJobQueue(JobQueue):
    """Embedded mode: the same job functions on worker threads of this process.

    Records live in memory (they vanish with the process; the artifacts do not). ``workers``
    threads run jobs in submission order; they are daemons so a long job never blocks exit.
    """

    def __init__(self, workers: int = 1) -> None:
        self._records: dict[str, JobRecord] = {}
        self._args: dict[str, tuple[str, dict[str, Any]]] = {}
        self._cond = threading.Condition()
        self._todo: queue.Queue[str | None] = queue.Queue()
        self._executor: Executor | None = None
        self._threads = [
            threading.Thread(target=self._loop, name=f"sqgrasp-job-{i}", daemon=True)
            for i in range(workers)
        ]
        self._started = False

    def bind(self, executor: Executor) -> None:
        self._executor = executor

    def submit(self, kind: str, work_key: str, args: dict[str, Any]) -> JobRecord:
        if self._executor is None:
            raise FailedPrecondition(
                "in-process job queue has no executor bound (create it through the Engine)"
            )
        job_id = job_id_for(kind, work_key)
        with self._cond:
            rec = self._records.get(job_id)
            if rec is not None and not rec.done:
                return rec
            rec = JobRecord(job_id, kind, "queued", 0.0, "queued")
            self._records[job_id] = rec
            self._args[job_id] = (kind, dict(args))
            self._cond.notify_all()
            if not self._started:
                for t in self._threads:
                    t.start()
                self._started = True
        self._todo.put(job_id)
        return rec

    def get(self, job_id: str) -> JobRecord:
        with self._cond:
            rec = self._records.get(job_id)
        if rec is None:
            raise NotFound(f"job {job_id!r} not found")
        return rec

    def _wait_change(self, job_id: str, current: JobRecord, timeout: float) -> None:
        with self._cond:
            if self._records.get(job_id) == current:
                self._cond.wait(timeout)

    def _update(self, job_id: str, **changes: Any) -> None:
        with self._cond:
            self._records[job_id] = self._records[job_id].with_(**changes)
            self._cond.notify_all()

    def _loop(self) -> None:
        while True:
            job_id = self._todo.get()
            if job_id is None:
                return
            self._run(job_id)

    def _run(self, job_id: str) -> None:
        kind, args = self._args[job_id]
        self._update(job_id, state="running", message="started")

        def progress(fraction: float, message: str) -> None:
            with self._cond:
                rec = self._records[job_id]
                # Progress only moves forward; sub-steps may restart their own 0..1 scale.
                self._records[job_id] = rec.with_(
                    progress=max(rec.progress, min(1.0, float(fraction))), message=str(message)
                )
                self._cond.notify_all()

        assert self._executor is not None
        try:
            ref = run_job(self._executor, kind, args, progress)
        except Exception as err:  # a job must never kill its worker thread
            log.warning(
                "job %s failed: %s",
                job_id,
                error_message(err),
                exc_info=not isinstance(err, ValueError),
            )
            self._update(job_id, state="failed", message=error_message(err))
            return
        self._update(job_id, state="succeeded", progress=1.0, message="done", result=ref)

    def close(self) -> None:
        if self._started:
            for _ in self._threads:
                self._todo.put(None)

"""The embedded job queue: same job functions, progress, shared ids, failures."""

from __future__ import annotations

import threading

import pytest

from sqgrasp.core.errors import InvalidInput, NotFound
from sqgrasp.jobs import InProcessJobQueue, job_id_for
from sqgrasp.store.base import ArtifactRef

KEY = "superquadrics:sha256:" + "1" * 64


class Executor:
    """Reports progress in steps; can be held at a gate to observe a running job."""

    def __init__(self, fail: bool = False) -> None:
        self.calls = 0
        self.gate = threading.Event()
        self.gate.set()
        self.fail = fail

    def __call__(self, kind, args, progress):
        self.calls += 1
        progress(0.25, "quarter")
        self.gate.wait(10)
        progress(0.1, "a sub-step restarting its scale")  # must not move progress back
        progress(0.75, "three quarters")
        if self.fail:
            raise InvalidInput(f"resolution {args['resolution']} is bad")
        return ArtifactRef(KEY, "superquadrics", 123)


@pytest.fixture
def jobs():
    q = InProcessJobQueue()
    yield q
    q.close()


def test_job_runs_reports_progress_and_result(jobs):
    ex = Executor()
    jobs.bind(ex)
    rec = jobs.submit("decompose", KEY, {"mesh_id": "m", "resolution": 32})
    assert (
        rec.id == job_id_for("decompose", KEY) and rec.state == "queued" and rec.kind == "decompose"
    )
    seen = list(jobs.watch(rec.id, timeout=10))
    final = seen[-1]
    assert final.state == "succeeded" and final.progress == 1.0
    assert final.result == ArtifactRef(KEY, "superquadrics", 123)
    progresses = [r.progress for r in seen]
    assert progresses == sorted(progresses)  # monotone
    assert jobs.get(rec.id) == final


def test_duplicate_submissions_share_one_running_job(jobs):
    ex = Executor()
    ex.gate.clear()
    jobs.bind(ex)
    a = jobs.submit("decompose", KEY, {"resolution": 32})
    b = jobs.submit("decompose", KEY, {"resolution": 32})
    assert a.id == b.id
    for rec in jobs.watch(a.id, timeout=5):
        if rec.state == "running" and rec.progress >= 0.25:
            assert rec.message == "quarter"
            break
    c = jobs.submit("decompose", KEY, {"resolution": 32})
    assert c.id == a.id and c.state == "running"
    ex.gate.set()
    assert list(jobs.watch(a.id, timeout=10))[-1].state == "succeeded"
    assert ex.calls == 1


def test_failed_job_keeps_the_error_and_a_resubmission_runs_again(jobs):
    ex = Executor(fail=True)
    jobs.bind(ex)
    rec = jobs.submit("decompose", KEY, {"resolution": 7})
    final = list(jobs.watch(rec.id, timeout=10))[-1]
    assert final.state == "failed" and final.result is None
    assert final.message == "InvalidInput: resolution 7 is bad"
    ex.fail = False
    again = jobs.submit("decompose", KEY, {"resolution": 7})
    assert again.id == rec.id and again.state == "queued"
    assert list(jobs.watch(rec.id, timeout=10))[-1].state == "succeeded"
    assert ex.calls == 2


def test_unknown_job_and_kind(jobs):
    jobs.bind(Executor())
    with pytest.raises(NotFound, match="nope"):
        jobs.get("nope")
    with pytest.raises(InvalidInput, match="unknown job kind"):
        jobs.submit("train", KEY, {})


def test_watch_times_out_on_a_stuck_job(jobs):
    ex = Executor()
    ex.gate.clear()
    jobs.bind(ex)
    rec = jobs.submit("plan", KEY, {})
    seen = list(jobs.watch(rec.id, timeout=0.3))
    assert seen and not seen[-1].done
    ex.gate.set()

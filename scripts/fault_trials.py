"""Repeated fault trials for docs/reliability.md: a worker SIGKILLed mid-job, N times.

Each trial submits a fresh decomposition job (the box chair at a resolution of its own),
waits until a worker runs it, SIGKILLs that worker and starts a replacement, then times how
long until the job's message says the worker died (detection) and until the job succeeded
on another worker (recovery). Real redis-server, real ``python -m sqgrasp worker``
processes, the default lease (SQ_JOB_DEAD_AFTER_S=15, SQ_JOB_HEARTBEAT_S=2) unless the
environment says otherwise. Figures only; nothing is asserted.

Run: ``PYTHONPATH=services .venv/bin/python scripts/fault_trials.py --trials 20``
"""

# ruff: noqa: T201 - a script that prints its figures
from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "reliability"))

import redis  # noqa: E402
from reliability_helpers import RedisServer, Workers, wait_for, worker_env  # noqa: E402
from rq import Worker  # noqa: E402
from rq.job import Job  # noqa: E402
from rq.serializers import JSONSerializer  # noqa: E402

from sqgrasp.core.mesh_io import mesh_to_bytes  # noqa: E402
from sqgrasp.core.shapes import box_chair  # noqa: E402
from sqgrasp.engine import create_engine  # noqa: E402
from sqgrasp.settings import Settings  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=20)
    args = ap.parse_args()
    work = Path(tempfile.mkdtemp(prefix="sqgrasp-faults-"))
    server = RedisServer(work, appendonly=False)
    server.start()
    store = str(work / "store")
    settings = Settings(store=store, redis_url=server.url)
    engine = create_engine(settings)
    conn = redis.Redis.from_url(server.url)
    workers = Workers(work, worker_env(server.url, store))
    detect, recover, outcomes = [], [], []
    try:
        mesh_id = engine.upload_mesh(mesh_to_bytes(box_chair(), "ply"), "ply").mesh_id
        workers.start()
        workers.start()
        wait_for(lambda: len(Worker.all(connection=conn)) >= 2, 120, "2 workers")
        for i in range(args.trials):
            job = engine.decompose(mesh_id, resolution=48 + 4 * i, as_job=True)

            def running(job_id: str = job.id) -> str | None:
                j = Job.fetch(job_id, connection=conn, serializer=JSONSerializer)
                return j.worker_name if j.get_status() == "started" and j.worker_name else None

            name = wait_for(running, 120, "the job to start", poll=0.01)
            pid = next(int(w.pid) for w in Worker.all(connection=conn) if w.name == name)
            ours = [p for p in workers.procs if p.pid == pid and p.poll() is None]
            if not ours:
                raise SystemExit(
                    f"trial {i + 1}: worker {name} (pid {pid}) is not a live worker here"
                )
            workers.kill(pid)
            ours[0].wait(timeout=10)
            t0 = time.monotonic()
            workers.start()  # the replacement
            wait_for(
                lambda job_id=job.id: "worker died" in engine.get_job(job_id).message,
                120,
                "detection",
            )
            detect.append(time.monotonic() - t0)
            done = wait_for(
                lambda job_id=job.id: (r := engine.get_job(job_id)).done and r, 300, "end"
            )
            recover.append(time.monotonic() - t0)
            outcomes.append(done.state)
            print(
                f"trial {i + 1}: detected dead after {detect[-1]:.1f} s, {done.state} after "
                f"{recover[-1]:.1f} s",
                flush=True,
            )
    finally:
        workers.stop_all()
        engine.close()
        server.stop()
    ok = outcomes.count("succeeded")
    print(
        f"\n{len(outcomes)} trials, lease {settings.job_dead_after_s} s: {ok} recovered "
        f"(succeeded on another worker); detection max {max(detect):.1f} s, median "
        f"{statistics.median(detect):.1f} s; recovery max {max(recover):.1f} s, median "
        f"{statistics.median(recover):.1f} s"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())

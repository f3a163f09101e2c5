"""The docker-compose topology as local processes: each service's command from
``docker-compose.yml``, with the environment the file gives it, against a real redis-server.

No Docker engine here, so the test plays Compose: the ``redis`` hostname maps to the
loopback and the Redis port the session's redis-server listens on; published ports are
remapped to free ones (the same numbers in the service's environment and in its
healthcheck); each service's own healthcheck command decides when it is up. Then the flow
runs across the processes: upload the shared chair via REST to the decomposition service,
decompose there, plan via gRPC on the grasp service (which finds the superquadrics in Redis),
stream 1,000 gripper poses, and run a job on the RQ worker process.
"""

from __future__ import annotations

import math
import os
import re
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import grpc
import httpx
import numpy as np
import pytest
import yaml
from browser_kit import free_port, upload_mesh

from sqgrasp.api import convert
from sqgrasp.core.transforms import matrix_from_pq
from sqgrasp.store.redis_store import RedisStore
from superq.v1 import common_pb2, grasp_planner_pb2, grasp_planner_pb2_grpc, model_builder_pb2_grpc

pytestmark = pytest.mark.integration

ROOT = Path(__file__).resolve().parents[2]
BIN = Path(sys.executable).parent
SQ_SERVICES = ("decomposition", "grasp", "model", "worker")
START_TIMEOUT_S = 40.0
N_POSES = 1000


@dataclass
class Proc:
    """One compose service run as a local process."""

    name: str
    argv: list[str]
    env: dict[str, str]
    healthcheck: list[str]
    log: Path
    ports: dict[str, int] = field(default_factory=dict)  # container port -> local port
    popen: subprocess.Popen[bytes] | None = None

    def tail(self, n: int = 30) -> str:
        return (
            "\n".join(self.log.read_text(errors="replace").splitlines()[-n:])
            if self.log.exists()
            else ""
        )


def _localise(value: str, redis_port: int, ports: dict[str, int]) -> str:
    """A compose value as this machine sees it: the redis host on the loopback, published
    ports remapped, the all-interfaces bind address on the loopback only."""
    value = re.sub(r"\bredis:6379\b", f"127.0.0.1:{redis_port}", value)
    for original, local in ports.items():
        value = re.sub(rf"\b{original}\b", str(local), value)
    return "127.0.0.1" if value == "0.0.0.0" else value


def _plan_processes(compose: dict[str, Any], redis_port: int, logs: Path) -> list[Proc]:
    procs = []
    for name in SQ_SERVICES:
        svc = compose["services"][name]
        assert svc["depends_on"]["redis"]["condition"] == "service_healthy"
        ports = {p.split(":")[1]: free_port() for p in svc.get("ports", [])}
        env = {k: _localise(str(v), redis_port, ports) for k, v in svc["environment"].items()}
        base = {k: v for k, v in os.environ.items() if k in ("PATH", "HOME", "LANG", "TMPDIR")}
        command = list(svc["command"])
        assert command[0] == "sqgrasp", command
        test = svc["healthcheck"]["test"]
        assert test[0] == "CMD" and test[1] == "python", test
        check = [sys.executable, *(_localise(a, redis_port, ports) for a in test[2:])]
        procs.append(
            Proc(
                name,
                [str(BIN / "sqgrasp"), *command[1:]],
                {**base, **env, "PYTHONUNBUFFERED": "1"},
                check,
                logs / f"{name}.log",
                {k: int(v) for k, v in ports.items()},
            )
        )
    return procs


def _healthy(p: Proc) -> bool:
    r = subprocess.run(p.healthcheck, env=p.env, capture_output=True, timeout=10, check=False)
    return r.returncode == 0


@dataclass
class Topology:
    procs: dict[str, Proc]
    redis_url: str

    def http(self, name: str) -> str:
        return f"http://127.0.0.1:{self.procs[name].env['SQ_HTTP_PORT']}"

    def grpc(self, name: str) -> str:
        return f"127.0.0.1:{self.procs[name].env['SQ_GRPC_PORT']}"


@pytest.fixture(scope="module")
def topology(
    redis_url: str, tmp_path_factory: pytest.TempPathFactory, request: pytest.FixtureRequest
) -> Iterator[Topology]:
    failed_before = request.session.testsfailed
    compose = yaml.safe_load((ROOT / "docker-compose.yml").read_text())
    redis_port = int(redis_url.rsplit(":", 1)[1].split("/")[0])
    procs = _plan_processes(compose, redis_port, tmp_path_factory.mktemp("topology"))
    try:
        for p in procs:
            with p.log.open("wb") as out:
                p.popen = subprocess.Popen(
                    p.argv, env=p.env, stdout=out, stderr=subprocess.STDOUT, cwd=ROOT
                )
        deadline = time.monotonic() + START_TIMEOUT_S
        waiting = list(procs)
        while waiting:
            for p in list(waiting):
                assert p.popen is not None
                if p.popen.poll() is not None:
                    pytest.fail(f"{p.name} exited with {p.popen.returncode}:\n{p.tail()}")
                if _healthy(p):
                    waiting.remove(p)
            if waiting and time.monotonic() > deadline:
                pytest.fail(
                    "not healthy in time: " + "; ".join(f"{p.name}:\n{p.tail()}" for p in waiting)
                )
            time.sleep(0.2)
        yield Topology({p.name: p for p in procs}, redis_url)
    finally:
        if request.session.testsfailed > failed_before:  # the services' side of a failure
            for p in procs:
                sys.__stderr__.write(f"\n--- {p.name} log (last lines) ---\n{p.tail(40)}\n")
        for p in procs:
            if p.popen is not None and p.popen.poll() is None:
                p.popen.send_signal(signal.SIGTERM)
        for p in procs:
            if p.popen is not None:
                try:
                    p.popen.wait(timeout=15)
                except subprocess.TimeoutExpired:
                    p.popen.kill()
                    p.popen.wait(timeout=5)


def test_every_service_came_up_on_its_compose_command(topology: Topology) -> None:
    for name in ("decomposition", "grasp", "model"):
        with httpx.Client(base_url=topology.http(name), timeout=10) as c:
            assert c.get("/readyz").json() == {"status": "ready"}
            paths = set(c.get("/openapi.json").json()["paths"])
        own = {
            "decomposition": "/v1/meshes",
            "grasp": "/v1/objects/{object_id}/grasps:nearest",
            "model": "/v1/models",
        }[name]
        assert own in paths and "/v1/jobs/{job_id}" in paths, name
        others = {"/v1/meshes", "/v1/objects/{object_id}/grasps:nearest", "/v1/models"} - {own}
        assert not (paths & others), (name, paths & others)


def _stream_requests(object_id: str, n: int) -> list[grasp_planner_pb2.NearestGraspsRequest]:
    """Gripper poses around the chair (object frame), random orientations, k cycling 1..5."""
    rng = np.random.default_rng(7)
    reqs = []
    for i in range(n):
        p = rng.uniform([-0.8, -0.8, 0.0], [0.8, 0.8, 1.2])
        q = rng.normal(size=4)
        req = grasp_planner_pb2.NearestGraspsRequest(
            object_id=object_id, k=1 + i % 5, seq=10_000 + i
        )
        convert.fill_pose(req.gripper_pose, matrix_from_pq(tuple(p), tuple(q / np.linalg.norm(q))))
        reqs.append(req)
    return reqs


def test_upload_rest_plan_grpc_and_stream_across_processes(
    topology: Topology, chair6_path: Path
) -> None:
    with httpx.Client(base_url=topology.http("decomposition"), timeout=120) as c:
        mesh_id = upload_mesh(c, chair6_path, "mp-chair6.obj", scale="1")["meshId"]
        d = c.post(f"/v1/meshes/{mesh_id}/superquadrics", json={})
        assert d.status_code == 200, d.text
        sq_set = d.json()["superquadrics"]
    assert len(sq_set["superquadrics"]) >= 1

    with grpc.insecure_channel(topology.grpc("grasp")) as ch:
        planner = grasp_planner_pb2_grpc.GraspPlannerStub(ch)
        plan = planner.PlanGrasps(
            grasp_planner_pb2.PlanGraspsRequest(object_id=mesh_id), timeout=120
        ).summary
        assert plan.object_id == mesh_id and plan.valid >= 1
        # The grasp service planned on the decomposition service's superquadrics, found in Redis.
        assert plan.superquadrics == len(sq_set["superquadrics"])
        store = RedisStore(topology.redis_url)
        assert sq_set["artifact"]["id"] in store.metadata(plan.grasp_set_id)["inputs"]

        reqs = _stream_requests(mesh_id, N_POSES)
        answers = list(planner.StreamNearestGrasps(iter(reqs), timeout=120))
        assert [a.seq for a in answers] == [r.seq for r in reqs]
        for r, a in zip(reqs, answers, strict=True):
            assert a.object_id == mesh_id and 1 <= len(a.grasps) <= r.k
            assert [g.score for g in a.grasps] == sorted(g.score for g in a.grasps)
            for g in a.grasps:
                assert g.valid and g.superquadric_index < plan.superquadrics
                q = g.pose.orientation
                assert math.isclose(q.w**2 + q.x**2 + q.y**2 + q.z**2, 1.0, abs_tol=1e-9)
        for i in (0, N_POSES // 2, N_POSES - 1):  # the stream answers what the unary call answers
            assert planner.NearestGrasps(reqs[i]).grasps == answers[i].grasps


def test_a_job_runs_on_the_worker_process_and_duplicates_share_it(
    topology: Topology, chair6_path: Path
) -> None:
    body = {"resolution": 64, "asJob": True}
    with httpx.Client(base_url=topology.http("decomposition"), timeout=60) as c:
        mesh_id = upload_mesh(c, chair6_path, "chair.obj", scale="0.9")["meshId"]
        first = c.post(f"/v1/meshes/{mesh_id}/superquadrics", json=body)
        second = c.post(f"/v1/meshes/{mesh_id}/superquadrics", json=body)
    assert first.status_code == second.status_code == 202, (first.text, second.text)
    job_id = first.json()["job"]["id"]
    assert second.json()["job"]["id"] == job_id

    # Progress, watched from another service (any service reads any job from Redis).
    with grpc.insecure_channel(topology.grpc("model")) as ch:
        seen = list(
            model_builder_pb2_grpc.ModelBuilderStub(ch).WatchJob(
                common_pb2.GetJobRequest(job_id=job_id), timeout=120
            )
        )
    assert seen[-1].state == common_pb2.Job.SUCCEEDED, seen[-1]
    progress = [j.progress for j in seen]
    assert progress == sorted(progress) and progress[-1] == 1.0
    assert any(j.state == common_pb2.Job.RUNNING for j in seen), [
        (j.state, j.progress) for j in seen
    ]
    result = seen[-1].result
    assert result.kind == "superquadrics"

    # It ran on the worker process, not in a service (services with SQ_REDIS_URL only enqueue).
    import redis
    from rq.job import Job
    from rq.serializers import JSONSerializer

    job = Job.fetch(
        job_id, connection=redis.Redis.from_url(topology.redis_url), serializer=JSONSerializer
    )
    assert job.worker_name, "no worker recorded on the job"
    assert job_id in topology.procs["worker"].tail(200)
    with httpx.Client(base_url=topology.http("grasp"), timeout=30) as c:
        got = c.get(f"/v1/jobs/{job_id}").json()
    assert got["state"] == "SUCCEEDED" and got["result"]["id"] == result.id
    # Now stored: the same request answers inline with that artifact, computing nothing.
    with httpx.Client(base_url=topology.http("decomposition"), timeout=30) as c:
        again = c.post(f"/v1/meshes/{mesh_id}/superquadrics", json=body)
    assert again.status_code == 200 and again.json()["superquadrics"]["artifact"]["id"] == result.id

"""``sqgrasp serve`` as a process: all three services in one process on the embedded local
store, real readiness on gRPC health and /readyz, and a graceful exit on SIGTERM."""

from __future__ import annotations

import signal
import subprocess
import time
from pathlib import Path

import grpc
import httpx
import pytest
from browser_kit import free_port, serve_argv
from grpc_health.v1 import health_pb2, health_pb2_grpc

pytestmark = pytest.mark.integration

SERVICES = ("superq.v1.Decomposer", "superq.v1.GraspPlanner", "superq.v1.ModelBuilder")


def test_serve_runs_all_three_services_on_the_embedded_store_and_stops_cleanly(
    tmp_path: Path,
) -> None:
    http, grpc_port = free_port(), free_port()
    log = tmp_path / "serve.log"
    with log.open("wb") as out:
        proc = subprocess.Popen(
            serve_argv(tmp_path / "store", http, grpc_port),
            stdout=out,
            stderr=subprocess.STDOUT,
        )
    try:
        deadline = time.monotonic() + 40
        with httpx.Client(base_url=f"http://127.0.0.1:{http}", timeout=5) as c:
            while True:
                assert proc.poll() is None, log.read_text()
                try:
                    if c.get("/healthz").status_code == 200:
                        break
                except httpx.TransportError:
                    pass
                assert time.monotonic() < deadline, log.read_text()
                time.sleep(0.2)
            assert c.get("/readyz").json() == {"status": "ready"}
            paths = set(c.get("/openapi.json").json()["paths"])
            assert {
                "/v1/meshes",
                "/v1/objects/{object_id}/grasps:nearest",
                "/v1/models",
                "/v1/jobs/{job_id}",
            } <= paths
            assert "sqgrasp_http_requests_total" in c.get("/metrics").text
        with grpc.insecure_channel(f"127.0.0.1:{grpc_port}") as ch:
            health = health_pb2_grpc.HealthStub(ch)
            for name in ("", *SERVICES):
                status = health.Check(health_pb2.HealthCheckRequest(service=name), timeout=5).status
                assert status == health_pb2.HealthCheckResponse.SERVING, name
        metrics = httpx.get(f"http://127.0.0.1:{http}/metrics", timeout=5).text
        checks = [
            ln
            for ln in metrics.splitlines()
            if ln.startswith(
                'sqgrasp_grpc_requests_total{code="OK",method="/grpc.health.v1.Health/Check"}'
            )
        ]
        assert checks and float(checks[0].split()[-1]) >= 4, metrics
        assert (tmp_path / "store").is_dir()  # the embedded store is the directory given
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=30) == 0, log.read_text()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)

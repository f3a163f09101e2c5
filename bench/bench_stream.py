"""StreamNearestGrasps over loopback on the shared chair (issue 3): per-answer latency and
answers per second, for one stream and for 10 concurrent streams.

Set-up: the shared chair (``tests/data/mp-chair6.obj``) is uploaded and planned (spot
gripper) into a temporary local store; a grasp service (``sqgrasp serve --service grasp``)
runs on that store as a separate process, as it would for a robot on another machine; the
client is this process, on a real gRPC channel over 127.0.0.1.

Requests: 2,000 seeded gripper poses around the chair (random positions within 1 m,
random orientations), k = 5, in the object frame.

Modes, all measured in this run:

- **baseline: unary** -- one ``NearestGrasps`` call per pose, each waiting for its answer
  (what a client without the stream would do);
- **1 stream, lock-step** -- one ``StreamNearestGrasps`` stream; the next pose is sent when
  the previous answer is in (a robot that waits): latency is the round trip;
- **1 stream, 8 in flight** -- the client keeps up to 8 poses outstanding (a robot that
  sends without waiting): answers/s is the stream's capacity; latency includes queueing
  behind the requests ahead;
- **10 streams, lock-step** -- ten concurrent robots, each waiting for its answers.

Latency is from handing a request to gRPC to receiving its answer (client clock); the
server's own time per answer (``server_seconds``) is printed beside it. Ratios are against
the unary baseline. Goal (issue 3): p99 <= 3 ms and >= 2,000 answers/s for one stream.

Run: ``.venv/bin/python bench/bench_stream.py`` (or ``sqgrasp bench stream``).
"""

from __future__ import annotations

import os
import queue
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import grpc
import numpy as np
from _common import free_port
from grpc_health.v1 import health_pb2, health_pb2_grpc

from sqgrasp.api import convert
from sqgrasp.core.transforms import matrix_from_pq
from sqgrasp.engine import create_engine
from sqgrasp.evaluation.dataset import SHARED_DATA
from sqgrasp.settings import Settings
from superq.v1 import grasp_planner_pb2, grasp_planner_pb2_grpc

CHAIR = SHARED_DATA / "mp-chair6.obj"  # the shared chair, carried in the repository
N_POSES = 2000
N_STREAMS = 10
WINDOW = 8  # requests in flight on the pipelined stream
K = 5
SEED = 11


def _requests(object_id: str, n: int, seed: int) -> list[grasp_planner_pb2.NearestGraspsRequest]:
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        p = rng.uniform([-1.0, -1.0, 0.0], [1.0, 1.0, 1.2])
        q = rng.normal(size=4)
        r = grasp_planner_pb2.NearestGraspsRequest(object_id=object_id, k=K, seq=i)
        convert.fill_pose(r.gripper_pose, matrix_from_pq(tuple(p), tuple(q / np.linalg.norm(q))))
        out.append(r)
    return out


class Figures:
    """Latencies [s] and server times [s] of one mode, and its wall-clock time [s]."""

    def __init__(self, name: str, latencies: list[float], server: list[float], wall: float) -> None:
        self.name, self.wall = name, wall
        self.lat = np.asarray(latencies)
        self.server = np.asarray(server)

    @property
    def rate(self) -> float:
        return len(self.lat) / self.wall

    def row(self, baseline: Figures | None) -> str:
        p50, p99 = np.percentile(self.lat, [50, 99]) * 1e3
        s50 = float(np.percentile(self.server, 50)) * 1e3
        ratio = f"{self.rate / baseline.rate:5.2f}x" if baseline is not None else "  1.00x"
        return (
            f"{self.name:<26} {len(self.lat):>6} {p50:>8.3f} {p99:>8.3f} {s50:>10.3f} "
            f"{self.rate:>10.0f} {ratio:>8}"
        )


def unary(
    stub: grasp_planner_pb2_grpc.GraspPlannerStub,
    reqs: list[grasp_planner_pb2.NearestGraspsRequest],
) -> Figures:
    lat, srv = [], []
    t0 = time.perf_counter()
    for r in reqs:
        t = time.perf_counter()
        a = stub.NearestGrasps(r, timeout=10)
        lat.append(time.perf_counter() - t)
        srv.append(a.server_seconds)
    return Figures("baseline: unary calls", lat, srv, time.perf_counter() - t0)


def lockstep(
    stub: grasp_planner_pb2_grpc.GraspPlannerStub,
    reqs: list[grasp_planner_pb2.NearestGraspsRequest],
    name: str = "1 stream, lock-step",
) -> Figures:
    """One stream; each request goes out when the previous answer has come back."""
    go: queue.Queue[bool] = queue.Queue()
    sent: dict[int, float] = {}

    def gen() -> Iterator[grasp_planner_pb2.NearestGraspsRequest]:
        for r in reqs:
            sent[r.seq] = time.perf_counter()
            yield r
            go.get()

    lat, srv = [], []
    t0 = time.perf_counter()
    for a in stub.StreamNearestGrasps(gen(), timeout=300):
        lat.append(time.perf_counter() - sent[a.seq])
        srv.append(a.server_seconds)
        go.put(True)
    wall = time.perf_counter() - t0
    assert [len(x) for x in (lat, reqs)] == [len(reqs)] * 2
    return Figures(name, lat, srv, wall)


def pipelined(
    stub: grasp_planner_pb2_grpc.GraspPlannerStub,
    reqs: list[grasp_planner_pb2.NearestGraspsRequest],
    window: int,
) -> Figures:
    """One stream with up to ``window`` requests in flight (a robot that keeps sending)."""
    sent: dict[int, float] = {}
    slots = threading.Semaphore(window)

    def gen() -> Iterator[grasp_planner_pb2.NearestGraspsRequest]:
        for r in reqs:
            slots.acquire()
            sent[r.seq] = time.perf_counter()
            yield r

    lat, srv = [], []
    t0 = time.perf_counter()
    for i, a in enumerate(stub.StreamNearestGrasps(gen(), timeout=300)):
        assert a.seq == reqs[i].seq
        lat.append(time.perf_counter() - sent[a.seq])
        srv.append(a.server_seconds)
        slots.release()
    return Figures(f"1 stream, {window} in flight", lat, srv, time.perf_counter() - t0)


def concurrent(channel: grpc.Channel, object_id: str, n_streams: int, per_stream: int) -> Figures:
    results: list[Figures | BaseException] = [RuntimeError("not run")] * n_streams
    start = threading.Barrier(n_streams + 1)

    def run(i: int) -> None:
        reqs = _requests(object_id, per_stream, SEED + 1 + i)
        stub = grasp_planner_pb2_grpc.GraspPlannerStub(channel)
        start.wait()
        try:
            results[i] = lockstep(stub, reqs)
        except BaseException as err:  # noqa: BLE001 - reported below
            results[i] = err

    threads = [threading.Thread(target=run, args=(i,)) for i in range(n_streams)]
    for t in threads:
        t.start()
    start.wait()
    t0 = time.perf_counter()
    for t in threads:
        t.join()
    wall = time.perf_counter() - t0
    for r in results:
        if isinstance(r, BaseException):
            raise r
    figs = [r for r in results if isinstance(r, Figures)]
    return Figures(
        f"{n_streams} streams, lock-step",
        [x for f in figs for x in f.lat],
        [x for f in figs for x in f.server],
        wall,
    )


def main() -> int:
    if not CHAIR.exists():
        print(f"shared chair missing: {CHAIR}")
        return 1
    with tempfile.TemporaryDirectory(prefix="bench-stream-") as tmp:
        store = os.path.join(tmp, "store")
        t0 = time.perf_counter()
        engine = create_engine(Settings(store=store))
        object_id = engine.upload_mesh(CHAIR.read_bytes(), "obj", 1.0).mesh_id
        plan = engine.plan_grasps(object_id)
        engine.close()
        print(
            f"chair6: {plan.valid} valid of {plan.candidates} candidates on {plan.superquadrics} SQs "
            f"(planned in {time.perf_counter() - t0:.1f} s)"
        )
        port = free_port()
        server = subprocess.Popen(
            [
                str(Path(sys.executable).parent / "sqgrasp"),
                "serve",
                "--service",
                "grasp",
                "--store",
                store,
                "--host",
                "127.0.0.1",
                "--grpc-port",
                str(port),
                "--http-port",
                str(free_port()),
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            env={**os.environ, "SQ_LOG_LEVEL": "WARNING"},
        )
        try:
            channel = grpc.insecure_channel(f"127.0.0.1:{port}")
            grpc.channel_ready_future(channel).result(timeout=60)
            health = health_pb2_grpc.HealthStub(channel).Check(
                health_pb2.HealthCheckRequest(service="")
            )
            assert health.status == health_pb2.HealthCheckResponse.SERVING
            stub = grasp_planner_pb2_grpc.GraspPlannerStub(channel)
            reqs = _requests(object_id, N_POSES, SEED)
            stub.NearestGrasps(reqs[0])  # builds the server's query index
            lockstep(stub, reqs[:200])  # warm-up: threads, connections, caches
            base = unary(stub, reqs)
            rows = [
                lockstep(stub, reqs),
                pipelined(stub, reqs, WINDOW),
                concurrent(channel, object_id, N_STREAMS, N_POSES // 4),
            ]
            channel.close()
        finally:
            server.send_signal(signal.SIGINT)
            server.wait(timeout=30)
    print(
        f"\nStreamNearestGrasps, {N_POSES} poses, k = {K}, loopback, server in its own process "
        f"({os.cpu_count()} CPUs)"
    )
    print(
        f"{'mode':<26} {'answers':>6} {'p50 ms':>8} {'p99 ms':>8} {'server p50':>10} {'answers/s':>10} "
        f"{'vs unary':>8}"
    )
    print(base.row(None))
    for r in rows:
        print(r.row(base))
    one = rows[0]
    p99 = float(np.percentile(one.lat, 99)) * 1e3
    print(
        f"\ngoal for one stream: p99 <= 3 ms (lock-step: {p99:.2f} ms), >= 2000 answers/s "
        f"(lock-step {one.rate:.0f}/s, {WINDOW} in flight {rows[1].rate:.0f}/s)"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

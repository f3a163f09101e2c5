"""The asyncio gRPC server under load, over real channels: many open streams beside health
checks, the admission limits, a client that does not read, and per-stream order."""

from __future__ import annotations

import asyncio
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import grpc
import pytest
from grpc_health.v1 import health_pb2, health_pb2_grpc

from sqgrasp.api import convert
from sqgrasp.api.admission import ServerLimits
from sqgrasp.api.grpc_server import create_server, stop_server
from sqgrasp.core.transforms import matrix_from_pq
from superq.v1 import decomposer_pb2, decomposer_pb2_grpc, grasp_planner_pb2, grasp_planner_pb2_grpc

# The sync server this replaced gave each open stream one of its 32 worker threads.
OLD_THREAD_COUNT = 32
STREAM = "/superq.v1.GraspPlanner/StreamNearestGrasps"


def _request(object_id: str, seq: int, k: int = 5) -> grasp_planner_pb2.NearestGraspsRequest:
    req = grasp_planner_pb2.NearestGraspsRequest(object_id=object_id, k=k, seq=seq)
    x = 0.5 + 0.01 * (seq % 50)
    convert.fill_pose(req.gripper_pose, matrix_from_pq((x, 0.1, 0.4), (0.0, 0.0, 0.0, 1.0)))
    return req


@contextmanager
def _serving(engine: Any, **limits: Any) -> Iterator[int]:
    """A server over ``engine`` with these ServerLimits; yields its port."""
    server, port = create_server(engine, "127.0.0.1:0", limits=ServerLimits(**limits))
    try:
        yield port
    finally:
        stop_server(server, grace=0.2)


@pytest.fixture
def port(engine: Any, object_id: str) -> Iterator[int]:
    with _serving(engine) as p:
        yield p


def test_many_open_streams_do_not_starve_health_or_queries(port: int, object_id: str) -> None:
    """Three times the old thread count of idle open streams: a health check and a query on
    a new channel still answer within their deadlines, and then every stream answers."""
    n_streams = 3 * OLD_THREAD_COUNT

    async def run() -> tuple[float, list[int]]:
        async with grpc.aio.insecure_channel(f"127.0.0.1:{port}") as ch:
            stub = grasp_planner_pb2_grpc.GraspPlannerStub(ch)
            gates = [asyncio.Event() for _ in range(n_streams)]

            async def requests(i: int) -> Any:
                await gates[i].wait()  # open, idle, until the health check has answered
                yield _request(object_id, seq=i)

            calls = [stub.StreamNearestGrasps(requests(i)) for i in range(n_streams)]
            for call in calls:
                await call.wait_for_connection()
            # A second connection, as a load balancer's probe would come.
            async with grpc.aio.insecure_channel(f"127.0.0.1:{port}") as probe:
                t0 = time.perf_counter()
                status = await health_pb2_grpc.HealthStub(probe).Check(
                    health_pb2.HealthCheckRequest(), timeout=2.0
                )
                health_s = time.perf_counter() - t0
                assert status.status == health_pb2.HealthCheckResponse.SERVING
                unary = await grasp_planner_pb2_grpc.GraspPlannerStub(probe).NearestGrasps(
                    _request(object_id, seq=7), timeout=2.0
                )
                assert unary.seq == 7 and unary.grasps
            for gate in gates:
                gate.set()
            seqs = []
            for call in calls:
                answers = [a async for a in call]
                assert len(answers) == 1
                seqs.append(answers[0].seq)
            return health_s, seqs

    health_s, seqs = asyncio.run(run())
    assert health_s < 2.0
    assert seqs == list(range(n_streams))


@pytest.mark.parametrize("inflight", [1, 8])
def test_answers_stay_in_order_per_stream_under_concurrency(
    engine: Any, object_id: str, inflight: int
) -> None:
    """Twelve streams at once, each pipelining 150 requests: each gets its own answers, in
    its own order, equal to the unary answers; with the smallest in-flight limit and a
    larger one."""
    with _serving(engine, max_inflight_per_stream=inflight) as port:
        _check_order(port, object_id)


def _check_order(port: int, object_id: str) -> None:
    n_streams, n = 12, 150

    async def run() -> dict[int, list[Any]]:
        async with grpc.aio.insecure_channel(f"127.0.0.1:{port}") as ch:
            stub = grasp_planner_pb2_grpc.GraspPlannerStub(ch)

            async def one(s: int) -> list[Any]:
                reqs = [_request(object_id, seq=s * 10_000 + i, k=1 + i % 5) for i in range(n)]
                return [a async for a in stub.StreamNearestGrasps(iter(reqs), timeout=60)]

            got = await asyncio.gather(*(one(s) for s in range(n_streams)))
            return dict(enumerate(got))

    answers = asyncio.run(run())
    with grpc.insecure_channel(f"127.0.0.1:{port}") as ch:
        stub = grasp_planner_pb2_grpc.GraspPlannerStub(ch)
        for s, got in answers.items():
            assert [a.seq for a in got] == [s * 10_000 + i for i in range(n)]
            for i in (0, n // 2, n - 1):
                unary = stub.NearestGrasps(_request(object_id, seq=s * 10_000 + i, k=1 + i % 5))
                assert [g.pose for g in got[i].grasps] == [g.pose for g in unary.grasps]


def test_a_due_index_recheck_takes_one_query_to_the_pool_not_every_stream(
    engine: Any, object_id: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The cached index is re-checked against the store every INDEX_REVALIDATE_S (here
    0.1 s; the store slowed to 50 ms a look-up; one blocking thread, so 9 calls may wait for
    it). 48 streams pipelining across several re-checks: every stream gets every answer, in
    order. Before, each query that arrived while a re-check was due went to the pool with
    its own store round trip, and the pool's bounded queue refused that herd
    (RESOURCE_EXHAUSTED "too many blocking calls") on whichever streams came last."""
    import sqgrasp.engine as engine_module

    looked_up = [0]
    real_exists = engine.store.exists

    def slow_exists(artifact_id: str) -> bool:
        looked_up[0] += 1
        time.sleep(0.05)
        return bool(real_exists(artifact_id))

    n_streams, n = 48, 40
    with _serving(engine, blocking_threads=1) as port:
        with grpc.insecure_channel(f"127.0.0.1:{port}") as ch:  # the index is in memory
            grasp_planner_pb2_grpc.GraspPlannerStub(ch).NearestGrasps(_request(object_id, 0))
        monkeypatch.setattr(engine.store, "exists", slow_exists)
        monkeypatch.setattr(engine_module, "INDEX_REVALIDATE_S", 0.1)

        async def run() -> list[list[int]]:
            async with grpc.aio.insecure_channel(f"127.0.0.1:{port}") as ch:
                stub = grasp_planner_pb2_grpc.GraspPlannerStub(ch)

                async def requests(s: int) -> Any:
                    for i in range(n):
                        yield _request(object_id, seq=s * 1000 + i)
                        await asyncio.sleep(0.01)  # ~0.4 s a stream: several re-checks

                async def one(s: int) -> list[int]:
                    call = stub.StreamNearestGrasps(requests(s), timeout=60)
                    return [a.seq async for a in call]

                return list(await asyncio.gather(*(one(s) for s in range(n_streams))))

        got = asyncio.run(run())
    assert got == [[s * 1000 + i for i in range(n)] for s in range(n_streams)]
    assert looked_up[0] >= 2  # re-checks did happen while the streams ran


def test_open_stream_limit_answers_resource_exhausted(engine: Any, object_id: str) -> None:
    with _serving(engine, max_open_streams=2) as port:
        with grpc.insecure_channel(f"127.0.0.1:{port}") as ch:
            stub = grasp_planner_pb2_grpc.GraspPlannerStub(ch)
            release = threading.Event()

            def held(seq: int) -> Iterator[Any]:
                yield _request(object_id, seq)
                release.wait(30)

            open_calls = [stub.StreamNearestGrasps(held(i)) for i in range(2)]
            for call in open_calls:
                assert next(call).seq in (0, 1)  # both open and answering
            with pytest.raises(grpc.RpcError) as e:
                list(stub.StreamNearestGrasps(iter([_request(object_id, 9)]), timeout=10))
            assert e.value.code() == grpc.StatusCode.RESOURCE_EXHAUSTED
            assert "too many open streams" in e.value.details()
            assert "SQ_MAX_OPEN_STREAMS" in e.value.details()
            # Health and unary calls are not streams: they still answer.
            health = health_pb2_grpc.HealthStub(ch).Check(health_pb2.HealthCheckRequest())
            assert health.status == health_pb2.HealthCheckResponse.SERVING
            assert stub.NearestGrasps(_request(object_id, 5), timeout=10).seq == 5
            release.set()
            for call in open_calls:
                list(call)
            # A slot freed: a new stream is admitted.
            assert [a.seq for a in stub.StreamNearestGrasps(iter([_request(object_id, 3)]))] == [3]


def test_heavy_limit_answers_resource_exhausted_and_rest_429(
    port: int, engine: Any, client: Any, chair_ply: bytes, stored: Any
) -> None:
    """With every heavy slot taken (as by running decompositions), an upload is refused at
    once -- RESOURCE_EXHAUSTED on gRPC, 429 on REST -- naming the setting, storing nothing."""
    before = stored()
    with grpc.insecure_channel(f"127.0.0.1:{port}") as ch:
        stub = decomposer_pb2_grpc.DecomposerStub(ch)
        held = [engine.heavy.take() for _ in range(engine.heavy.limit)]
        for slot in held:
            slot.__enter__()
        try:
            t0 = time.perf_counter()
            with pytest.raises(grpc.RpcError) as e:
                stub.UploadMesh(
                    decomposer_pb2.UploadMeshRequest(data=chair_ply, format="ply"), timeout=10
                )
            assert time.perf_counter() - t0 < 5.0  # refused, not queued
            assert e.value.code() == grpc.StatusCode.RESOURCE_EXHAUSTED
            assert "SQ_MAX_HEAVY_JOBS" in e.value.details()
            r = client.post("/v1/meshes", files={"file": ("c.ply", chair_ply)}, data={"scale": "1"})
            assert r.status_code == 429, r.text
            assert r.json()["error"]["code"] == "RESOURCE_EXHAUSTED"
            assert "SQ_MAX_HEAVY_JOBS" in r.json()["error"]["message"]
            assert stored() == before
        finally:
            for slot in held:
                slot.__exit__(None, None, None)
        assert stub.UploadMesh(decomposer_pb2.UploadMeshRequest(data=chair_ply, format="ply"))


@pytest.mark.parametrize("inflight", [1, 4])
def test_a_client_that_does_not_read_is_held_back_then_cut_off(
    engine: Any, object_id: str, inflight: int
) -> None:
    """A client sends as fast as it can and reads nothing: the server answers until the
    transport's windows are full, stops reading (its in-flight limit), so the client's sends
    stall, and once an answer has waited the write timeout it ends the stream with
    RESOURCE_EXHAUSTED. Unbounded, the flood would have sent its 200,000 requests."""
    with _serving(engine, max_inflight_per_stream=inflight, stream_write_timeout_s=1.0) as port:
        sent = [0]

        def flood() -> Iterator[Any]:
            for i in range(200_000):
                sent[0] = i + 1
                yield _request(object_id, i, k=100)  # the most grasps an answer holds

        with grpc.insecure_channel(f"127.0.0.1:{port}") as ch:
            stub = grasp_planner_pb2_grpc.GraspPlannerStub(ch)
            assert stub.NearestGrasps(_request(object_id, 0, k=100)).grasps  # index loaded
            call = stub.StreamNearestGrasps(flood(), timeout=60)
            time.sleep(5.0)  # reading nothing, well past the write timeout
            got = 0
            with pytest.raises(grpc.RpcError) as e:
                for _ in call:
                    got += 1
            assert e.value.code() == grpc.StatusCode.RESOURCE_EXHAUSTED, e.value.details()
            assert "read no answer for 1 s" in e.value.details()
            assert "SQ_MAX_INFLIGHT_PER_STREAM" in e.value.details()
            # What the windows and the client's send buffers held: bounded, nowhere near
            # the flood (20,363 requests sent on an idle 2-core machine, fewer under load).
            assert got < 5_000 and sent[0] < 50_000, (got, sent[0])

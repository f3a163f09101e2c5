"""Warm replicas (issue 14): a replica started on a store where another one answered
queries loads the most recently used objects' query indexes in the background, so its first
nearest answer comes from a warm index; on the local store and on a real Redis."""

from __future__ import annotations

import time
from collections.abc import Iterator
from typing import Any

import grpc
import pytest
import redis
from prometheus_client import CollectorRegistry, generate_latest

from sqgrasp.api import convert
from sqgrasp.api.grpc_server import create_server, stop_server
from sqgrasp.api.serve import RecentWarmer, WarmCollector, recent_warmer, warm_replica
from sqgrasp.core.gripper import SPOT
from sqgrasp.core.transforms import matrix_from_pq
from sqgrasp.engine import Engine, create_engine
from sqgrasp.settings import Settings
from superq.v1 import grasp_planner_pb2, grasp_planner_pb2_grpc

# The session's redis-server is shared; this test's objects live in a database of their own.
REDIS_DB = 9
WARM_TIMEOUT_S = 60.0


@pytest.fixture(params=["local", "redis"])
def store_url(request: pytest.FixtureRequest, tmp_path: Any) -> Iterator[str]:
    if request.param == "local":
        yield str(tmp_path / "store")
        return
    base = request.getfixturevalue("redis_url")
    url = f"{base.rsplit('/', 1)[0]}/{REDIS_DB}"
    client = redis.Redis.from_url(url)
    client.flushdb()
    yield url
    client.flushdb()
    client.close()


def _planned_ids(engine: Any, object_id: str) -> list[str]:
    """The artifacts a query on the object needs: mesh, SDF, superquadrics, spot grasp set."""
    return [
        object_id,
        engine.sdf_id(object_id),
        engine.superquadrics_id(object_id),
        engine.grasp_set_id(object_id, SPOT),
    ]


@pytest.fixture
def planned(engine: Any, object_id: str, store_url: str) -> str:
    """``store_url`` holding the contract chair, planned (copied from the session's store:
    the same artifacts, without planning the chair again)."""
    target = create_engine(Settings(store=store_url)).store
    for aid in _planned_ids(engine, object_id):
        target.put_if_absent(aid, engine.store.get(aid), engine.store.metadata(aid))
    return store_url


def _nearest(port: int, object_id: str) -> grasp_planner_pb2.NearestGraspsResponse:
    req = grasp_planner_pb2.NearestGraspsRequest(object_id=object_id, k=3, seq=1)
    convert.fill_pose(req.gripper_pose, matrix_from_pq((0.5, 0.1, 0.4), (0.0, 0.0, 0.0, 1.0)))
    with grpc.insecure_channel(f"127.0.0.1:{port}") as ch:
        return grasp_planner_pb2_grpc.GraspPlannerStub(ch).NearestGrasps(req, timeout=60)


def _replica(
    settings: Settings, poll_s: float = 0.0
) -> tuple[Engine, RecentWarmer, CollectorRegistry]:
    """A replica's warm-up as ``sqgrasp serve --service grasp`` does it (the warmer is
    started there once its gRPC server is up; the tests here start their servers later);
    ``poll_s``: SQ_WARM_POLL_S (0 here unless a test looks again)."""
    engine = create_engine(settings)
    warm_replica(engine, ("grasp",))
    settings = settings.model_copy(update={"warm_poll_s": poll_s})
    warmer = recent_warmer(engine, settings, ("grasp",)).start()
    registry = CollectorRegistry()
    registry.register(WarmCollector(engine, warmer))
    return engine, warmer, registry


def test_a_new_replica_answers_the_recently_used_object_from_a_warm_index(
    planned: str, object_id: str
) -> None:
    settings = Settings(store=planned)
    # The first replica starts on a store nobody has queried: nothing to warm.
    first, warmer, _ = _replica(settings)
    assert warmer.done.wait(WARM_TIMEOUT_S) and warmer.warmed == []
    server, port = create_server(first, "127.0.0.1:0", ("grasp",))
    try:
        answer = _nearest(port, object_id)
    finally:
        stop_server(server, grace=0.2)
        first.close()  # flushes the recorded use to the store
    assert answer.grasps
    assert first.index_loads == {"query": 1}  # it built the index on that request

    second, warmer, registry = _replica(settings)
    assert warmer.done.wait(WARM_TIMEOUT_S)
    assert warmer.warmed == [object_id]
    server, port = create_server(second, "127.0.0.1:0", ("grasp",))
    try:
        again = _nearest(port, object_id)
    finally:
        stop_server(server, grace=0.2)
        second.close()
    assert [g.pose for g in again.grasps] == [g.pose for g in answer.grasps]
    # Its first answer came from the warmed index: no index was built for the request.
    assert second.index_loads == {"recent": 1}
    metrics = generate_latest(registry).decode()
    assert 'sqgrasp_query_index_loads_total{cause="recent"} 1.0' in metrics
    assert "sqgrasp_warm_recent_objects 1.0" in metrics
    assert "sqgrasp_warm_recent_done 1.0" in metrics


def test_warming_skips_what_is_gone_and_can_be_turned_off(
    engine: Any, planned: str, object_id: str
) -> None:
    settings = Settings(store=planned)
    user = create_engine(settings)
    user.plan_grasps(object_id)  # stored already: a use, recorded
    user.close()

    off, warmer, _ = _replica(Settings(store=planned, warm_recent=0))
    assert warmer.done.wait(WARM_TIMEOUT_S) and warmer.warmed == []
    assert off.index_loads == {}

    # The superquadrics vanish (evicted, expired, corrupt): the grasp set is still listed as
    # recently used, but its index cannot be built; the replica starts and warms nothing.
    user.store._delete(engine.superquadrics_id(object_id))  # noqa: SLF001
    cold, warmer, _ = _replica(settings)
    assert warmer.done.wait(WARM_TIMEOUT_S) and warmer.warmed == []
    assert cold.index_loads == {}
    assert cold.ready()


def test_a_running_replica_warms_an_object_another_replica_began_to_use(
    planned: str, object_id: str
) -> None:
    """A replica started before anyone used the chair warms nothing at start; once another
    replica answers a query on it, the running one loads its index within a few looks
    (SQ_WARM_POLL_S, here 0.2 s), and its own first answer then builds nothing."""
    settings = Settings(store=planned)
    running, warmer, registry = _replica(settings, poll_s=0.2)
    try:
        assert warmer.done.wait(WARM_TIMEOUT_S) and warmer.warmed == []
        other = create_engine(settings)
        other.nearest_grasps(object_id, matrix_from_pq((0.5, 0.1, 0.4), (0.0, 0.0, 0.0, 1.0)))
        other.close()  # flushes the recorded use to the store
        deadline = time.monotonic() + WARM_TIMEOUT_S
        while warmer.later != [object_id] and time.monotonic() < deadline:
            time.sleep(0.05)
        assert warmer.later == [object_id]
        assert running.index_loads == {"recent": 1}
        server, port = create_server(running, "127.0.0.1:0", ("grasp",))
        try:
            assert _nearest(port, object_id).grasps
        finally:
            stop_server(server, grace=0.2)
        assert running.index_loads == {"recent": 1}  # no build for the request
        metrics = generate_latest(registry).decode()
        assert 'sqgrasp_query_index_loads_total{cause="recent"} 1.0' in metrics
    finally:
        warmer.stop()
        running.close()

"""Client against a real gRPC server: known answers, frames, seq matching, reconnection."""

from __future__ import annotations

import asyncio
import time

import numpy as np
import pytest
from bar_planner import BAR_HEIGHT, BAR_ID, HALF_FINGER, TOP_DOWN, RestartableServer
from scipy.spatial.transform import Rotation

from sqgrasp.core.errors import InvalidInput, NotFound
from sqgrasp.robot.aio_client import AsyncGraspPlannerClient
from sqgrasp.robot.answers import SeqBook
from sqgrasp.robot.client import GraspPlannerClient
from sqgrasp.robot.connection import BackoffPolicy, ConnectionConfig
from superq.v1 import grasp_planner_pb2


def hand_above(y: float, world_from_object: np.ndarray | None = None) -> np.ndarray:
    """A top-down hand pose 5 cm above the bar's top-down grasp at object y."""
    t = np.eye(4)
    t[:3, :3] = TOP_DOWN
    t[:3, 3] = (0.0, y, BAR_HEIGHT + HALF_FINGER + 0.05)
    return t if world_from_object is None else world_from_object @ t


def expected_grasp(y: float, world_from_object: np.ndarray) -> np.ndarray:
    g = np.eye(4)
    g[:3, :3] = TOP_DOWN
    g[:3, 3] = (0.0, y, BAR_HEIGHT + HALF_FINGER)
    return world_from_object @ g


def object_pose() -> np.ndarray:
    t = np.eye(4)
    t[:3, :3] = Rotation.from_euler("z", 35, degrees=True).as_matrix()
    t[:3, 3] = (1.2, -0.4, 0.0)
    return t


def config(address: str) -> ConnectionConfig:
    return ConnectionConfig(
        address=address, timeout_s=5.0, backoff=BackoffPolicy(initial_s=0.02, max_s=0.2, seed=7)
    )


def test_unary_nearest_in_world_frame(bar_server: RestartableServer) -> None:
    obj = object_pose()
    with GraspPlannerClient(config=config(bar_server.address)) as client:
        assert client.ensure_object(BAR_ID) == BAR_ID
        ans = client.nearest(BAR_ID, hand_above(0.2, obj), obj, k=3)
    assert len(ans.grasps) == 3
    np.testing.assert_allclose(ans.grasps[0].world_from_grasp, expected_grasp(0.2, obj), atol=1e-9)
    assert ans.grasps[0].translation_distance == pytest.approx(0.05)
    np.testing.assert_allclose(ans.world_from_hand, hand_above(0.2, obj))


def test_unknown_object_is_not_found(bar_server: RestartableServer) -> None:
    with GraspPlannerClient(config=config(bar_server.address)) as client:
        with pytest.raises(NotFound, match="unknown object"):
            client.ensure_object("mesh:sha256:nope")
        with pytest.raises(InvalidInput, match="object_id or a mesh"):
            client.ensure_object()


def test_stream_answers_match_their_own_poses(bar_server: RestartableServer) -> None:
    obj = object_pose()
    ys = [-0.3, 0.1, 0.3, -0.1, 0.0, 0.2] * 5
    with GraspPlannerClient(config=config(bar_server.address)) as client:
        with client.stream(BAR_ID, k=2) as stream:
            answers = list(stream.follow((hand_above(y, obj), obj) for y in ys))
            seqs = [stream.submit(hand_above(y, obj), obj) for y in ys[:4]]  # pipelined
            pipelined = [stream.get(s) for s in seqs]
    assert [a.seq for a in answers] == list(range(1, len(ys) + 1))
    for y, a in zip(ys, answers, strict=True):
        np.testing.assert_allclose(a.grasps[0].world_from_grasp, expected_grasp(y, obj), atol=1e-9)
    for y, a in zip(ys[:4], pipelined, strict=True):
        np.testing.assert_allclose(a.grasps[0].world_from_grasp, expected_grasp(y, obj), atol=1e-9)


def test_seq_book_never_delivers_stale_or_replayed_answers() -> None:
    book = SeqBook()
    eye = np.eye(4)
    for _ in range(3):
        book.add(BAR_ID, eye, eye, 5, "spot", 0.0)
    resp = grasp_planner_pb2.NearestGraspsResponse
    assert book.deliver(resp(seq=99)) is None  # unknown seq
    assert book.deliver(resp(seq=2)).seq == 2
    assert book.deliver(resp(seq=1)) is None  # older than a delivered one
    assert book.deliver(resp(seq=2)) is None  # replayed
    assert 1 in book.superseded
    book.add(BAR_ID, eye, eye, 5, "spot", 0.0)  # seq 4 while 3 is still pending
    assert book.resend_after_reconnect().seq == 4
    assert 3 in book.superseded and list(book.pending) == [4]
    assert book.deliver(resp(seq=4)).seq == 4
    assert book.dropped == 3


def test_stream_resumes_with_fresh_answers_after_a_server_restart(
    bar_server: RestartableServer,
) -> None:
    obj = object_pose()
    with GraspPlannerClient(config=config(bar_server.address)) as client:
        stream = client.stream(BAR_ID, k=1)
        before = [stream.query(hand_above(y, obj), obj) for y in (-0.3, -0.2, -0.1)]
        bar_server.stop()
        # Poses keep coming while the server is down; only the newest may be answered.
        during = [stream.submit(hand_above(y, obj), obj) for y in (0.0, 0.1)]
        time.sleep(0.3)
        bar_server.start()
        resumed = stream.get(during[-1], timeout=10.0)
        np.testing.assert_allclose(
            resumed.grasps[0].world_from_grasp, expected_grasp(0.1, obj), atol=1e-9
        )
        after = [stream.query(hand_above(y, obj), obj) for y in (0.2, 0.3)]
        assert stream.reconnects >= 1
        assert stream.latest().seq == after[-1].seq
        stream.close()
    seqs = [a.seq for a in before + [resumed] + after]
    assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)
    for y, a in zip((0.2, 0.3), after, strict=True):
        np.testing.assert_allclose(a.grasps[0].world_from_grasp, expected_grasp(y, obj), atol=1e-9)


def test_asyncio_client_streams_and_reconnects(bar_server: RestartableServer) -> None:
    obj = object_pose()

    async def main() -> None:
        async with AsyncGraspPlannerClient(config=config(bar_server.address)) as client:
            assert await client.ensure_object(BAR_ID) == BAR_ID
            unary = await client.nearest(BAR_ID, hand_above(-0.2, obj), obj, k=1)
            np.testing.assert_allclose(
                unary.grasps[0].world_from_grasp, expected_grasp(-0.2, obj), atol=1e-9
            )
            async with client.stream(BAR_ID, k=1) as stream:

                async def poses():
                    for y in (-0.3, 0.0, 0.3):
                        yield hand_above(y, obj), obj

                got = [a async for a in stream.follow(poses())]
                assert [a.seq for a in got] == [1, 2, 3]
                np.testing.assert_allclose(
                    got[2].grasps[0].world_from_grasp, expected_grasp(0.3, obj), atol=1e-9
                )
                await asyncio.to_thread(bar_server.stop)
                seq = await stream.submit(hand_above(0.1, obj), obj)
                await asyncio.sleep(0.2)
                await asyncio.to_thread(bar_server.start)
                resumed = await stream.get(seq, timeout=10.0)
                assert resumed.seq == seq and stream.reconnects >= 1
                np.testing.assert_allclose(
                    resumed.grasps[0].world_from_grasp, expected_grasp(0.1, obj), atol=1e-9
                )
                fresh = await stream.query(hand_above(-0.1, obj), obj)
                assert fresh.seq > seq

    asyncio.run(asyncio.wait_for(main(), timeout=30))


def test_connection_config_from_env_and_checks() -> None:
    cfg = ConnectionConfig.from_env(
        environ={"SQ_ROBOT_ADDRESS": "grasps:6000", "SQ_ROBOT_TIMEOUT_S": "2.5"}
    )
    assert cfg.address == "grasps:6000" and cfg.timeout_s == 2.5 and not cfg.tls
    with pytest.raises(InvalidInput, match="host:port"):
        ConnectionConfig(address="nohost").check()
    with pytest.raises(InvalidInput, match="needs TLS"):
        ConnectionConfig(token="secret").check()
    assert ConnectionConfig(tls=True, token="t").credentials() is not None
    delays = list(BackoffPolicy(initial_s=0.1, max_s=0.4, jitter=0.0, max_attempts=4).delays())
    assert delays == [0.1, 0.2, 0.4, 0.4]

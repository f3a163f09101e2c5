"""A real redis-server (the artifact store) killed and restarted under live traffic.

- With the AOF on (the compose file's setting), an outage: 10 gRPC streams keep answering
  from memory, every answer in order; REST store reads answer 503 with Retry-After on a
  keep-alive connection that stays open; gRPC reads answer UNAVAILABLE; everything answers
  normally again when Redis is back, without a restart of the service.
- Without persistence, a restart empties the store: the service's in-memory query index
  stops answering for an object the store no longer has (one view: REST and gRPC both say
  NOT_FOUND), and uploading the mesh again makes it plannable again.

The services are the real REST app under uvicorn and the real gRPC server, on the loopback.
"""

from __future__ import annotations

import http.client
import json
import queue
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import grpc
import pytest
import uvicorn
from reliability_helpers import RedisServer, free_port, wait_for

from sqgrasp.api.grpc_server import create_server, stop_server
from sqgrasp.api.rest import create_app
from sqgrasp.core.mesh_io import mesh_to_bytes
from sqgrasp.core.shapes import box_chair
from sqgrasp.engine import INDEX_REVALIDATE_S, create_engine
from sqgrasp.settings import Settings
from superq.v1 import decomposer_pb2, decomposer_pb2_grpc, grasp_planner_pb2, grasp_planner_pb2_grpc

pytestmark = [pytest.mark.integration, pytest.mark.slow]

STREAMS = 10
OUTAGE_S = 5.0


@dataclass
class Service:
    """The REST app (uvicorn, port ``http_port``) and the gRPC server over one Engine."""

    engine: Any
    http_port: int
    channel: grpc.Channel
    mesh_id: str = ""

    def rest(self) -> http.client.HTTPConnection:
        return http.client.HTTPConnection("127.0.0.1", self.http_port, timeout=10)


@contextmanager
def running_service(redis_url: str) -> Iterator[Service]:
    """The services over a RedisStore on ``redis_url``, the box chair uploaded and planned."""
    engine = create_engine(Settings(store=redis_url))
    grpc_server, grpc_port = create_server(engine, "127.0.0.1:0")
    port = free_port()
    http = uvicorn.Server(
        uvicorn.Config(
            create_app(engine), host="127.0.0.1", port=port, log_config=None, lifespan="off"
        )
    )
    thread = threading.Thread(target=http.run, daemon=True)
    thread.start()
    wait_for(lambda: http.started, 20, "uvicorn to start")
    channel = grpc.insecure_channel(f"127.0.0.1:{grpc_port}")
    svc = Service(engine, port, channel)
    try:
        svc.mesh_id = engine.upload_mesh(mesh_to_bytes(box_chair(), "ply"), "ply").mesh_id
        engine.plan_grasps(svc.mesh_id)
        yield svc
    finally:
        channel.close()
        http.should_exit = True
        thread.join(timeout=10)
        stop_server(grpc_server, grace=0.5)
        engine.close()


def _request(seq: int, object_id: str) -> grasp_planner_pb2.NearestGraspsRequest:
    req = grasp_planner_pb2.NearestGraspsRequest(object_id=object_id, seq=seq, k=3)
    p, q = req.gripper_pose.position, req.gripper_pose.orientation
    p.x, p.y, p.z = 0.6 + 0.001 * (seq % 50), 0.0, 0.4
    q.w = 1.0
    return req


class Stream:
    """One lock-step StreamNearestGrasps: sends request seq n after answer n - 1 arrived,
    until told to stop; records every answer's seq and any error."""

    def __init__(self, channel: grpc.Channel, object_id: str) -> None:
        self.stub = grasp_planner_pb2_grpc.GraspPlannerStub(channel)
        self.object_id = object_id
        self.seqs: list[int] = []
        self.error: grpc.RpcError | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        requests: queue.Queue[Any] = queue.Queue()
        responses = self.stub.StreamNearestGrasps(iter(requests.get, None))
        try:
            seq = 1
            while not self._stop.is_set():
                requests.put(_request(seq, self.object_id))
                answer = next(responses)
                self.seqs.append(answer.seq)
                assert answer.grasps, answer
                seq += 1
                time.sleep(0.01)
        except grpc.RpcError as err:
            self.error = err
        finally:
            requests.put(None)

    def start(self) -> Stream:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=20)


def _get(conn: http.client.HTTPConnection, path: str) -> tuple[int, dict[str, str], dict]:
    conn.request("GET", path)
    r = conn.getresponse()
    body = json.loads(r.read() or b"{}")
    return r.status, {k.lower(): v for k, v in r.getheaders()}, body


def test_an_outage_under_live_streams_answers_503_keeps_connections_and_recovers(
    tmp_path: Path,
) -> None:
    redis_server = RedisServer(tmp_path, appendonly=True)  # as docker-compose.yml runs it
    redis_server.start()
    try:
        with running_service(redis_server.url) as service:
            _outage(service, redis_server)
    finally:
        redis_server.stop()


def _outage(service: Service, redis_server: RedisServer) -> None:
    mesh_path = f"/v1/meshes/{service.mesh_id}"
    decomposer = decomposer_pb2_grpc.DecomposerStub(service.channel)
    get_mesh = decomposer_pb2.GetMeshRequest(mesh_id=service.mesh_id)
    conn = service.rest()
    assert _get(conn, mesh_path)[0] == 200
    sock = conn.sock
    planner = grasp_planner_pb2_grpc.GraspPlannerStub(service.channel)
    assert planner.NearestGrasps(_request(0, service.mesh_id)).grasps  # the index is built
    streams = [Stream(service.channel, service.mesh_id).start() for _ in range(STREAMS)]
    wait_for(lambda: all(len(s.seqs) > 5 or s.error for s in streams), 60, "the streams to run")
    assert not [s.error for s in streams if s.error]
    time.sleep(1.5)  # the AOF is fsynced every second: the planned set is on disk
    redis_server.stop()
    t0 = time.monotonic()
    during: list[int] = []
    while time.monotonic() - t0 < OUTAGE_S:
        status, headers, body = _get(conn, mesh_path)
        during.append(status)
        assert status == 503, (status, body)
        assert body["error"]["code"] == "UNAVAILABLE" and int(headers["retry-after"]) >= 1
        assert "redis://" not in body["error"]["message"]
        with pytest.raises(grpc.RpcError) as err:
            decomposer.GetMesh(get_mesh, timeout=10)
        assert err.value.code() == grpc.StatusCode.UNAVAILABLE, err.value
        time.sleep(0.2)
    counts = [len(s.seqs) for s in streams]
    redis_server.start()  # the same port and directory: the AOF is replayed
    # Recovery by itself: the same keep-alive connection, the same channel.
    wait_for(lambda: _get(conn, mesh_path)[0] == 200, 10, "REST to recover")
    assert conn.sock is sock, "the keep-alive connection was dropped"
    assert decomposer.GetMesh(get_mesh, timeout=10).mesh_id == service.mesh_id
    time.sleep(0.5)
    for s in streams:
        s.stop()
    for s, before in zip(streams, counts, strict=True):
        assert s.error is None, s.error
        assert s.seqs == list(range(1, len(s.seqs) + 1)), "an answer was lost or out of order"
        assert len(s.seqs) > before, "a stream stopped answering during the outage"
    assert len(during) >= 10
    answered = sum(len(s.seqs) for s in streams)
    print(
        f"\noutage {OUTAGE_S} s: {len(during)} REST reads, all 503; {STREAMS} streams, "
        f"{answered} answers, 0 lost or out of order; one keep-alive connection throughout"
    )


def test_a_restart_without_persistence_gives_one_view_not_answers_from_memory(
    redis_server: RedisServer,
) -> None:
    with running_service(redis_server.url) as service:
        _restart_empty(service, redis_server)


def _restart_empty(service: Service, redis_server: RedisServer) -> None:
    mesh_path = f"/v1/meshes/{service.mesh_id}"
    planner = grasp_planner_pb2_grpc.GraspPlannerStub(service.channel)
    assert planner.NearestGrasps(_request(1, service.mesh_id)).grasps  # the index is cached
    redis_server.stop()
    redis_server.start()  # empty: no AOF, no snapshot
    t0 = time.monotonic()
    conn = service.rest()
    status, _, body = _get(conn, mesh_path)
    assert status == 404 and body["error"]["code"] == "NOT_FOUND", body

    def nearest_code() -> grpc.StatusCode:
        try:
            planner.NearestGrasps(_request(2, service.mesh_id))
            return grpc.StatusCode.OK
        except grpc.RpcError as err:
            return err.code()

    code = wait_for(
        lambda: (c := nearest_code()) != grpc.StatusCode.OK and c, 10, "nearest to stop"
    )
    assert code == grpc.StatusCode.NOT_FOUND
    assert time.monotonic() - t0 <= INDEX_REVALIDATE_S + 2.0
    # Uploading the mesh again repairs the store: planning and queries work again.
    service.engine.upload_mesh(mesh_to_bytes(box_chair(), "ply"), "ply")
    assert planner.NearestGrasps(_request(3, service.mesh_id)).grasps
    assert _get(service.rest(), mesh_path)[0] == 200  # (uvicorn closes idle ones after 5 s)
    decomposer = decomposer_pb2_grpc.DecomposerStub(service.channel)
    assert decomposer.GetMesh(decomposer_pb2.GetMeshRequest(mesh_id=service.mesh_id)).mesh_id

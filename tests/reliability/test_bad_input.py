"""The bad-input table of issue 15, on REST and on gRPC: each probe gets its 4xx /
INVALID_ARGUMENT (or the documented other status), a message that names what is wrong, and
leaves the store exactly as it was. Then hypothesis: truncated meshes and arbitrary poses.

Real parts: the REST app (TestClient, and uvicorn for the chunked upload), an in-process
gRPC server with a real channel, a local store whose files are listed before and after.
Heavy jobs go to a real RQ queue on the session's redis-server with no worker, so they stay
queued (counted by the per-client limit) without using the CPU.
"""

from __future__ import annotations

import math
import select
import socket
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import grpc
import pytest
import uvicorn
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from reliability_helpers import free_port, wait_for

from sqgrasp.api import rest
from sqgrasp.api.grpc_server import create_server, stop_server
from sqgrasp.core.errors import InvalidInput
from sqgrasp.core.mesh_io import load_mesh_bytes, mesh_to_bytes
from sqgrasp.core.shapes import box_chair
from sqgrasp.engine import Engine
from sqgrasp.jobs.rq_queue import RQJobQueue
from sqgrasp.settings import Settings
from sqgrasp.store import open_store
from superq.v1 import (
    common_pb2,
    decomposer_pb2,
    decomposer_pb2_grpc,
    grasp_planner_pb2,
    grasp_planner_pb2_grpc,
)

CHAIR = box_chair()
OBJ = mesh_to_bytes(CHAIR, "obj")
OFF = mesh_to_bytes(CHAIR, "off")
PLY_ASCII = CHAIR.export(file_type="ply", encoding="ascii")


def _cut_obj() -> bytes:
    return OBJ.rstrip()[:-3]  # the last face loses its last index's digits


def _off_short() -> bytes:
    head, rest_ = OFF.split(b"\n", 2)[0:2], OFF.split(b"\n", 2)[2]
    n_v, n_f, n_e = head[1].split()
    return b"\n".join([head[0], b"%d %d %s" % (int(n_v), int(n_f) + 5, n_e), rest_])


def _ply_short() -> bytes:
    return PLY_ASCII.replace(b"element face 72", b"element face 80")


BAD_MESHES = {
    "obj ends mid-record": (_cut_obj(), "obj", "ends mid-record"),
    "off face count": (_off_short(), "off", "header declares 48 vertices and 77 faces"),
    "ply face count": (_ply_short(), "ply", "header declares 48 vertices and 80 faces"),
}


@pytest.fixture(scope="module")
def svc(tmp_path_factory: pytest.TempPathFactory, redis_url: str) -> Iterator[dict[str, Any]]:
    store = tmp_path_factory.mktemp("bad-input-store")
    # A queue of its own on the session's Redis, with no worker: heavy jobs stay queued.
    queue = RQJobQueue(redis_url, queue_name=f"bad-input-{time.time_ns()}")
    engine = Engine(open_store(str(store)), queue, Settings(store=str(store)))
    mesh_id = engine.upload_mesh(mesh_to_bytes(CHAIR, "ply"), "ply").mesh_id
    engine.plan_grasps(mesh_id)
    server, port = create_server(engine, "127.0.0.1:0")
    channel = grpc.insecure_channel(f"127.0.0.1:{port}")
    app = rest.create_app(engine)
    with TestClient(app, raise_server_exceptions=False) as client:
        yield {
            "engine": engine,
            "store": store,
            "mesh_id": mesh_id,
            "client": client,
            "app": app,
            "decomposer": decomposer_pb2_grpc.DecomposerStub(channel),
            "planner": grasp_planner_pb2_grpc.GraspPlannerStub(channel),
        }
    channel.close()
    stop_server(server, grace=0.5)
    engine.close()


def _files(store: Path) -> set[str]:
    return {str(p.relative_to(store)) for p in store.rglob("*") if p.is_file()}


def _rest_error(r: Any, status: int, code: str, says: str) -> None:
    assert r.status_code == status, r.text
    err = r.json()["error"]
    assert err["code"] == code and says in err["message"], err


def _grpc_error(call: Any, code: grpc.StatusCode, says: str) -> None:
    with pytest.raises(grpc.RpcError) as e:
        call()
    assert e.value.code() == code and says in e.value.details(), e.value


@pytest.mark.parametrize("name", list(BAD_MESHES))
def test_truncated_meshes_are_refused_on_both_protocols_and_store_nothing(
    svc: dict[str, Any], name: str
) -> None:
    data, fmt, says = BAD_MESHES[name]
    before = _files(svc["store"])
    r = svc["client"].post("/v1/meshes", files={"file": (f"m.{fmt}", data)})
    _rest_error(r, 400, "INVALID_ARGUMENT", says)
    req = decomposer_pb2.UploadMeshRequest(data=data, format=fmt)
    _grpc_error(lambda: svc["decomposer"].UploadMesh(req), grpc.StatusCode.INVALID_ARGUMENT, says)
    assert _files(svc["store"]) == before


def _nearest_body(**pose: float) -> dict[str, Any]:
    p = {"x": 0.6, "y": 0.0, "z": 0.4}
    q = {"w": 1.0, "x": 0.0, "y": 0.0, "z": 0.0}
    for k, v in pose.items():
        (p if k.startswith("p") else q)[k[1:]] = v
    return {"gripperPose": {"position": p, "orientation": q}}


def _nearest_request(mesh_id: str, body: dict[str, Any]) -> Any:
    """The gRPC request of a REST nearest body (built field by field: NaN and infinities
    have no JSON form)."""
    req = grasp_planner_pb2.NearestGraspsRequest(object_id=mesh_id)
    pose = body["gripperPose"]
    for k, v in pose["position"].items():
        setattr(req.gripper_pose.position, k, v)
    for k, v in pose["orientation"].items():
        setattr(req.gripper_pose.orientation, k, v)
    return req


PROBES = {
    # name: (route, body, status, code, says)
    "pose 1e308": (
        "nearest",
        _nearest_body(px=1e308),
        400,
        "gripper_pose.position.x",
    ),
    "gripper finger_width 2e-313": (
        "plan",
        {"gripper": {"preset": "spot", "fingerWidth": 2e-313}},
        400,
        "gripper.finger_width",
    ),
    # REST's body model and gRPC's resolution check each name the field
    "resolution 1": ("decompose", {"resolution": 1}, 400, "resolution"),
    "resolution 600": ("decompose", {"resolution": 600}, 400, "resolution"),
}


@pytest.mark.parametrize("name", list(PROBES))
def test_the_bad_input_table_on_both_protocols_stores_nothing(
    svc: dict[str, Any], name: str
) -> None:
    route, body, status, says = PROBES[name]
    mesh_id = svc["mesh_id"]
    before = _files(svc["store"])
    paths = {
        "nearest": f"/v1/objects/{mesh_id}/grasps:nearest",
        "plan": f"/v1/objects/{mesh_id}/grasps",
        "decompose": f"/v1/meshes/{mesh_id}/superquadrics",
    }
    r = svc["client"].post(paths[route], json=body)
    _rest_error(r, status, "INVALID_ARGUMENT", says)
    if route == "nearest":
        call = lambda: svc["planner"].NearestGrasps(_nearest_request(mesh_id, body))  # noqa: E731
    elif route == "plan":
        req = grasp_planner_pb2.PlanGraspsRequest(
            object_id=mesh_id,
            gripper=common_pb2.GripperSpec(preset="spot", finger_width=2e-313),
        )
        call = lambda: svc["planner"].PlanGrasps(req)  # noqa: E731
    else:
        req = decomposer_pb2.DecomposeRequest(
            mesh_id=mesh_id,
            parameters=decomposer_pb2.DecomposeParameters(resolution=body["resolution"]),
        )
        call = lambda: svc["decomposer"].Decompose(req)  # noqa: E731
    _grpc_error(call, grpc.StatusCode.INVALID_ARGUMENT, says)
    assert _files(svc["store"]) == before


def test_a_high_resolution_is_a_job_and_heavy_jobs_are_limited_per_client(
    svc: dict[str, Any],
) -> None:
    mesh_id, limit = svc["mesh_id"], svc["engine"].settings.heavy_jobs_per_client
    before = _files(svc["store"])
    path = f"/v1/meshes/{mesh_id}/superquadrics"
    over = svc["engine"].settings.inline_resolution_limit + 8
    jobs = []
    for i in range(limit):
        r = svc["client"].post(path, json={"resolution": over + 8 * i})
        assert r.status_code == 202, r.text  # a job, not minutes in a request thread
        jobs.append(r.json()["job"]["id"])
    again = svc["client"].post(path, json={"resolution": over})
    assert again.status_code == 202 and again.json()["job"]["id"] == jobs[0]  # the same job
    r = svc["client"].post(path, json={"resolution": over + 8 * limit})
    _rest_error(r, 429, "RESOURCE_EXHAUSTED", f"the limit is {limit}")
    assert int(r.headers["retry-after"]) >= 1
    # gRPC's peer (127.0.0.1) is another client than the TestClient's: its own limit.
    for i in range(limit + 1):
        req = decomposer_pb2.DecomposeRequest(
            mesh_id=mesh_id,
            parameters=decomposer_pb2.DecomposeParameters(resolution=over + 8 * (i + 10)),
        )
        if i < limit:
            assert svc["decomposer"].Decompose(req).job.state == common_pb2.Job.QUEUED
        else:
            _grpc_error(
                lambda req=req: svc["decomposer"].Decompose(req),
                grpc.StatusCode.RESOURCE_EXHAUSTED,
                f"the limit is {limit}",
            )
    assert _files(svc["store"]) == before


def test_an_upload_over_the_limit_is_cut_off_while_it_streams(
    svc: dict[str, Any], monkeypatch: pytest.MonkeyPatch
) -> None:
    """Content-Length over the limit: 413 before the body is read; chunked: 413 once the
    limit is passed, long before the client has sent everything."""
    limit = 2 * 1024 * 1024
    monkeypatch.setattr(rest, "UPLOAD_BODY_LIMIT", limit)
    port = free_port()
    server = uvicorn.Server(
        uvicorn.Config(svc["app"], host="127.0.0.1", port=port, log_config=None, lifespan="off")
    )
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    before = _files(svc["store"])
    try:
        wait_for(lambda: server.started, 20, "uvicorn")
        head = (
            b"POST /v1/meshes HTTP/1.1\r\nHost: t\r\n"
            b"Content-Type: multipart/form-data; boundary=b\r\n"
        )
        with socket.create_connection(("127.0.0.1", port), timeout=10) as c:
            c.sendall(head + b"Content-Length: %d\r\n\r\n" % (600 * 1024 * 1024))
            assert c.recv(4096).startswith(b"HTTP/1.1 413")
        with socket.create_connection(("127.0.0.1", port), timeout=10) as c:
            c.sendall(head + b"Transfer-Encoding: chunked\r\n\r\n")
            part = b'--b\r\nContent-Disposition: form-data; name="file"; filename="m.obj"\r\n\r\n'
            c.sendall(b"%x\r\n%s\r\n" % (len(part), part))
            chunk = b"v 0 0 0\n" * 8192
            sent, answer, reset = 0, b"", False
            try:
                while sent < 64 * limit and not answer:
                    if select.select([c], [], [], 0)[0]:
                        answer = c.recv(4096)
                        break
                    c.sendall(b"%x\r\n%s\r\n" % (len(chunk), chunk))
                    sent += len(chunk)
            except (ConnectionResetError, BrokenPipeError):
                # The server answered 413 and closed while this client was still sending:
                # the reset can reach the client first, and Linux drops the unread answer
                # with it (seen once in a fresh-clone CI run). Still cut off early.
                reset = True
            assert sent < 16 * limit, sent  # cut off early, not after the whole body
            assert reset or answer.startswith(b"HTTP/1.1 413"), (sent, answer[:80])
            if answer:
                assert answer.startswith(b"HTTP/1.1 413"), (sent, answer[:80])
                assert b"RESOURCE_EXHAUSTED" in answer or b"content-length" in answer
    finally:
        server.should_exit = True
        thread.join(timeout=10)
    assert _files(svc["store"]) == before


# --- hypothesis -------------------------------------------------------------------------------
def _fuzzed(examples: int) -> settings:
    """Hypothesis settings of these fuzz tests: ``examples`` cases drawn the same way each run
    (derandomized, no example database), no deadline and no health check."""
    return settings(
        max_examples=examples,
        deadline=None,
        derandomize=True,
        database=None,
        suppress_health_check=list(HealthCheck),
    )


@st.composite
def meshes(draw: st.DrawFn) -> tuple[bytes, str, int]:
    """A random mesh file (obj, off or ascii ply): (bytes, format, faces)."""
    import numpy as np
    import trimesh

    n = draw(st.integers(4, 30))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    points = rng.uniform(0.0, 0.5, size=(n, 3))
    hull = trimesh.convex.convex_hull(points)
    fmt = draw(st.sampled_from(["obj", "off", "ply"]))
    data = hull.export(file_type="ply", encoding="ascii") if fmt == "ply" else None
    if data is None:
        data = mesh_to_bytes(hull, fmt)
    return data, fmt, len(hull.faces)


@given(mesh=meshes(), cut=st.floats(0.0, 1.0))
@_fuzzed(150)
def test_a_truncated_mesh_is_refused_or_complete(mesh: tuple[bytes, str, int], cut: float) -> None:
    """Any prefix of a mesh file is refused with InvalidInput, or (an OBJ cut exactly between
    two lines, which no check can tell from a smaller file) parsed to at most its faces."""
    data, fmt, faces = mesh
    prefix = data[: int(len(data) * cut)]
    try:
        m = load_mesh_bytes(prefix, fmt)
    except InvalidInput:
        return
    if prefix == data:
        return
    assert fmt == "obj" and prefix.endswith(b"\n"), (fmt, prefix[-40:])
    assert len(m.faces) <= faces


FLOATS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(-2.0, 2.0),
    st.sampled_from([0.0, 1.0, -1.0, 1e308, -1e308, 1e-320, 1e4, 1e4 + 1]),
)


@given(values=st.lists(FLOATS, min_size=7, max_size=7))
@_fuzzed(60)
def test_any_pose_is_answered_finitely_or_refused_naming_the_field(
    svc: dict[str, Any], values: list[float]
) -> None:
    keys = ("px", "py", "pz", "qw", "qx", "qy", "qz")
    body = _nearest_body(**dict(zip(keys, values, strict=True)))
    finite = all(math.isfinite(v) for v in values)
    if finite:
        r = svc["client"].post(f"/v1/objects/{svc['mesh_id']}/grasps:nearest", json=body)
    else:  # JSON has no NaN or Infinity: only gRPC can carry them
        r = None
    try:
        answer = svc["planner"].NearestGrasps(_nearest_request(svc["mesh_id"], body))
    except grpc.RpcError as err:
        assert err.code() == grpc.StatusCode.INVALID_ARGUMENT, err
        assert "gripper_pose" in err.details(), err.details()
        if r is not None:
            _rest_error(r, 400, "INVALID_ARGUMENT", "gripper_pose")
        return
    for g in answer.grasps:
        assert math.isfinite(g.translation_distance) and math.isfinite(g.rotation_distance)
    if r is not None:
        assert r.status_code == 200, r.text

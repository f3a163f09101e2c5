"""Access: the two token scopes on REST and gRPC, no secret in any message or log, and clean
configuration errors (exit status 2 and one line, never a traceback).

The scope checks need no TLS at this level (the interceptor and the middleware are what
decide); test_auth.py covers the token over a real TLS channel.
"""

from __future__ import annotations

import logging
import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import grpc
import pytest
from fastapi.testclient import TestClient
from reliability_helpers import ROOT

from sqgrasp.api.grpc_server import create_server, stop_server
from sqgrasp.api.rest import create_app
from sqgrasp.core.errors import InvalidInput
from sqgrasp.core.mesh_io import mesh_to_bytes
from sqgrasp.core.shapes import box_chair
from sqgrasp.engine import create_engine
from sqgrasp.settings import Settings, load_settings, redact_url
from superq.v1 import decomposer_pb2, decomposer_pb2_grpc, grasp_planner_pb2, grasp_planner_pb2_grpc

BUILD_TOKEN = "build-token-0123456789abcdef"
QUERY_TOKEN = "query-token-0123456789abcdef"
PLY = mesh_to_bytes(box_chair(), "ply")
UNKNOWN = "mesh:sha256:" + "0" * 64


@pytest.fixture(scope="module")
def secured(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, Any]]:
    engine = create_engine(Settings(store=str(tmp_path_factory.mktemp("access-store"))))
    mesh_id = engine.upload_mesh(PLY, "ply").mesh_id
    engine.plan_grasps(mesh_id)
    server, port = create_server(engine, "127.0.0.1:0", token=BUILD_TOKEN, query_token=QUERY_TOKEN)
    channel = grpc.insecure_channel(f"127.0.0.1:{port}")
    app = create_app(engine, token=BUILD_TOKEN, query_token=QUERY_TOKEN)
    with TestClient(app, raise_server_exceptions=False) as client:
        yield {
            "client": client,
            "mesh_id": mesh_id,
            "decomposer": decomposer_pb2_grpc.DecomposerStub(channel),
            "planner": grasp_planner_pb2_grpc.GraspPlannerStub(channel),
        }
    channel.close()
    stop_server(server, grace=0.5)
    engine.close()


def _auth(token: str) -> dict[str, str]:
    return {"authorization": f"Bearer {token}"}


NEAREST = {
    "gripperPose": {
        "position": {"x": 0.6, "y": 0.0, "z": 0.4},
        "orientation": {"w": 1.0, "x": 0.0, "y": 0.0, "z": 0.0},
    }
}


def test_rest_scopes(secured: dict[str, Any], caplog: pytest.LogCaptureFixture) -> None:
    c, mesh_id = secured["client"], secured["mesh_id"]
    caplog.set_level(logging.DEBUG)
    query, build = _auth(QUERY_TOKEN), _auth(BUILD_TOKEN)
    reads = [
        ("get", f"/v1/meshes/{mesh_id}", None),
        ("get", f"/v1/meshes/{mesh_id}/superquadrics", None),
        ("post", f"/v1/objects/{mesh_id}/grasps:nearest", NEAREST),
    ]
    for method, path, body in reads:
        for headers in (query, build):
            r = c.request(method, path, json=body, headers=headers)
            assert r.status_code == 200, (path, r.text)
        r = c.request(method, path, json=body)
        assert r.status_code == 401 and r.json()["error"]["code"] == "UNAUTHENTICATED"
    # Build routes on an unknown mesh: the build token gets past the scope check (404 from
    # the route itself, nothing computed), the query token does not (403).
    builds = [
        ("post", f"/v1/meshes/{UNKNOWN}/superquadrics", {}),
        ("post", f"/v1/objects/{UNKNOWN}/grasps", {}),
        ("post", "/v1/models", {"options": {}}),
    ]
    for method, path, body in builds:
        r = c.request(method, path, json=body, headers=query)
        assert r.status_code == 403, (path, r.text)
        err = r.json()["error"]
        assert err["code"] == "PERMISSION_DENIED" and "build scope" in err["message"], err
        assert c.request(method, path, json=body, headers=build).status_code in (400, 404)
    r = c.post("/v1/meshes", files={"file": ("m.ply", PLY)}, headers=query)
    assert r.status_code == 403
    assert c.post("/v1/meshes", files={"file": ("m.ply", PLY)}, headers=build).status_code == 201
    wrong = c.get(f"/v1/meshes/{mesh_id}", headers=_auth("wrong-token-0123456789"))
    assert wrong.status_code == 401
    for text in (caplog.text, wrong.text, r.text):
        assert BUILD_TOKEN not in text and QUERY_TOKEN not in text
        assert "wrong-token" not in text


def test_a_wrong_method_is_405_with_allow(secured: dict[str, Any]) -> None:
    r = secured["client"].delete(f"/v1/meshes/{secured['mesh_id']}", headers=_auth(BUILD_TOKEN))
    assert r.status_code == 405 and r.headers["allow"] == "GET", (r.status_code, r.headers)
    assert r.json()["error"]["code"] == "UNIMPLEMENTED"


def test_grpc_scopes(secured: dict[str, Any]) -> None:
    mesh_id = secured["mesh_id"]
    dec, planner = secured["decomposer"], secured["planner"]
    query, build = (
        (("authorization", f"Bearer {QUERY_TOKEN}"),),
        (("authorization", f"Bearer {BUILD_TOKEN}"),),
    )
    nearest = grasp_planner_pb2.NearestGraspsRequest(object_id=mesh_id)
    nearest.gripper_pose.position.x, nearest.gripper_pose.position.z = 0.6, 0.4
    nearest.gripper_pose.orientation.w = 1.0
    get_mesh = decomposer_pb2.GetMeshRequest(mesh_id=mesh_id)
    for md in (query, build):
        assert planner.NearestGrasps(nearest, metadata=md).grasps
        assert [a.seq for a in planner.StreamNearestGrasps(iter([nearest] * 3), metadata=md)]
        assert dec.GetMesh(get_mesh, metadata=md).mesh_id == mesh_id
    calls = [
        lambda md: dec.UploadMesh(
            decomposer_pb2.UploadMeshRequest(data=PLY, format="ply"), metadata=md
        ),
        lambda md: dec.Decompose(decomposer_pb2.DecomposeRequest(mesh_id=UNKNOWN), metadata=md),
        lambda md: planner.PlanGrasps(
            grasp_planner_pb2.PlanGraspsRequest(object_id=UNKNOWN), metadata=md
        ),
    ]
    for call in calls:
        with pytest.raises(grpc.RpcError) as err:
            call(query)
        assert err.value.code() == grpc.StatusCode.PERMISSION_DENIED, err.value
        assert "build scope" in err.value.details() and QUERY_TOKEN not in err.value.details()
        try:
            call(build)
        except grpc.RpcError as e:  # past the scope check: the unknown mesh's own answer
            assert e.code() == grpc.StatusCode.NOT_FOUND, e
    with pytest.raises(grpc.RpcError) as err:
        dec.GetMesh(get_mesh)
    assert err.value.code() == grpc.StatusCode.UNAUTHENTICATED


def test_settings_errors_name_the_setting_never_the_secret(tmp_path: Path) -> None:
    cert = tmp_path / "cert.pem"
    cert.write_text("x")
    placeholder = "<your-token-goes-here>"
    for bad in (
        {"api_token": placeholder, "tls_cert_file": str(cert), "tls_key_file": str(cert)},
        {"api_token": "short-secret"},
        {"api_query_token": QUERY_TOKEN},
    ):
        with pytest.raises(InvalidInput, match="bad settings: .*SQ_API_") as e:
            load_settings(**bad)
        for v in bad.values():
            if "token" in v or "secret" in v:
                assert v not in str(e.value)
    with pytest.raises(InvalidInput, match="SQ_TLS_KEY_FILE: no such file"):
        load_settings(tls_cert_file=str(cert), tls_key_file=str(tmp_path / "missing.pem"))
    assert redact_url("redis://:hunter2@redis:6379/0") == "redis://:***@redis:6379/0"
    assert redact_url("redis://u:hunter2@h/0") == "redis://u:***@h/0"
    assert redact_url("redis://h:6379/0") == "redis://h:6379/0"


def test_serve_with_a_missing_tls_file_exits_2_with_one_line_and_no_traceback(
    tmp_path: Path,
) -> None:
    env = {k: v for k, v in os.environ.items() if k in ("PATH", "HOME", "LANG")}
    env.update(
        PYTHONPATH=str(ROOT / "services"),
        SQ_API_TOKEN=BUILD_TOKEN,
        SQ_TLS_CERT_FILE=str(tmp_path / "cert.pem"),
        SQ_TLS_KEY_FILE=str(tmp_path / "key.pem"),
        SQ_STORE=str(tmp_path / "store"),
    )
    r = subprocess.run(
        [sys.executable, "-m", "sqgrasp", "serve"],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert r.returncode == 2, (r.returncode, r.stderr[-2000:])
    assert "Traceback" not in r.stderr, r.stderr
    assert "SQ_TLS_CERT_FILE: no such file" in r.stderr, r.stderr
    assert BUILD_TOKEN not in r.stderr + r.stdout

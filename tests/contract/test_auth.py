"""Bearer token + TLS: a real TLS gRPC server with a self-signed certificate (openssl) and the
robot's own client, and the REST app; calls without the token are refused, health stays open."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import grpc
import numpy as np
import pytest
from fastapi.testclient import TestClient
from grpc_health.v1 import health_pb2, health_pb2_grpc
from pydantic import ValidationError

from sqgrasp.api.auth import bearer_matches
from sqgrasp.api.grpc_server import create_server, stop_server
from sqgrasp.api.rest import create_app
from sqgrasp.core.errors import InvalidInput
from sqgrasp.robot.client import GraspPlannerClient
from sqgrasp.robot.connection import ConnectionConfig, Unauthenticated
from sqgrasp.settings import Settings, load_settings

TOKEN = "s3cret-token-for-tests-0123456789"


@pytest.fixture(scope="module")
def tls_files(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    exe = shutil.which("openssl")
    if exe is None:
        pytest.fail("openssl not installed (Debian: apt-get install openssl)")
    d = tmp_path_factory.mktemp("tls")
    cert, key = d / "cert.pem", d / "key.pem"
    subprocess.run(
        [
            exe,
            "req",
            "-x509",
            "-newkey",
            "rsa:2048",
            "-nodes",
            "-days",
            "1",
            "-subj",
            "/CN=localhost",
            "-addext",
            "subjectAltName=DNS:localhost,IP:127.0.0.1",
            "-keyout",
            str(key),
            "-out",
            str(cert),
        ],
        check=True,
        capture_output=True,
    )
    return cert, key


@pytest.fixture(scope="module")
def tls_server(engine, tls_files):
    cert, key = tls_files
    server, port = create_server(
        engine, "127.0.0.1:0", token=TOKEN, tls=(cert.read_bytes(), key.read_bytes())
    )
    try:
        yield f"localhost:{port}", cert.read_bytes()
    finally:
        stop_server(server, 0.5)


def _client(address: str, roots: bytes, token: str | None) -> GraspPlannerClient:
    return GraspPlannerClient(
        config=ConnectionConfig(
            address=address, tls=True, root_certificates=roots, token=token, timeout_s=20.0
        )
    )


def test_the_robot_client_with_the_token_plans_and_queries_over_tls(tls_server, chair_ply) -> None:
    address, roots = tls_server
    with _client(address, roots, TOKEN) as client:
        object_id = client.ensure_object(mesh_bytes=chair_ply, file_type="ply")
        hand = np.eye(4)
        hand[:3, 3] = [0.0, 0.0, 1.2]
        answer = client.nearest(object_id, hand, k=3)
    assert len(answer.grasps) >= 1


@pytest.mark.parametrize("token", [None, "wrong-token-0123456789abcdef"])
def test_calls_without_the_right_token_are_refused(tls_server, token) -> None:
    address, roots = tls_server
    with (
        _client(address, roots, token) as client,
        pytest.raises(Unauthenticated, match="UNAUTHENTICATED"),
    ):
        client.get_mesh("mesh:sha256:" + "0" * 64)


def test_health_needs_no_token(tls_server) -> None:
    address, roots = tls_server
    with grpc.secure_channel(
        address, grpc.ssl_channel_credentials(root_certificates=roots)
    ) as channel:
        reply = health_pb2_grpc.HealthStub(channel).Check(
            health_pb2.HealthCheckRequest(), timeout=10
        )
    assert reply.status == health_pb2.HealthCheckResponse.SERVING


def test_rest_needs_the_token_except_health_and_docs(engine) -> None:
    client = TestClient(create_app(engine, token=TOKEN))
    refused = client.get("/v1/meshes/mesh:sha256:" + "0" * 64)
    assert refused.status_code == 401
    assert refused.json()["error"]["code"] == "UNAUTHENTICATED"
    assert refused.headers["www-authenticate"].startswith("Bearer")
    assert (
        client.get(
            "/v1/meshes/mesh:sha256:" + "0" * 64,
            headers={"authorization": "Bearer nope-nope-nope-nope"},
        ).status_code
        == 401
    )
    # With the token the route runs (and answers its own 404 for the unknown mesh).
    assert (
        client.get(
            "/v1/meshes/mesh:sha256:" + "0" * 64, headers={"authorization": f"Bearer {TOKEN}"}
        ).status_code
        == 404
    )
    for open_path in ("/healthz", "/readyz", "/openapi.json"):
        assert client.get(open_path).status_code == 200, open_path


def test_bearer_matching() -> None:
    assert bearer_matches(f"Bearer {TOKEN}", TOKEN) and bearer_matches(f"bearer {TOKEN}", TOKEN)
    for bad in (None, "", TOKEN, f"Basic {TOKEN}", f"Bearer {TOKEN}x", "Bearer "):
        assert not bearer_matches(bad, TOKEN)


def test_settings_refuse_a_token_without_tls_and_never_echo_it(tls_files) -> None:
    with pytest.raises(ValidationError, match="needs TLS") as err:
        Settings(api_token=TOKEN)
    assert TOKEN not in str(err.value)
    with pytest.raises(ValidationError, match="go together"):
        Settings(tls_cert_file=str(tls_files[0]))
    with pytest.raises(ValidationError):
        Settings(api_token="short", tls_cert_file=str(tls_files[0]), tls_key_file=str(tls_files[1]))
    s = Settings(api_token=TOKEN, tls_cert_file=str(tls_files[0]), tls_key_file=str(tls_files[1]))
    assert s.tls_pair()[0].startswith(b"-----BEGIN CERTIFICATE-----")
    assert TOKEN not in repr(s)
    # What `sqgrasp serve` shows a user: the setting and the reason, exit status 2, no token.
    with pytest.raises(InvalidInput, match="bad settings: .*needs TLS") as bad:
        load_settings(api_token=TOKEN)
    assert TOKEN not in str(bad.value)

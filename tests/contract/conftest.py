"""Fixtures of the contract tests: one real Engine on a temporary local store, a small
planned object, an in-process gRPC server on port 0 with a real channel, and the REST app."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import grpc
import pytest

from sqgrasp.api.grpc_server import create_server, stop_server
from sqgrasp.api.rest import create_app
from sqgrasp.core.mesh_io import mesh_to_bytes
from sqgrasp.core.shapes import box_chair
from sqgrasp.settings import Settings

# The contract tests decompose at this resolution where the RPC lets them choose (speed);
# grasp planning and queries run at the engine's default resolution.
TEST_RESOLUTION = 32


@pytest.fixture(scope="session")
def engine(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Any]:
    from sqgrasp.engine import create_engine

    e = create_engine(Settings(store=str(tmp_path_factory.mktemp("contract-store"))))
    try:
        yield e
    finally:
        e.close()


@pytest.fixture(scope="session")
def chair_ply() -> bytes:
    """A 72-face box chair (seat 0.45 m): planning it takes a few seconds, not minutes."""
    return mesh_to_bytes(box_chair(), "ply")


@pytest.fixture(scope="session")
def object_id(engine: Any, chair_ply: bytes) -> str:
    """The chair's mesh id, with its spot grasp set planned."""
    rec = engine.upload_mesh(chair_ply, "ply", 1.0)
    engine.plan_grasps(rec.mesh_id)
    return rec.mesh_id


@pytest.fixture(scope="session")
def grpc_server(engine: Any) -> Iterator[tuple[grpc.Server, int]]:
    server, port = create_server(engine, "127.0.0.1:0")
    try:
        yield server, port
    finally:
        stop_server(server, grace=0.5)


@pytest.fixture(scope="session")
def channel(grpc_server: tuple[grpc.Server, int]) -> Iterator[grpc.Channel]:
    ch = grpc.insecure_channel(f"127.0.0.1:{grpc_server[1]}")
    grpc.channel_ready_future(ch).result(timeout=10)
    try:
        yield ch
    finally:
        ch.close()


@pytest.fixture(scope="session")
def app(engine: Any) -> Any:
    return create_app(engine)


@pytest.fixture(scope="session")
def client(app: Any) -> Iterator[Any]:
    from fastapi.testclient import TestClient

    with TestClient(app, raise_server_exceptions=False) as c:
        yield c

"""Fixtures of the contract tests: one real Engine on a temporary local store, a small
planned object, an in-process gRPC server on port 0 with a real channel, and the REST app."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import grpc
import numpy as np
import pytest

from sqgrasp.api.grpc_server import create_server, stop_server
from sqgrasp.api.rest import create_app
from sqgrasp.core.mesh_io import mesh_to_bytes
from sqgrasp.core.shapes import box_chair
from sqgrasp.settings import Settings

# The contract tests decompose at this resolution where the RPC lets them choose (speed);
# grasp planning and queries run at the engine's default resolution.
TEST_RESOLUTION = 64


@pytest.fixture(scope="session")
def resolution() -> int:
    """The SDF resolution the contract tests ask for where an RPC takes one."""
    return TEST_RESOLUTION


@pytest.fixture(scope="session")
def engine(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Any]:
    from sqgrasp.engine import create_engine

    # 24 rendered references per object for Locate (40 by default): half the set-up time.
    e = create_engine(
        Settings(store=str(tmp_path_factory.mktemp("contract-store")), reference_views=24)
    )
    try:
        yield e
    finally:
        e.close()


@pytest.fixture(scope="session")
def chair_ply() -> bytes:
    """A 72-face box chair (seat 0.45 m): planning it takes a few seconds, not minutes."""
    return mesh_to_bytes(box_chair(), "ply")


@dataclass(frozen=True)
class ModelViews:
    """Rendered views of a 0.4 x 0.3 x 0.2 m box for model building: PNG bytes, OpenCV
    world_from_camera (4, 4) poses [m], and the camera's intrinsics (px)."""

    pngs: list[bytes]
    world_from_camera: list[np.ndarray]
    intrinsics: dict[str, float]
    iterations: int
    field_resolution: int


@pytest.fixture(scope="session")
def model_views() -> ModelViews:
    """Six 32 x 32 px views; a 24^3 field trained for 30 steps: a few seconds on a CPU."""
    import io

    import torch

    # The build job trains in a thread of this process, beside the gRPC server's threads and
    # on a runner whose cores other test processes share: one intra-op thread avoids
    # oversubscription (measured ~3x faster than torch's default on a busy 2-core box).
    torch.set_num_threads(1)

    import trimesh
    from PIL import Image

    from sqgrasp.model_builder.camera import Intrinsics, orbit_poses
    from sqgrasp.model_builder.render import render

    intr = Intrinsics(32, 32, 40.0, 40.0, 16.0, 16.0)
    box = trimesh.creation.box((0.4, 0.3, 0.2))
    poses = orbit_poses(6, 1.2)
    pngs = []
    for p in poses:
        rgb, _ = render(box, intr, p)
        buf = io.BytesIO()
        Image.fromarray(rgb).save(buf, format="PNG")
        pngs.append(buf.getvalue())
    return ModelViews(
        pngs,
        poses,
        {"width": 32, "height": 32, "fx": 40.0, "fy": 40.0, "cx": 16.0, "cy": 16.0},
        iterations=30,
        field_resolution=24,
    )


@pytest.fixture(scope="session")
def object_id(engine: Any, chair_ply: bytes) -> str:
    """The chair's mesh id, with its spot grasp set planned."""
    rec = engine.upload_mesh(chair_ply, "ply", 1.0)
    engine.plan_grasps(rec.mesh_id)
    return rec.mesh_id


@pytest.fixture(scope="session")
def stored(engine: Any) -> Any:
    """stored() -> the set of artifact files in the engine's local store (to check that a
    rejected request stored nothing)."""

    def files() -> set[str]:
        return {
            str(p.relative_to(engine.store.root))
            for p in engine.store.root.rglob("*")
            if p.is_file()
        }

    return files


@pytest.fixture(scope="session")
def registry() -> Any:
    """The prometheus registry the gRPC server and the REST app share (as in ``serve``)."""
    from prometheus_client import CollectorRegistry

    return CollectorRegistry()


@pytest.fixture(scope="session")
def grpc_server(engine: Any, registry: Any) -> Iterator[tuple[grpc.Server, int]]:
    server, port = create_server(engine, "127.0.0.1:0", registry=registry)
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
def app(engine: Any, registry: Any) -> Any:
    return create_app(engine, registry=registry)


@pytest.fixture(scope="session")
def client(app: Any) -> Iterator[Any]:
    from fastapi.testclient import TestClient

    with TestClient(app, raise_server_exceptions=False) as c:
        yield c

"""Session fixtures shared by every test kind: data paths and a real redis-server."""

from __future__ import annotations

import shutil
import socket
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
# The Marching Primitives chairs (MIT, tests/data/LICENSE-marching-primitives.txt), carried
# in the repository so that a clean checkout is complete.
SHARED_DATA = ROOT / "tests" / "data"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture(scope="session", autouse=True)
def _protos() -> None:
    """Build the gRPC stubs once if they are missing (a fresh checkout)."""
    from sqgrasp import protogen

    protogen.ensure()


@pytest.fixture(scope="session", autouse=True)
def _viewer_assets() -> None:
    """Install the viewer's three.js once if it is missing (a checkout where set-up has not run
    since package-lock.json came): scripts/viewer_assets.sh, which needs npm; without npm it
    says so and the viewer tests fail naming the command."""
    from sqgrasp.viewer.routes import missing_assets

    if missing_assets(ROOT / "services" / "sqgrasp" / "viewer" / "static"):
        subprocess.run([str(ROOT / "scripts" / "viewer_assets.sh")], check=True, timeout=300)


def _shared_chair(name: str) -> Path:
    p = SHARED_DATA / f"{name}.obj"
    if not p.exists():
        pytest.fail(f"shared chair mesh missing: {p}")
    return p


@pytest.fixture(scope="session")
def chair6_path() -> Path:
    return _shared_chair("mp-chair6")


@pytest.fixture(scope="session")
def chair2_path() -> Path:
    return _shared_chair("mp-chair2")


@pytest.fixture(scope="session")
def redis_url(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    """A real redis-server on a free loopback port for the whole session."""
    exe = shutil.which("redis-server")
    if exe is None:
        pytest.fail(
            "redis-server not installed: run `make test` (it installs it) or apt-get install redis-server"
        )
    port = free_port()
    d = tmp_path_factory.mktemp("redis")
    proc = subprocess.Popen(
        [
            exe,
            "--port",
            str(port),
            "--bind",
            "127.0.0.1",
            "--save",
            "",
            "--appendonly",
            "no",
            "--dir",
            str(d),
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=0.2):
                break
        except OSError:
            time.sleep(0.05)
    else:
        proc.kill()
        pytest.fail("redis-server did not start")
    try:
        yield f"redis://127.0.0.1:{port}/0"
    finally:
        proc.terminate()
        proc.wait(timeout=10)

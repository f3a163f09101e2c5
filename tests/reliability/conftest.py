"""Fixtures of the reliability suite (see reliability_helpers)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from reliability_helpers import RedisServer


@pytest.fixture
def redis_server(tmp_path: Path) -> Iterator[RedisServer]:
    """A redis-server without persistence, started; the test may stop and restart it."""
    server = RedisServer(tmp_path, appendonly=False)
    server.start()
    try:
        yield server
    finally:
        server.stop()

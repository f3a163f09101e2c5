"""Fixtures of the robot-side tests: the bar planner server (see bar_planner.py)."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from bar_planner import RestartableServer


@pytest.fixture()
def bar_server() -> Iterator[RestartableServer]:
    srv = RestartableServer()
    srv.start()
    try:
        yield srv
    finally:
        srv.stop()

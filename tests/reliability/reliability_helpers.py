"""Helpers of the reliability suite: a redis-server a test may stop and restart, sqgrasp
worker processes it may kill, and a bounded wait.

These Redis servers are the test's own (not the session's ``redis_url``), because the
tests take them down. Everything listens on the loopback only; every wait is bounded.
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def wait_for(predicate, timeout: float, what: str, poll: float = 0.05):  # noqa: ANN001
    """Poll ``predicate`` until it returns a truthy value (returned) or ``timeout`` s pass."""
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(poll)


class RedisServer:
    """A real redis-server on a fixed loopback port that can be stopped and started again.

    appendonly : run with the AOF on (the compose file's setting) or with no persistence
        at all (``--save ''``, no AOF: a restart loses everything).
    """

    def __init__(self, workdir: Path, appendonly: bool) -> None:
        exe = shutil.which("redis-server")
        if exe is None:
            pytest.fail("redis-server not installed: run `make test` (it installs it)")
        self.exe = exe
        self.dir = workdir
        self.port = free_port()
        self.appendonly = appendonly
        self.proc: subprocess.Popen[bytes] | None = None

    @property
    def url(self) -> str:
        return f"redis://127.0.0.1:{self.port}/0"

    def start(self) -> None:
        argv = [
            self.exe,
            "--port",
            str(self.port),
            "--bind",
            "127.0.0.1",
            "--save",
            "",
            "--appendonly",
            "yes" if self.appendonly else "no",
            "--dir",
            str(self.dir),
        ]
        self.proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        wait_for(self._answers, 10, "redis-server to start")

    def _answers(self) -> bool:
        try:
            with socket.create_connection(("127.0.0.1", self.port), timeout=0.2) as s:
                s.sendall(b"PING\r\n")
                return s.recv(16).startswith(b"+PONG")
        except OSError:
            return False

    def stop(self) -> None:
        """Kill the server (an outage: clients see refused connections)."""
        if self.proc is not None:
            self.proc.kill()
            self.proc.wait(timeout=10)
            self.proc = None


class Workers:
    """``python -m sqgrasp worker`` processes of this checkout, each with its own log."""

    def __init__(self, logs: Path, env: dict[str, str]) -> None:
        self.logs = logs
        self.env = env
        self.procs: list[subprocess.Popen[bytes]] = []

    def start(self) -> subprocess.Popen[bytes]:
        log = (self.logs / f"worker-{len(self.procs)}.log").open("wb")
        p = subprocess.Popen(
            [sys.executable, "-m", "sqgrasp", "worker"],
            env=self.env,
            cwd=ROOT,
            stdout=log,
            stderr=subprocess.STDOUT,
        )
        self.procs.append(p)
        return p

    def kill(self, pid: int) -> None:
        os.kill(pid, signal.SIGKILL)

    def stop_all(self) -> None:
        for p in self.procs:
            if p.poll() is None:
                p.kill()
                p.wait(timeout=10)

    def log_tail(self, n: int = 40) -> str:
        out = []
        for f in sorted(self.logs.glob("worker-*.log")):
            out.append(
                f"--- {f.name}\n" + "\n".join(f.read_text(errors="replace").splitlines()[-n:])
            )
        return "\n".join(out)


def worker_env(redis_url: str, store: str, **settings: object) -> dict[str, str]:
    """The environment of a worker process of this checkout (SQ_* settings)."""
    keep = ("PATH", "HOME", "LANG", "TMPDIR", "NUMBA_CACHE_DIR")
    env = {k: v for k, v in os.environ.items() if k in keep}
    env.update(
        PYTHONPATH=str(ROOT / "services"),
        PYTHONUNBUFFERED="1",
        SQ_REDIS_URL=redis_url,
        SQ_STORE=store,
        SQ_LOG_LEVEL="INFO",
    )
    env.update({f"SQ_{k.upper()}": str(v) for k, v in settings.items()})
    return env

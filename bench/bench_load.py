"""Fleet-scale load on one grasp replica over loopback (issue 14), each figure beside a
baseline measured in the same run. Bounded: every phase stops by itself.

Set-up: the chair ``tests/data/mp-chair6.obj`` is uploaded and planned (spot gripper) into a
temporary local store; ``sqgrasp serve --service grasp --preload <chair>`` runs on it as a
separate process. The baseline server is a bare ``grpc.aio`` echo server (the same framework,
its own process, this file run with ``--echo PORT``) that sends each request's bytes back on
the same method: the floor of Python gRPC on this machine. The lock-step and pipelined
client is this process (``grpc.aio``, raw bytes both ways, each answer parsed for its seq).
Beside latencies, the lock-step, pipelined and REST phases print each server's CPU time
(user + system, from ``/proc``) per answer: the server's own cost, which other processes on
a shared machine inflate far less than its latency; the load average is printed at the start
and the end.

Phases (figures printed as they finish):

1. **lock-step**: one stream, the next request sent when the previous answer is in, for
   ``--lockstep-s``: p50/p99 round trip, the replica beside the echo server;
2. **pipelined**: one stream with ``--window`` requests in flight for ``--pipeline-s``:
   answers/s, the replica as a fraction of the echo server's rate;
3. **load**: ``--streams`` streams, each sending at ``--rate`` Hz (open loop, a fixed
   schedule) for ``--duration`` s, run by ``--client-procs`` client processes (so one
   client interpreter is not the ceiling) that start on one schedule once every stream is
   open and has had one answer (robots connect, then stream). ``--open-under-load`` opens
   each stream as its schedule starts instead: streams opened into a saturated replica were
   seen to wait for their first answer until the load ended (not yet explained). A
   stream keeps at most ``--client-window`` requests in flight, as a robot's control loop
   would: a tick that finds the window full is skipped and counted (0: every tick is sent and
   queues in the transport behind the others). A health Check every 50 ms (its own process),
   the replica's RSS sampled: errors, streams never answered, sent and skipped ticks, answer
   p50/p99/max and health p99, beside one stream at the same rate for ``--single-s`` in the
   same run, and the same load on the echo server. ``--sweep RATE ...`` first runs the
   streams at those rates for ``--sweep-s`` each (p99 against one stream's: the rate this
   machine sustains);
4. **new replica**: a second ``sqgrasp serve`` on the same store, where the chair is the
   most recently used object (set-up planned it; the phases above queried it): seconds from
   health SERVING to the first nearest answer, started with ``--preload``; without it, warmed
   as recently used (``SQ_WARM_RECENT``, the default; the warm starts at SERVING), the query
   sent at once, then ``/metrics`` read for which index builds there were (``recent``: the
   warm's, ``query``: a request's own); and the baseline with neither (``SQ_WARM_RECENT=0``,
   cold);
5. **REST**: ``--rest-clients`` concurrent HTTP clients, each posting nearest queries
   back to back for ``--rest-s``: p50/p99, beside ``GET /healthz`` (the framework's floor)
   under the same concurrency.

Requests: seeded gripper poses around the chair (positions within 1 m, random
orientations), k = 5, object frame.

Run: ``.venv/bin/python bench/bench_load.py`` (the issue's figures: the defaults, about
3 minutes of load on 2 cores); quicker: ``--duration 10 --streams 50``.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from _common import free_port

ROOT = Path(__file__).resolve().parents[1]
CHAIR = ROOT / "tests" / "data" / "mp-chair6.obj"
METHOD = "/superq.v1.GraspPlanner/StreamNearestGrasps"
START_TIMEOUT_S = 120.0
SEED = 14


def _finite(values: list[float]) -> list[float]:
    return [v for v in values if v == v]  # NaN: never answered


def _ms(values: list[float], q: float) -> float:
    return float(np.percentile(values, q)) * 1e3 if values else float("nan")


# --- the echo server (run as its own process) ---------------------------------------------
def serve_echo(port: int) -> None:
    """A bare grpc.aio server: every message on METHOD is sent back as it came; the standard
    health service answers SERVING (the baseline of the health probe)."""
    import grpc
    from grpc_health.v1 import health, health_pb2_grpc

    async def echo(requests: Any, context: Any) -> None:
        async for raw in requests:
            await context.write(raw)

    async def main() -> None:
        server = grpc.aio.server()
        handler = grpc.stream_stream_rpc_method_handler(echo)
        service, method = METHOD.strip("/").split("/")
        server.add_generic_rpc_handlers(
            (grpc.method_handlers_generic_handler(service, {method: handler}),)
        )
        health_pb2_grpc.add_HealthServicer_to_server(health.aio.HealthServicer(), server)
        server.add_insecure_port(f"127.0.0.1:{port}")
        await server.start()
        await server.wait_for_termination()

    asyncio.run(main())


# --- the health prober (run as its own process, so the load client's loop cannot delay it)
def probe_health(port: int, seconds: float, out: Path) -> None:
    """A health Check every 50 ms for ``seconds``; one latency [s] per line in ``out``
    ("error CODE" for a failed check)."""
    import grpc
    from grpc_health.v1 import health_pb2, health_pb2_grpc

    lines = []
    with grpc.insecure_channel(f"127.0.0.1:{port}") as ch:
        stub = health_pb2_grpc.HealthStub(ch)
        stub.Check(health_pb2.HealthCheckRequest(), timeout=10.0)  # connected
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            t0 = time.perf_counter()
            try:
                stub.Check(health_pb2.HealthCheckRequest(), timeout=5.0)
                lines.append(f"{time.perf_counter() - t0:.6f}")
            except grpc.RpcError as err:
                lines.append(f"error {err.code().name}")
            time.sleep(0.05)
    out.write_text("\n".join(lines) + "\n")


# --- processes ----------------------------------------------------------------------------
class Proc:
    def __init__(self, argv: list[str], log: Path, env: dict[str, str] | None = None) -> None:
        self.log = log
        with log.open("ab") as out:
            self.popen = subprocess.Popen(argv, stdout=out, stderr=subprocess.STDOUT, env=env)

    def rss_mb(self) -> float:
        for line in Path(f"/proc/{self.popen.pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
        return float("nan")

    def cpu_s(self) -> float:
        """CPU seconds (user + system) the process has used so far."""
        stat = Path(f"/proc/{self.popen.pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(stat[11]) + int(stat[12])) / os.sysconf("SC_CLK_TCK")

    def stop(self) -> None:
        if self.popen.poll() is None:
            self.popen.send_signal(signal.SIGTERM)
            try:
                self.popen.wait(timeout=20)
            except subprocess.TimeoutExpired:
                self.popen.kill()


def _replica(
    store: Path, tmp: Path, name: str, preload: list[str], warm_recent: int | None = None
) -> tuple[Proc, int, int]:
    """``sqgrasp serve --service grasp`` on ``store``; ``warm_recent``: SQ_WARM_RECENT (None:
    the default)."""
    grpc_port, http_port = free_port(), free_port()
    argv = [sys.executable, "-m", "sqgrasp", "serve", "--service", "grasp", "--store", str(store)]
    argv += ["--grpc-port", str(grpc_port), "--http-port", str(http_port), "--grace", "1"]
    if preload:
        argv += ["--preload", *preload]
    env = dict(os.environ, SQ_LOG_LEVEL="WARNING")
    if warm_recent is not None:
        env["SQ_WARM_RECENT"] = str(warm_recent)
    return Proc(argv, tmp / f"{name}.log", env), grpc_port, http_port


def _index_loads(http_port: int) -> str:
    """The replica's ``sqgrasp_query_index_loads_total`` by cause, as "cause=n ..."."""
    import httpx

    text = httpx.get(f"http://127.0.0.1:{http_port}/metrics", timeout=10).text
    found = []
    for line in text.splitlines():
        if line.startswith("sqgrasp_query_index_loads_total{"):
            cause = line.split('cause="', 1)[1].split('"', 1)[0]
            found.append(f"{cause}={float(line.rsplit(' ', 1)[1]):.0f}")
    return " ".join(found) or "none"


async def _wait_serving(port: int, proc: Proc) -> float:
    """Poll health until SERVING; returns the monotonic time it was first seen."""
    import grpc
    from grpc_health.v1 import health_pb2, health_pb2_grpc

    deadline = time.monotonic() + START_TIMEOUT_S
    async with grpc.aio.insecure_channel(f"127.0.0.1:{port}") as ch:
        stub = health_pb2_grpc.HealthStub(ch)
        while time.monotonic() < deadline:
            if proc.popen.poll() is not None:
                raise SystemExit(f"server exited:\n{proc.log.read_text()[-2000:]}")
            try:
                r = await stub.Check(health_pb2.HealthCheckRequest(), timeout=1.0)
                if r.status == health_pb2.HealthCheckResponse.SERVING:
                    return time.monotonic()
            except grpc.aio.AioRpcError:
                pass
            await asyncio.sleep(0.01)
    raise SystemExit(f"server not SERVING in {START_TIMEOUT_S:.0f} s")


# --- requests -----------------------------------------------------------------------------
def _requests(object_id: str, n: int, seed: int) -> list[Any]:
    from sqgrasp.api import convert
    from sqgrasp.core.transforms import matrix_from_pq
    from superq.v1 import grasp_planner_pb2

    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        p = rng.uniform([-1.0, -1.0, 0.0], [1.0, 1.0, 1.2])
        q = rng.normal(size=4)
        r = grasp_planner_pb2.NearestGraspsRequest(object_id=object_id, k=5, seq=i)
        convert.fill_pose(r.gripper_pose, matrix_from_pq(tuple(p), tuple(q / np.linalg.norm(q))))
        out.append(r)
    return out


class Poses:
    """Serialized requests with their seq patched in (a cheap copy per send)."""

    def __init__(self, object_id: str, n: int = 512) -> None:
        self.msgs = _requests(object_id, n, SEED)

    def raw(self, seq: int) -> bytes:
        m = self.msgs[seq % len(self.msgs)]
        m.seq = seq
        return m.SerializeToString()


def _seq_parser(echo: bool) -> Callable[[bytes], int]:
    from superq.v1 import grasp_planner_pb2

    cls = (
        grasp_planner_pb2.NearestGraspsRequest if echo else grasp_planner_pb2.NearestGraspsResponse
    )
    return lambda raw: cls.FromString(raw).seq


def _stream(ch: Any) -> Any:
    return ch.stream_stream(METHOD, request_serializer=None, response_deserializer=None)


# --- phases -------------------------------------------------------------------------------
async def lockstep(port: int, poses: Poses, seconds: float, echo: bool) -> list[float]:
    import grpc

    parse = _seq_parser(echo)
    lat: list[float] = []
    async with grpc.aio.insecure_channel(f"127.0.0.1:{port}") as ch:
        call = _stream(ch)()
        end = time.monotonic() + seconds
        seq = 0
        while time.monotonic() < end:
            t0 = time.perf_counter()
            await call.write(poses.raw(seq))
            raw = await call.read()
            lat.append(time.perf_counter() - t0)
            assert parse(raw) == seq, "answer out of order"
            seq += 1
        await call.done_writing()
        await call.read()  # EOF
    return lat


async def pipelined(
    port: int, poses: Poses, seconds: float, window: int, echo: bool
) -> tuple[float, int]:
    """(answers per second, answers) with ``window`` requests in flight."""
    import grpc

    parse = _seq_parser(echo)
    async with grpc.aio.insecure_channel(f"127.0.0.1:{port}") as ch:
        call = _stream(ch)()
        free = asyncio.Semaphore(window)
        stop = time.monotonic() + seconds
        sent = [0]

        async def writer() -> None:
            while time.monotonic() < stop:
                await free.acquire()
                await call.write(poses.raw(sent[0]))
                sent[0] += 1
            await call.done_writing()

        task = asyncio.create_task(writer())
        got, t0 = 0, time.perf_counter()
        while (raw := await call.read()) is not grpc.aio.EOF:
            assert parse(raw) == got, "answer out of order"
            got += 1
            free.release()
        await task
        return got / (time.perf_counter() - t0), got


@dataclass(frozen=True)
class LoadSpec:
    """One load run: ``streams`` streams at ``rate_hz`` each for ``seconds``, at most
    ``window`` requests in flight per stream (0: no limit)."""

    port: int
    object_id: str
    streams: int
    rate_hz: float
    seconds: float
    window: int
    echo: bool
    open_first: bool = True


async def _load_streams(spec: LoadSpec, first: int, count: int) -> dict[str, Any]:
    """Streams ``first .. first + count - 1`` of ``spec`` in this process (its own loop and
    channels): latencies [s], answers, sends and skipped ticks per stream, errors.

    Every stream is opened and has its first request (seq 0, not counted) answered before
    the schedule starts, as robots connect before they stream; then the process prints "ready"
    and reads the start time (``time.monotonic()``, one clock for every process on Linux)
    from stdin, so every client process starts on one schedule however long its start-up
    took."""
    import grpc

    poses = Poses(spec.object_id)
    # Streams share a few channels (as robots behind a proxy would share connections).
    channels = [grpc.aio.insecure_channel(f"127.0.0.1:{spec.port}") for _ in range(2)]
    opened = [asyncio.Event() for _ in range(count)]
    go = asyncio.Event()
    times = [0.0, 0.0]  # start, end of the schedule

    async def start_all() -> None:
        for ev in opened:
            await asyncio.wait_for(ev.wait(), timeout=START_TIMEOUT_S)
        print("ready", flush=True)
        line = await asyncio.get_running_loop().run_in_executor(None, sys.stdin.readline)
        times[0] = float(line)
        times[1] = times[0] + spec.seconds
        go.set()

    parse = _seq_parser(spec.echo)
    lat: list[float] = []
    answered = [0] * count
    sent = [0] * count
    skipped = [0] * count
    first_answer = [float("nan")] * count  # s from opening the stream to its first answer
    errors: list[str] = []

    async def one(j: int, ch: Any) -> None:
        i = first + j
        sent_at: dict[int, float] = {}
        if spec.open_first:
            opened_at = time.perf_counter()
            call = _stream(ch)()
            await call.write(poses.raw(0))
            if parse(await call.read()) != 0:
                raise SystemExit(f"stream {i}: its first answer is not seq 0")
            first_answer[j] = time.perf_counter() - opened_at
        opened[j].set()
        await go.wait()
        start, end = times
        if not spec.open_first:
            opened_at = time.perf_counter()
            call = _stream(ch)()

        async def reader() -> None:
            while (raw := await call.read()) is not grpc.aio.EOF:
                seq = parse(raw)
                lat.append(time.perf_counter() - sent_at.pop(seq))
                if answered[j] == 0 and not spec.open_first:
                    first_answer[j] = time.perf_counter() - opened_at
                answered[j] += 1

        task = asyncio.create_task(reader())
        period = 1.0 / spec.rate_hz
        t = start + (i / spec.streams) * period  # spread the streams over one period
        seq = 1 if spec.open_first else 0
        try:
            # Stop at the wall-clock end even when the client falls behind its schedule.
            while t < end and time.monotonic() < end:
                await asyncio.sleep(max(0.0, t - time.monotonic()))
                t += period
                if spec.window and len(sent_at) >= spec.window:
                    # As a robot's control loop: a pose whose answer could not come in time
                    # is not queued behind the others; the tick is counted as skipped.
                    skipped[j] += 1
                    continue
                sent_at[seq] = time.perf_counter()
                await call.write(poses.raw(seq))
                seq += 1
                sent[j] += 1
            await call.done_writing()
            await asyncio.wait_for(task, timeout=30)
        except Exception as err:  # noqa: BLE001 - counted, reported
            # A write to a stream the server already ended fails with INTERNAL
            # ("execute_batch"); the server's own status says why it ended it.
            status = ""
            try:
                code = await asyncio.wait_for(call.code(), timeout=1.0)
                status = f" (stream status {code.name}: {await call.details()})"
            except Exception:  # noqa: BLE001 - no final status to report
                pass
            errors.append(f"stream {i}: {type(err).__name__}{status}: {err}"[:300])
            task.cancel()

    try:
        await asyncio.gather(
            start_all(), *(one(j, channels[j % len(channels)]) for j in range(count))
        )
    finally:
        for ch in channels:
            await ch.close()
    return {
        "lat": lat,
        "answered": answered,
        "sent": sent,
        "skipped": skipped,
        "first": first_answer,
        "errors": errors,
    }


def load_client(spec_json: str, first: int, count: int, out: Path) -> None:
    """The ``--load-client`` process: its share of a load run, results as JSON in ``out``."""
    spec = LoadSpec(**json.loads(spec_json))
    out.write_text(json.dumps(asyncio.run(_load_streams(spec, first, count))))


def load(
    port: int,
    object_id: str,
    streams: int,
    rate_hz: float,
    seconds: float,
    echo: bool,
    *,
    window: int = 0,
    procs: int = 1,
    open_first: bool = True,
    rss: Callable[[], float] | None = None,
) -> dict[str, Any]:
    """``streams`` open-loop streams at ``rate_hz`` each for ``seconds``, run by ``procs``
    client processes (so one client's interpreter is not the ceiling), a health probe every
    50 ms (its own process), the replica's RSS sampled by this one."""
    procs = max(1, min(procs, streams))
    spec = LoadSpec(port, object_id, streams, rate_hz, seconds, window, echo, open_first)
    clients = []
    spec_json = json.dumps(asdict(spec))
    for k in range(procs):
        first, last = k * streams // procs, (k + 1) * streams // procs
        out = Path(tempfile.mkstemp(prefix="sqgrasp-load-")[1])
        argv = [sys.executable, __file__, "--load-client", spec_json, str(first), str(last - first)]
        popen = subprocess.Popen(
            [*argv, str(out)], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
        )
        clients.append((popen, out))
    for popen, _ in clients:  # every client has started and connected
        assert popen.stdout is not None and popen.stdout.readline().strip() == "ready"
    start = time.monotonic() + 0.2
    for popen, _ in clients:
        assert popen.stdin is not None
        popen.stdin.write(f"{start!r}\n")
        popen.stdin.close()
    end = start + seconds
    health_out = Path(tempfile.mkstemp(prefix="sqgrasp-health-")[1])
    argv = [sys.executable, __file__, "--probe", str(port), str(end - time.monotonic())]
    prober = subprocess.Popen([*argv, str(health_out)])
    rss_seen: list[float] = []
    while rss is not None and time.monotonic() < end:
        rss_seen.append(rss())
        time.sleep(0.5)
    merged: dict[str, Any] = {
        "lat": [],
        "answered": [],
        "sent": [],
        "skipped": [],
        "first": [],
        "errors": [],
    }
    for proc, out in clients:
        proc.wait(timeout=seconds + 120)
        part = json.loads(out.read_text() or "null") if proc.returncode == 0 else None
        out.unlink()
        if part is None:
            merged["errors"].append(f"client process failed (exit {proc.returncode})")
            continue
        for key in merged:
            merged[key] += part[key]
    prober.wait(timeout=60)
    health: list[float] = []
    for line in health_out.read_text().splitlines():
        if line.startswith("error"):
            merged["errors"].append(f"health: {line}")
        elif line:
            health.append(float(line))
    health_out.unlink()
    return {
        **merged,
        "silent": sum(1 for a in merged["answered"] if a == 0),
        "rate": sum(merged["answered"]) / seconds,
        "offered": streams * rate_hz,
        "health": health,
        "rss": rss_seen,
    }


async def first_answer(
    store: Path,
    tmp: Path,
    object_id: str,
    name: str,
    preload: bool = False,
    warm_recent: int | None = None,
) -> tuple[float, float, str]:
    """(seconds from SERVING to the first nearest answer, from process start to SERVING,
    the index builds by cause after that answer)."""
    import grpc

    from superq.v1 import grasp_planner_pb2_grpc

    t_start = time.monotonic()
    proc, port, http_port = _replica(store, tmp, name, [object_id] if preload else [], warm_recent)
    try:
        ready = await _wait_serving(port, proc)
        async with grpc.aio.insecure_channel(f"127.0.0.1:{port}") as ch:
            stub = grasp_planner_pb2_grpc.GraspPlannerStub(ch)
            await stub.NearestGrasps(_requests(object_id, 1, SEED)[0], timeout=60)
            first = time.monotonic() - ready
        _wait_port(http_port)
        return first, ready - t_start, _index_loads(http_port)
    finally:
        proc.stop()


def rest(
    http_port: int, object_id: str, clients: int, seconds: float, server: Proc
) -> tuple[list, list, tuple[float, float]]:
    """(nearest latencies, /healthz latencies, the server's CPU [us] per nearest and per
    /healthz request), each with ``clients`` concurrent clients."""
    import threading

    import httpx

    from sqgrasp.api import convert

    bodies = [convert.to_json(r) for r in _requests(object_id, 64, SEED)]
    for b in bodies:
        b.pop("objectId", None)
    url = f"http://127.0.0.1:{http_port}/v1/objects/{object_id}/grasps:nearest"

    def run(call: Callable[[httpx.Client, int], httpx.Response]) -> list[float]:
        lat: list[float] = []
        end = time.monotonic() + seconds

        def client() -> None:
            with httpx.Client(timeout=10) as c:
                i = 0
                while time.monotonic() < end:
                    t0 = time.perf_counter()
                    r = call(c, i)
                    lat.append(time.perf_counter() - t0)
                    r.raise_for_status()
                    i += 1

        threads = [threading.Thread(target=client) for _ in range(clients)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        return lat

    base = f"http://127.0.0.1:{http_port}/healthz"
    with httpx.Client(timeout=10) as c:  # the server's first requests import and build things
        for i in range(20):
            c.get(base).raise_for_status()
            c.post(url, json=bodies[i % len(bodies)]).raise_for_status()
    floor, floor_cpu = _cpu_per(server, lambda: run(lambda c, i: c.get(base)), len)
    nearest, near_cpu = _cpu_per(
        server, lambda: run(lambda c, i: c.post(url, json=bodies[i % len(bodies)])), len
    )
    return nearest, floor, (near_cpu, floor_cpu)


# --- main ---------------------------------------------------------------------------------
@contextmanager
def _planned_store() -> Iterator[tuple[Path, str]]:
    from sqgrasp.engine import create_engine
    from sqgrasp.settings import Settings

    with tempfile.TemporaryDirectory(prefix="sqgrasp-bench-load-") as d:
        store = Path(d) / "store"
        engine = create_engine(Settings(store=str(store)))
        t0 = time.perf_counter()
        rec = engine.upload_mesh(CHAIR.read_bytes(), "obj", 1.0)
        plan = engine.plan_grasps(rec.mesh_id)
        engine.close()
        print(
            f"set-up: chair6 planned in {time.perf_counter() - t0:.1f} s "
            f"({plan.valid} valid grasps of {plan.candidates})",
            flush=True,
        )
        yield Path(d), rec.mesh_id


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--echo", type=int, help=argparse.SUPPRESS)  # run as the echo server
    p.add_argument("--probe", nargs=3, help=argparse.SUPPRESS)  # run as the health prober
    p.add_argument("--load-client", nargs=4, help=argparse.SUPPRESS)  # run as a load client
    p.add_argument("--streams", type=int, default=200)
    p.add_argument("--rate", type=float, default=100.0, help="requests/s per stream")
    p.add_argument("--duration", type=float, default=60.0, help="seconds of load")
    p.add_argument("--single-s", type=float, default=10.0)
    p.add_argument("--lockstep-s", type=float, default=5.0)
    p.add_argument("--pipeline-s", type=float, default=5.0)
    p.add_argument("--window", type=int, default=16, help="in flight, pipelined phase")
    p.add_argument(
        "--client-window",
        type=int,
        default=10,
        help="load phases: requests in flight per stream at most (a tick finding it full is "
        "skipped and counted); 0: no limit (every tick sent, queued behind the others)",
    )
    p.add_argument("--client-procs", type=int, default=2, help="load phases: client processes")
    p.add_argument(
        "--sweep",
        type=float,
        nargs="*",
        default=[],
        help="rates [Hz per stream] to run --streams at for --sweep-s each, before --rate",
    )
    p.add_argument("--sweep-s", type=float, default=10.0)
    p.add_argument(
        "--open-under-load",
        action="store_true",
        help="load phases: open each stream as its schedule starts, not before (every stream "
        "then opens while the others already load the server)",
    )
    p.add_argument("--rest-clients", type=int, default=20)
    p.add_argument("--rest-s", type=float, default=10.0)
    p.add_argument(
        "--skip", nargs="*", default=[], choices=("load", "replica", "rest", "echo-load")
    )
    args = p.parse_args(argv)
    if args.echo:
        serve_echo(args.echo)
        return 0
    if args.probe:
        probe_health(int(args.probe[0]), float(args.probe[1]), Path(args.probe[2]))
        return 0
    if args.load_client:
        spec, first, count, out = args.load_client
        load_client(spec, int(first), int(count), Path(out))
        return 0
    if not CHAIR.exists():
        raise SystemExit(f"missing {CHAIR}")
    with _planned_store() as (tmp, object_id):
        store = tmp / "store"
        echo_port = free_port()
        echo = Proc([sys.executable, __file__, "--echo", str(echo_port)], tmp / "echo.log")
        replica, port, http_port = _replica(store, tmp, "replica", [object_id])
        try:
            asyncio.run(_wait_serving(port, replica))
            _wait_port(echo_port)
            poses = Poses(object_id)
            _print_load_average("start")
            _report_lockstep(port, echo_port, poses, args, (replica, echo))
            _report_pipelined(port, echo_port, poses, args, (replica, echo))
            if "load" not in args.skip:
                _report_load(port, echo_port, object_id, replica, args)
            if "replica" not in args.skip:
                _report_replica(store, tmp, object_id)
            if "rest" not in args.skip:
                nearest, floor, (near_cpu, floor_cpu) = rest(
                    http_port, object_id, args.rest_clients, args.rest_s, replica
                )
                print(
                    f"REST nearest, {args.rest_clients} clients back to back: "
                    f"p50 {_ms(nearest, 50):.2f} ms, p99 {_ms(nearest, 99):.2f} ms, "
                    f"{len(nearest) / args.rest_s:.0f}/s (server CPU {near_cpu:.0f} us/request) "
                    f"| baseline GET /healthz same clients: p50 {_ms(floor, 50):.2f} ms, p99 "
                    f"{_ms(floor, 99):.2f} ms, {len(floor) / args.rest_s:.0f}/s (CPU "
                    f"{floor_cpu:.0f} us/request)",
                    flush=True,
                )
            _print_load_average("end")
        finally:
            replica.stop()
            echo.stop()
    return 0


def _print_load_average(when: str) -> None:
    """The machine's load average: the figures on a shared machine read beside it."""
    one, five, fifteen = os.getloadavg()
    print(f"load average at the {when}: {one:.2f}, {five:.2f}, {fifteen:.2f}", flush=True)


def _wait_port(port: int) -> None:
    deadline = time.monotonic() + START_TIMEOUT_S
    while time.monotonic() < deadline:
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.05)
    raise SystemExit("echo server did not start")


def _cpu_per(proc: Proc, run: Callable[[], Any], count: Callable[[Any], int]) -> tuple[Any, float]:
    """(``run()``, the server's CPU [us] per answer while it ran): the server's own cost,
    which the load of other processes inflates far less than its latency."""
    c0 = proc.cpu_s()
    out = run()
    return out, (proc.cpu_s() - c0) / max(count(out), 1) * 1e6


def _report_lockstep(
    port: int, echo_port: int, poses: Poses, args: argparse.Namespace, servers: tuple[Proc, Proc]
) -> None:
    def one(p: int, echo: bool) -> Callable[[], list[float]]:
        return lambda: asyncio.run(lockstep(p, poses, args.lockstep_s, echo=echo))

    ours_all, ours_cpu = _cpu_per(servers[0], one(port, False), len)
    base_all, base_cpu = _cpu_per(servers[1], one(echo_port, True), len)
    ours, base = ours_all[len(ours_all) // 10 :], base_all[len(base_all) // 10 :]  # warm-up out
    print(
        f"lock-step, one stream: p50 {_ms(ours, 50):.3f} ms, p99 {_ms(ours, 99):.3f} ms "
        f"({len(ours) / args.lockstep_s:.0f}/s, server CPU {ours_cpu:.0f} us/answer) | echo "
        f"server: p50 {_ms(base, 50):.3f} ms, p99 {_ms(base, 99):.3f} ms (CPU {base_cpu:.0f} "
        "us/answer)",
        flush=True,
    )


def _report_pipelined(
    port: int, echo_port: int, poses: Poses, args: argparse.Namespace, servers: tuple[Proc, Proc]
) -> None:
    def one(p: int, echo: bool) -> Callable[[], tuple[float, int]]:
        return lambda: asyncio.run(pipelined(p, poses, args.pipeline_s, args.window, echo=echo))

    (ours, _), ours_cpu = _cpu_per(servers[0], one(port, False), lambda r: int(r[1]))
    (base, _), base_cpu = _cpu_per(servers[1], one(echo_port, True), lambda r: int(r[1]))
    print(
        f"pipelined, {args.window} in flight: {ours:.0f} answers/s (server CPU {ours_cpu:.0f} "
        f"us/answer) | echo server: {base:.0f}/s (CPU {base_cpu:.0f} us/answer) -> "
        f"{ours / base:.0%} of echo",
        flush=True,
    )


def _report_load(
    port: int, echo_port: int, object_id: str, replica: Proc, args: argparse.Namespace
) -> None:
    kw = {
        "window": args.client_window,
        "procs": args.client_procs,
        "open_first": not args.open_under_load,
    }
    single = load(port, object_id, 1, args.rate, args.single_s, False, window=args.client_window)
    single_p99 = _ms(single["lat"], 99)
    print(
        f"one stream at {args.rate:g} Hz for {args.single_s:g} s: p50 {_ms(single['lat'], 50):.2f} "
        f"ms, p99 {single_p99:.2f} ms",
        flush=True,
    )
    for rate in args.sweep:
        r = load(port, object_id, args.streams, rate, args.sweep_s, False, **kw)
        _print_load("replica", args.streams, rate, args.sweep_s, r)
        print(f"  p99 / one-stream p99 = {_ms(r['lat'], 99) / single_p99:.1f}x", flush=True)
    rss0 = replica.rss_mb()
    many = load(
        port, object_id, args.streams, args.rate, args.duration, False, rss=replica.rss_mb, **kw
    )
    rss1 = replica.rss_mb()
    _print_load("replica", args.streams, args.rate, args.duration, many)
    print(
        f"  replica RSS {rss0:.0f} -> {rss1:.0f} MB (max {max(many['rss'], default=rss1):.0f}); "
        f"p99 / one-stream p99 = {_ms(many['lat'], 99) / single_p99:.1f}x",
        flush=True,
    )
    if "echo-load" not in args.skip:
        echo = load(echo_port, object_id, args.streams, args.rate, args.duration, True, **kw)
        _print_load("echo server", args.streams, args.rate, args.duration, echo)


def _print_load(who: str, streams: int, rate: float, seconds: float, r: dict[str, Any]) -> None:
    scheduled = sum(r["sent"]) + sum(r["skipped"])
    print(
        f"{who}: {streams} streams x {rate:g} Hz for {seconds:g} s: "
        f"{r['rate']:.0f} answers/s of {r['offered']:.0f} offered; sent {sum(r['sent'])} of "
        f"{scheduled} ticks ({sum(r['skipped'])} skipped: the stream's window full), "
        f"{len(r['errors'])} errors, {r['silent']} streams never answered (answers per stream "
        f"min {min(r['answered'], default=0)}, median {int(np.median(r['answered'] or [0]))}, "
        f"max {max(r['answered'], default=0)}; first answer after opening p50 "
        f"{_ms(_finite(r['first']), 50):.1f} ms, max {_ms(_finite(r['first']), 100):.1f} ms); "
        f"answers p50 "
        f"{_ms(r['lat'], 50):.2f} ms, p99 {_ms(r['lat'], 99):.2f} ms, max "
        f"{_ms(r['lat'], 100):.1f} ms; health p99 {_ms(r['health'], 99):.2f} ms (max "
        f"{_ms(r['health'], 100):.1f} ms, {len(r['health'])} checks)",
        flush=True,
    )
    causes: dict[str, int] = {}
    for e in r["errors"]:
        cause = e.split("(stream status ", 1)[1].split(":", 1)[0] if "(stream status " in e else "?"
        causes[cause] = causes.get(cause, 0) + 1
    if causes:
        print(f"  errors by the stream's final status: {causes}", flush=True)
    for e in r["errors"][:3]:
        print(f"  error: {e}", flush=True)


def _report_replica(store: Path, tmp: Path, object_id: str) -> None:
    def run(name: str, **kw: Any) -> str:
        first, start, loads = asyncio.run(first_answer(store, tmp, object_id, name, **kw))
        return f"{first * 1e3:.1f} ms (SERVING {start:.1f} s after start; index builds {loads})"

    pre = run("replica-preload", preload=True, warm_recent=0)
    recent = run("replica-recent")
    cold = run("replica-cold", warm_recent=0)
    print(
        f"new replica, first nearest answer after SERVING: --preload {pre}; warmed as "
        f"recently used (SQ_WARM_RECENT default, no --preload): {recent} | baseline, neither "
        f"(SQ_WARM_RECENT=0): {cold}",
        flush=True,
    )


if __name__ == "__main__":
    sys.exit(main())

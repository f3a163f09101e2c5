"""Admission control and the bounded executor of the serving side.

The gRPC server runs every RPC on one asyncio event loop (``grpc.aio``): an open stream costs
a coroutine, not a thread. What may block (store I/O, decoding a grasp set, inline
decompositions and plans) runs in :class:`BlockingPool`, a fixed set of threads, so the loop
keeps answering health checks and cached queries whatever runs beside them.

Each limit refuses work at once with :class:`~sqgrasp.core.errors.Overloaded`
(RESOURCE_EXHAUSTED on gRPC, 429 on REST) and a message naming the setting; nothing waits
in an unbounded queue. The limits come from :class:`~sqgrasp.settings.Settings`:

- ``max_open_streams``: StreamNearestGrasps and WatchJob streams open at once;
- ``max_inflight_per_stream``: requests of one stream read but not yet answered (the server
  then stops reading: the client's sends wait on HTTP/2 flow control);
- ``stream_write_timeout_s``: a client that reads no answer for this long loses its stream;
- ``blocking_threads``: threads of the pool; at most 8 calls per thread wait for one;
- ``max_heavy_jobs`` (the Engine's): uploads, decompositions and plans computed at once.
"""

from __future__ import annotations

import asyncio
import collections
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, TypeVar

from ..concurrency import Slots

if TYPE_CHECKING:
    from ..settings import Settings

T = TypeVar("T")

# Calls allowed to wait for a thread of the pool, per thread: a burst of store reads queues
# briefly; a flood beyond this is refused instead of growing the queue.
QUEUED_PER_THREAD = 8


@dataclass(frozen=True)
class ServerLimits:
    """The serving limits of one gRPC server (see the module docstring)."""

    max_open_streams: int = 4096
    max_inflight_per_stream: int = 32
    stream_write_timeout_s: float = 30.0
    blocking_threads: int = 8

    @classmethod
    def from_settings(cls, settings: Settings) -> ServerLimits:
        return cls(
            max_open_streams=int(settings.max_open_streams),
            max_inflight_per_stream=int(settings.max_inflight_per_stream),
            stream_write_timeout_s=float(settings.stream_write_timeout_s),
            blocking_threads=int(settings.blocking_threads),
        )


class AnswerTurns:
    """Cached nearest queries computed on the event loop, at most ``batch`` per loop pass.

    Every stream's answers are computed here in arrival order (FIFO across streams, so
    each stream keeps its own order); after each batch the worker yields to the loop, so a
    health check, a new call or a write completion waits for at most ``batch`` answers
    (~0.2 ms each) however many streams are busy, instead of one answer per busy stream.
    A query that finds no other waiting is answered at once, in the caller's task (its
    stream then yields on the write of that answer), also at most ``batch`` per loop pass:
    so a pass computes at most two batches whatever the load. Created and used on the
    server's loop only.
    """

    def __init__(self, batch: int = 8) -> None:
        self._batch = batch
        self._todo: collections.deque[tuple[Callable[[], Any], asyncio.Future[Any]]] = (
            collections.deque()
        )
        self._wake = asyncio.Event()
        self._worker: asyncio.Task[None] | None = None
        self._inline = 0  # answers computed in callers' tasks in this loop pass

    def _new_pass(self) -> None:
        self._inline = 0

    async def run(self, fn: Callable[[], T]) -> T:
        """``fn()`` on the loop in its turn; its result or its exception."""
        if not self._todo and self._inline < self._batch:
            # Nothing waits for its turn: answering now keeps the FIFO order and saves two
            # task switches (most of a lock-step answer's cost beside the query itself).
            if self._inline == 0:
                # Runs in the next pass (asyncio runs what a pass schedules in the next).
                asyncio.get_running_loop().call_soon(self._new_pass)
            self._inline += 1
            return fn()
        if self._worker is None:
            self._worker = asyncio.get_running_loop().create_task(self._work())
        fut: asyncio.Future[T] = asyncio.get_running_loop().create_future()
        self._todo.append((fn, fut))
        self._wake.set()
        return await fut

    async def _work(self) -> None:
        todo = self._todo
        while True:
            await self._wake.wait()
            for _ in range(min(self._batch, len(todo))):
                fn, fut = todo.popleft()
                if fut.done():  # its caller was cancelled
                    continue
                try:
                    fut.set_result(fn())
                except Exception as err:  # noqa: BLE001 - handed to the caller
                    fut.set_exception(err)
            if not todo:
                self._wake.clear()
            await asyncio.sleep(0)  # one loop pass: I/O, health checks, writes

    def close(self) -> None:
        if self._worker is not None:
            self._worker.cancel()


class WriteWatch:
    """Cancels the stream's task when one write has waited ``timeout_s`` [s] for the client.

    One timer per stream, re-armed only when it fires: a per-write ``asyncio.timeout`` made
    and cancelled a timer for every answer (a measurable part of the loop's work per
    message). The task sets ``since`` (loop time) before each write and None after it; the
    timer fires at most ``timeout_s`` after a write began, and cancels the task only if that
    same write is still pending (``expired`` then tells the task why it was cancelled).
    """

    def __init__(self, loop: asyncio.AbstractEventLoop, timeout_s: float) -> None:
        self.since: float | None = None
        self.expired = False
        self._loop = loop
        self._timeout = timeout_s
        task = asyncio.current_task()
        assert task is not None, "a stream's watch is made in the stream's own task"
        self.task = task
        self._timer = loop.call_later(timeout_s, self._check)

    def _check(self) -> None:
        since, now = self.since, self._loop.time()
        if since is not None and now - since >= self._timeout:
            self.expired = True
            self.task.cancel()
            return
        left = self._timeout if since is None else self._timeout - (now - since)
        self._timer = self._loop.call_later(left, self._check)

    def close(self) -> None:
        self._timer.cancel()


class BlockingPool:
    """A fixed thread pool for blocking calls made from the event loop, with a bounded queue."""

    def __init__(self, threads: int, name: str = "sqgrasp-blocking") -> None:
        self._executor = ThreadPoolExecutor(max_workers=threads, thread_name_prefix=name)
        self._slots = Slots(
            threads * (1 + QUEUED_PER_THREAD),
            "blocking calls (store reads, index loads, inline work)",
            "SQ_BLOCKING_THREADS",
        )

    async def run(self, fn: Callable[..., T], *args: Any) -> T:
        """``fn(*args)`` on a pool thread; Overloaded when the pool's queue is full."""
        with self._slots.take():
            return await asyncio.get_running_loop().run_in_executor(self._executor, fn, *args)

    def shutdown(self) -> None:
        self._executor.shutdown(wait=False, cancel_futures=True)

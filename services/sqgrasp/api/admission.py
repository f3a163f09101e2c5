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
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any, TypeVar

from ..concurrency import Slots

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
    def from_settings(cls, settings: Any) -> ServerLimits:
        return cls(
            max_open_streams=int(settings.max_open_streams),
            max_inflight_per_stream=int(settings.max_inflight_per_stream),
            stream_write_timeout_s=float(settings.stream_write_timeout_s),
            blocking_threads=int(settings.blocking_threads),
        )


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

"""The services' small concurrency helpers: per-key locks, a thread-safe LRU, and
:class:`Slots`, the count with a ceiling behind every admission limit (a full count refuses
at once with :class:`~sqgrasp.core.errors.Overloaded`, RESOURCE_EXHAUSTED / HTTP 429, naming
its setting, instead of making the caller wait in an unbounded queue)."""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from .core.errors import Overloaded


class KeyLocks:
    """One lock per artifact id being computed, so concurrent requests in this process wait
    for the first instead of computing the same artifact twice. Locks are always taken in
    the order grasps -> superquadrics -> sdf, so they cannot deadlock."""

    def __init__(self) -> None:
        self._guard = threading.Lock()
        self._locks: dict[str, tuple[threading.Lock, int]] = {}

    @contextmanager
    def hold(self, key: str) -> Iterator[None]:
        with self._guard:
            lock, n = self._locks.get(key, (threading.Lock(), 0))
            self._locks[key] = (lock, n + 1)
        try:
            with lock:
                yield
        finally:
            with self._guard:
                lock, n = self._locks[key]
                if n == 1:
                    del self._locks[key]
                else:
                    self._locks[key] = (lock, n - 1)


class LRU:
    """A bounded, thread-safe least-recently-used map (the engine's in-memory query indexes)."""

    def __init__(self, size: int) -> None:
        self.size = size
        self._d: OrderedDict[str, Any] = OrderedDict()
        self._lock = threading.Lock()

    def get(self, key: str) -> Any | None:
        with self._lock:
            v = self._d.get(key)
            if v is not None:
                self._d.move_to_end(key)
            return v

    def put(self, key: str, value: Any) -> None:
        with self._lock:
            self._d[key] = value
            self._d.move_to_end(key)
            while len(self._d) > self.size:
                self._d.popitem(last=False)

    def pop(self, key: str) -> None:
        with self._lock:
            self._d.pop(key, None)

    def __len__(self) -> int:
        return len(self._d)


class Slots:
    """A count with a ceiling, taken without waiting (thread-safe).

    ``what`` and ``setting`` name the limit in the refusal: "too many open streams: 4096 open
    (the limit, SQ_MAX_OPEN_STREAMS); retry later".
    """

    def __init__(self, limit: int, what: str, setting: str) -> None:
        self.limit = int(limit)
        self.what, self.setting = what, setting
        self._n = 0
        self._lock = threading.Lock()

    @property
    def in_use(self) -> int:
        return self._n

    @contextmanager
    def take(self) -> Iterator[None]:
        """Hold one slot for the block; Overloaded if all are taken."""
        with self._lock:
            if self._n >= self.limit:
                raise Overloaded(
                    f"too many {self.what}: {self._n} running (the limit, {self.setting}); "
                    "retry later"
                )
            self._n += 1
        try:
            yield
        finally:
            with self._lock:
                self._n -= 1

"""The live feed: the last gripper pose each object was queried with, and its answer.

``Engine.nearest_grasps`` (every unary and streamed query, REST or gRPC) hands each answer to
:meth:`LiveFeed.publish`; the viewer's server-sent-events route waits on :meth:`LiveFeed.wait`
and draws the gripper and its nearest grasps as a client streams. Publishing is on the query
hot path, so it only stores a reference and wakes the waiters; the JSON is made by the reader,
and a reader slower than the stream skips to the newest answer (a display needs no backlog).
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray


@dataclass(frozen=True)
class LiveQuery:
    """One answered query. object_from_gripper: (4, 4) [m]; result: the NearestResult."""

    seq: int
    object_id: str
    object_from_gripper: NDArray[np.float64]
    result: Any


class LiveFeed:
    """Latest query per object, with a sequence number readers wait past."""

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._latest: dict[str, LiveQuery] = {}
        self._seq = 0

    def publish(
        self, object_id: str, object_from_gripper: NDArray[np.float64], result: Any
    ) -> None:
        with self._cond:
            self._seq += 1
            self._latest[object_id] = LiveQuery(self._seq, object_id, object_from_gripper, result)
            self._cond.notify_all()

    def latest(self, object_id: str) -> LiveQuery | None:
        with self._cond:
            return self._latest.get(object_id)

    def wait(self, object_id: str, after_seq: int, timeout: float) -> LiveQuery | None:
        """The object's latest query once its seq is past ``after_seq``; None after ``timeout`` s."""
        with self._cond:
            self._cond.wait_for(
                lambda: (q := self._latest.get(object_id)) is not None and q.seq > after_seq,
                timeout,
            )
            q = self._latest.get(object_id)
            return q if q is not None and q.seq > after_seq else None

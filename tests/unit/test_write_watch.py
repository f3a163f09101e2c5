"""WriteWatch (api/admission.py): one timer per stream cuts off a write that waits too long,
and never a stream that only sat idle between writes."""

from __future__ import annotations

import asyncio

import pytest

from sqgrasp.api.admission import WriteWatch

TIMEOUT_S = 0.2


async def _writes(durations: list[float], idle_first: float) -> tuple[list[int], bool]:
    """Writes lasting ``durations`` [s] after ``idle_first`` s with none: (the writes that
    finished, whether the watch cut the task off)."""
    loop = asyncio.get_running_loop()
    watch = WriteWatch(loop, TIMEOUT_S)
    done: list[int] = []
    try:
        await asyncio.sleep(idle_first)  # no write pending: the timer only re-arms
        for i, d in enumerate(durations):
            watch.since = loop.time()
            try:
                await asyncio.sleep(d)  # the write, waiting for the client
            except asyncio.CancelledError:
                assert watch.expired
                watch.task.uncancel()
                return done, True
            watch.since = None
            done.append(i)
        return done, False
    finally:
        watch.close()


def test_an_idle_stream_and_writes_shorter_than_the_timeout_are_never_cut_off() -> None:
    # 1.6 timeouts idle, then writes of half a timeout each: the timer fires during several
    # of them, each younger than the timeout.
    done, cut = asyncio.run(_writes([TIMEOUT_S / 2] * 6, idle_first=1.6 * TIMEOUT_S))
    assert (done, cut) == (list(range(6)), False)


@pytest.mark.parametrize("idle_first", [0.0, 0.7 * TIMEOUT_S])
def test_a_write_that_waits_past_the_timeout_is_cut_off_within_two_timeouts(
    idle_first: float,
) -> None:
    async def main() -> tuple[list[int], bool, float]:
        loop = asyncio.get_running_loop()
        t0 = loop.time()
        done, cut = await _writes([0.01, 0.01, 10.0], idle_first)
        return done, cut, loop.time() - t0 - idle_first

    done, cut, took = asyncio.run(main())
    assert (done, cut) == ([0, 1], True)
    assert TIMEOUT_S <= took < 2 * TIMEOUT_S + 0.5, took  # not the write's 10 s


def test_a_cancel_from_elsewhere_is_not_taken_for_the_cut_off() -> None:
    async def main() -> bool:
        loop = asyncio.get_running_loop()
        watch = WriteWatch(loop, TIMEOUT_S)
        try:
            watch.since = loop.time()
            loop.call_later(0.02, watch.task.cancel)  # e.g. the client went away
            with pytest.raises(asyncio.CancelledError):
                await asyncio.sleep(10.0)
            return watch.expired
        finally:
            watch.close()

    async def outer() -> bool:
        return await asyncio.create_task(main())

    assert asyncio.run(outer()) is False

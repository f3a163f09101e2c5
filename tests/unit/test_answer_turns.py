"""AnswerTurns (api/admission.py): cached queries computed on the event loop in FIFO turns,
at most two batches per loop pass (the callers' own and the worker's)."""

from __future__ import annotations

import asyncio
from collections import Counter

import pytest

from sqgrasp.api.admission import AnswerTurns


def test_every_caller_gets_its_own_answers_in_order_and_a_pass_computes_two_batches_at_most() -> (
    None
):
    batch, n_callers, n = 3, 5, 20

    async def main() -> tuple[list[list[tuple[int, int]]], list[int]]:
        loop = asyncio.get_running_loop()
        turns = AnswerTurns(batch=batch)
        passes, ticking = [0], [True]

        def tick() -> None:  # counts the loop's passes
            passes[0] += 1
            if ticking[0]:
                loop.call_soon(tick)

        loop.call_soon(tick)
        computed_in: list[int] = []

        def answer(s: int, i: int) -> tuple[int, int]:
            computed_in.append(passes[0])
            return s, i

        async def caller(s: int) -> list[tuple[int, int]]:
            return [await turns.run(lambda i=i: answer(s, i)) for i in range(n)]

        got = await asyncio.gather(*(caller(s) for s in range(n_callers)))
        ticking[0] = False
        turns.close()
        return list(got), computed_in

    got, computed_in = asyncio.run(main())
    assert got == [[(s, i) for i in range(n)] for s in range(n_callers)]
    per_pass = Counter(computed_in)
    assert max(per_pass.values()) <= 2 * batch, per_pass
    assert len(per_pass) >= n_callers * n / (2 * batch)


def test_an_error_reaches_its_caller_only() -> None:
    async def main() -> list[object]:
        turns = AnswerTurns(batch=2)

        def fail() -> int:
            raise ValueError("bad query")

        async def one(fn: object) -> object:
            try:
                return await turns.run(fn)  # type: ignore[arg-type]
            except ValueError as err:
                return str(err)

        out = await asyncio.gather(*(one(fail if k == 3 else (lambda k=k: k)) for k in range(8)))
        turns.close()
        return list(out)

    assert asyncio.run(main()) == [0, 1, 2, "bad query", 4, 5, 6, 7]


@pytest.mark.parametrize("batch", [1, 8])
def test_a_lone_caller_is_answered_without_waiting_a_pass(batch: int) -> None:
    async def main() -> bool:
        turns = AnswerTurns(batch=batch)
        task = asyncio.ensure_future(turns.run(lambda: 42))
        await asyncio.sleep(0)  # one pass: enough only when it was answered at once
        done = task.done() and task.result() == 42
        turns.close()
        return done

    assert asyncio.run(main())

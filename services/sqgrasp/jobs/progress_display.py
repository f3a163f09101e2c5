"""Show a job's progress while a command waits for it: a rich bar on a terminal, plain lines otherwise.

Both go to stderr, so ``--json`` output on stdout stays one JSON object. The plain form prints
a line when the message changes or the fraction moves by ``PLAIN_STEP``, so a log file or CI
output gets a bounded number of lines.
"""

from __future__ import annotations

import sys
from collections.abc import Iterable
from typing import IO

from .records import JobRecord

PLAIN_STEP = 0.1  # a plain line at least every 10 % (and on every new message)


def follow(records: Iterable[JobRecord], what: str, stream: IO[str] | None = None) -> JobRecord:
    """Consume ``records`` (a job's successive states, as ``JobQueue.watch`` yields them),
    showing each, and return the last one.

    what : a short label, e.g. "decompose mesh:sha256:1234abcd".
    stream : where to draw (default stderr); a bar only if it is a terminal.
    """
    out = stream if stream is not None else sys.stderr
    if out.isatty():
        return _follow_bar(records, what, out)
    return _follow_plain(records, what, out)


def _follow_plain(records: Iterable[JobRecord], what: str, out: IO[str]) -> JobRecord:
    last: JobRecord | None = None
    shown_fraction, shown_message = -1.0, None
    for rec in records:
        last = rec
        if rec.message != shown_message or rec.progress - shown_fraction >= PLAIN_STEP or rec.done:
            print(f"{what}: {rec.progress * 100:5.1f}% {rec.state}: {rec.message}", file=out)
            out.flush()
            shown_fraction, shown_message = rec.progress, rec.message
    if last is None:
        raise RuntimeError(f"{what}: the job queue yielded no record")
    return last


def _follow_bar(records: Iterable[JobRecord], what: str, out: IO[str]) -> JobRecord:
    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    last: JobRecord | None = None
    columns = (
        TextColumn("{task.description}"),
        BarColumn(),
        TextColumn("{task.percentage:>5.1f}%"),
        TimeElapsedColumn(),
        TextColumn("{task.fields[message]}"),
    )
    with Progress(*columns, console=Console(file=out), transient=False) as bar:
        task = bar.add_task(what, total=1.0, message="queued")
        for rec in records:
            last = rec
            bar.update(task, completed=rec.progress, message=f"{rec.state}: {rec.message}")
    if last is None:
        raise RuntimeError(f"{what}: the job queue yielded no record")
    return last

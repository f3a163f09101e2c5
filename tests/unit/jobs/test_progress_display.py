"""How a command shows a job it waits for: a rich bar on a terminal, bounded plain lines otherwise."""

from __future__ import annotations

import io

from sqgrasp.jobs.progress_display import follow
from sqgrasp.jobs.records import JobRecord


def _records(n: int = 200) -> list[JobRecord]:
    recs = [JobRecord("decompose-1", "decompose", "queued", 0.0, "queued")]
    recs += [
        JobRecord(
            "decompose-1", "decompose", "running", i / n, "computing" if i < n // 2 else "fitting"
        )
        for i in range(n)
    ]
    recs.append(JobRecord("decompose-1", "decompose", "succeeded", 1.0, "done"))
    return recs


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_plain_lines_are_few_and_end_with_the_outcome() -> None:
    out = io.StringIO()
    last = follow(_records(), "decompose", out)
    lines = out.getvalue().splitlines()
    assert last.state == "succeeded"
    assert lines[0] == "decompose:   0.0% queued: queued"
    assert lines[-1] == "decompose: 100.0% succeeded: done"
    assert 10 <= len(lines) <= 16  # a line per message or per 10 %, not one per update


def test_a_terminal_gets_a_bar() -> None:
    out = _Terminal()
    last = follow(_records(), "decompose", out)
    text = out.getvalue()
    assert last.state == "succeeded"
    assert "decompose" in text and "100.0%" in text and "succeeded: done" in text
    assert "\x1b[" in text  # drawn with terminal control sequences, not plain lines

"""Jobs: RQ over Redis when a broker is configured, else an in-process thread runner.

Both run the same job functions (``base.run_job`` -> ``Engine.execute``); a job's id is
derived from its result artifact id, so duplicate submissions share one job.
"""

from __future__ import annotations

from typing import Any

__all__ = ["InProcessJobQueue", "JobQueue", "JobRecord", "job_id_for"]


def __getattr__(name: str) -> Any:
    # Loaded on first use (PEP 562), so importing ``sqgrasp.jobs.cli`` for the command line's
    # parser does not pull in the store and numpy.
    if name in ("InProcessJobQueue", "JobQueue"):
        from . import base

        return getattr(base, name)
    if name in ("JobRecord", "job_id_for"):
        from . import records

        return getattr(records, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")

"""Jobs: RQ over Redis when a broker is configured, else an in-process thread runner.

Both run the same job functions (``base.run_job`` -> ``Engine.execute``); a job's id is
derived from its result artifact id, so duplicate submissions share one job.
"""

from .base import InProcessJobQueue, JobQueue
from .records import JobRecord, job_id_for

__all__ = ["InProcessJobQueue", "JobQueue", "JobRecord", "job_id_for"]

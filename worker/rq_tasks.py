"""The functions RQ workers run (referenced by dotted path, JSON arguments): thin wrappers of :mod:`worker.jobs`
that fan out chunks on the current queue and mark the job failed when the last retry of a step fails."""

from __future__ import annotations

from typing import Any

from . import jobs
from .executors import RQExecutor
from .settings import get_settings


def _current():
    from rq import get_current_job

    return get_current_job()


def _final_attempt(job) -> bool:
    return job is None or not job.retries_left


def plan(job_id: str) -> dict[str, Any]:
    """Plan the job and enqueue its chunks (deterministic RQ ids, so a retried plan re-enqueues the same ids)."""
    current = _current()
    try:
        out = jobs.plan_job(job_id)
        if out["chunks"]:
            RQExecutor(get_settings(), connection=current.connection).enqueue_chunks(job_id, out["chunks"])
        return out
    except Exception as exc:
        if _final_attempt(current):
            jobs.fail_job(job_id, f"planning failed: {type(exc).__name__}: {exc}")
        raise


def chunk(job_id: str, chunk_index: int) -> dict[str, Any]:
    """Evaluate one chunk (the last one to finish finalizes the job)."""
    current = _current()
    try:
        return jobs.run_chunk(job_id, int(chunk_index), worker=getattr(current, "worker_name", None))
    except Exception as exc:
        if _final_attempt(current):
            jobs.fail_job(job_id, f"chunk {chunk_index} failed: {type(exc).__name__}: {exc}")
        raise


def finalize(job_id: str) -> int | None:
    """Finalize a job whose chunks all succeeded (enqueued by the reconciler when a finalizer was lost)."""
    return jobs.finalize_job(job_id)

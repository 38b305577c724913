"""The functions RQ workers run (referenced by dotted path, JSON arguments): thin wrappers of :mod:`worker.jobs`
that fan out chunks on the current queue, enqueue the render step once a chunk (or a lost finalizer's entry)
finalized the job, split the job's tail when a chunk finished with nothing of its job left in the queue
(:mod:`worker.chunking`), and mark the job failed when the last retry of a step fails.

Failure policy (see :mod:`worker.retry`):

* a database / Redis outage is retried in this process with backoff and jitter for
  ``settings.transient_retry_window_s``; if it outlasts that, the entry goes back to the queue *with its retry budget
  refunded* — an outage never fails a job;
* anything else (a crash, a bug, RQ's ``JobTimeoutException``) spends one of ``settings.retry_max`` retries; a retried
  entry waits ``crash_retry_base_s·2^(n-1)`` s at most (full jitter) before it runs again; after the last retry the
  job is marked failed with the reason (a timed-out chunk says so) — never ``succeeded`` with holes.
"""

from __future__ import annotations

import logging
import time
from typing import Any

from . import jobs
from .executors import RQExecutor
from .retry import backoff_delay, is_transient, retry_per_settings
from .settings import get_settings

log = logging.getLogger(__name__)


def _current():
    from rq import get_current_job

    return get_current_job()


def _final_attempt(job) -> bool:
    return job is None or not job.retries_left


def _attempt_number(job, settings) -> int:
    """0 for the first run of an entry, n for its n-th retry."""
    if job is None or job.retries_left is None:
        return 0
    return max(int(settings.retry_max) - int(job.retries_left), 0)


def _crash_backoff(job, settings) -> None:
    n = _attempt_number(job, settings)
    if n > 0:
        delay = backoff_delay(n - 1, base_s=settings.crash_retry_base_s, cap_s=settings.crash_retry_cap_s)
        log.warning("%s: retry %d after a failure; waiting %.1f s", getattr(job, "id", "?"), n, delay)
        time.sleep(delay)


def _refund(job) -> None:
    """Give back the retry this failure is about to spend (it was the infrastructure, not the work)."""
    if job is not None:
        job.retries_left = (job.retries_left or 0) + 1


def _reason(exc: BaseException, settings) -> str:
    if jobs._timeout_exceptions() and isinstance(exc, jobs._timeout_exceptions()):
        return f"timed out after {settings.job_timeout_s} s (job_timeout_s): {exc}"
    return f"{type(exc).__name__}: {exc}"


def _run(step: str, job_id: str, fn) -> Any:
    settings = get_settings()
    current = _current()
    _crash_backoff(current, settings)
    try:
        return retry_per_settings(fn, f"{step} of job {job_id}", settings)
    except Exception as exc:
        if is_transient(exc):
            _refund(current)
            log.error(
                "%s of job %s: infrastructure still unreachable; re-queued without spending a retry", step, job_id
            )
        elif _final_attempt(current):
            try:
                jobs.fail_job(job_id, f"{step} failed: {_reason(exc, settings)}")
            except Exception:  # noqa: BLE001 - the reconciler fails it from the failed entry later
                log.exception("could not mark job %s failed", job_id)
        raise


def _workers_on_queue(job) -> int | None:
    """How many RQ workers listen on this entry's queue now (None if unknown): the plan gives each one a chunk."""
    if job is None:
        return None
    try:
        from rq import Queue, Worker

        return Worker.count(queue=Queue(job.origin, connection=job.connection)) or None
    except Exception:  # noqa: BLE001 - only a sizing hint
        log.warning("could not count the workers of queue %s", getattr(job, "origin", "?"), exc_info=True)
        return None


def _executor(current) -> RQExecutor:
    return RQExecutor(get_settings(), connection=current.connection)


def _follow_up(job_id: str, out: dict[str, Any], current) -> None:
    """After a chunk: the render step if it finalized the job, else a tail split for this now idle worker. Best
    effort: the chunk's result is already stored, and a lost follow-up costs pictures or balance, not data."""
    if current is None or out.get("status") != "succeeded":
        return
    try:
        if out.get("finalized"):
            _executor(current).enqueue_render(job_id)
            return
        from .chunking import split_tail
        from .runtime import get_database

        settings = get_settings()
        new = split_tail(get_database(settings.database_url), settings, job_id)
        if new:
            _executor(current).enqueue_chunks(job_id, new)
    except Exception:  # noqa: BLE001 - the reconciler enqueues a split-off chunk whose entry got lost
        log.exception("follow-up of a chunk of job %s failed", job_id)


def plan(job_id: str) -> dict[str, Any]:
    """Plan the job and enqueue its chunks (deterministic RQ ids, so a retried plan re-enqueues the same ids)."""
    current = _current()

    def step():
        out = jobs.plan_job(job_id, workers=_workers_on_queue(current))
        if out["chunks"]:
            RQExecutor(get_settings(), connection=current.connection).enqueue_chunks(job_id, out["chunks"])
        return out

    return _run("planning", job_id, step)


def chunk(job_id: str, chunk_index: int) -> dict[str, Any]:
    """Evaluate one chunk (the last one to finish finalizes the job; then the render step is enqueued)."""
    current = _current()
    out = _run(
        f"chunk {chunk_index}",
        job_id,
        lambda: jobs.run_chunk(job_id, int(chunk_index), worker=getattr(current, "worker_name", None)),
    )
    _follow_up(job_id, out, current)
    return out


def finalize(job_id: str) -> int | None:
    """Finalize a job whose chunks all succeeded (enqueued by the reconciler when a finalizer was lost), then
    enqueue its render step."""
    out = _run("finalize", job_id, lambda: jobs.finalize_job(job_id))
    if out is not None:
        _follow_up(job_id, {"status": "succeeded", "finalized": True}, _current())
    return out


def render(job_id: str) -> dict[str, Any]:
    """The job's pictures (:func:`worker.visual_jobs.render_job`; records a failure, never raises one)."""
    from .visual_jobs import render_job

    return render_job(job_id)

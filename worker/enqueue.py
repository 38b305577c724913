"""The enqueue side the API and CLI use: create a job row, hand it to an executor, cancel it, wait for it.

Never imports ``sim`` (the API process may run without dartpy). Outbox rule: the DB row is committed first,
then the job is enqueued; if the process dies in between, the reconciler (:mod:`worker.reaper`) enqueues it.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from importlib import metadata
from typing import Any

import sqlalchemy as sa

from db import queries
from db.models import Job, JobStatus
from db.session import Database

from .executors import Executor, LocalExecutor, RQExecutor
from .job_settings import JobRequest, JobSettings
from .limits import JobLimitError, check_job
from .settings import Settings, get_settings

__all__ = ["JobLimitError", "UnknownHand", "UnknownObject", "cancel", "create_job", "make_executor", "submit"]


class UnknownObject(LookupError):
    """The job names an object id that is not in the database."""


class UnknownHand(LookupError):
    """The job names a hand that is not in the database (see ``GET /v1/hands``)."""


def make_executor(
    settings: Settings | None = None, *, database_url: str | None = None, n_workers: int | None = None
) -> Executor:
    """RQ when ``settings.redis_url`` is set, else a local process pool on ``database_url`` (embedded mode)."""
    settings = settings or get_settings()
    if settings.redis_url:
        return RQExecutor(settings)
    return LocalExecutor(settings, database_url=database_url, n_workers=n_workers)


def software_versions() -> dict[str, str]:
    """Versions recorded with every job for provenance (read from package metadata; nothing is imported)."""
    out: dict[str, str] = {}
    for dist in ("graspset", "dartpy", "numpy", "scipy", "trimesh", "coacd"):
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            pass
    return out


def create_job(
    database: Database,
    request: JobRequest | Mapping[str, Any],
    *,
    idempotency_key: str | None = None,
    settings: Settings | None = None,
    executor_kind: str | None = None,
) -> tuple[Job, bool]:
    """Validate the request, insert the job row (committed) and return ``(job, created)``.

    With an ``idempotency_key`` seen before, the existing job is returned and ``created`` is False.
    Raises ``pydantic.ValidationError`` for a bad body, :class:`UnknownObject` / :class:`UnknownHand`.
    """
    settings = settings or get_settings()
    req = request if isinstance(request, JobRequest) else JobRequest.model_validate(dict(request))
    job_settings: JobSettings = req.settings()
    body_settings = job_settings.model_dump(mode="json")
    check_job(body_settings, settings)  # JobLimitError (a ValueError) before anything is stored
    with database.write() as s:
        if idempotency_key is not None:
            existing = s.scalars(sa.select(Job).where(Job.idempotency_key == idempotency_key)).one_or_none()
            if existing is not None:
                return existing, False
        if queries.get_object(s, req.object_id) is None:
            raise UnknownObject(f"no object with id {req.object_id}")
        hand = queries.get_hand(s, req.hand)
        if hand is None:
            raise UnknownHand(f"unknown hand {req.hand!r}")
        body = {"object_id": req.object_id, "hand": req.hand, **body_settings}
        return queries.create_job(
            s,
            object_id=req.object_id,
            hand_id=hand.id,
            settings=body,
            seed=job_settings.sampling.seed,
            idempotency_key=idempotency_key,
            chunk_size=job_settings.chunk_size or settings.chunk_size,
            n_candidates=job_settings.sampling.n_candidates,
            n_samples=job_settings.uncertainty.n_samples,
            software_versions=software_versions(),
            executor=executor_kind,
        )


def submit(
    database: Database,
    executor: Executor,
    request: JobRequest | Mapping[str, Any],
    *,
    idempotency_key: str | None = None,
    settings: Settings | None = None,
) -> tuple[Job, bool]:
    """:func:`create_job` then enqueue it if it is new. Returns ``(job, created)``."""
    job, created = create_job(
        database, request, idempotency_key=idempotency_key, settings=settings, executor_kind=executor.kind
    )
    if created:
        executor.submit_job(job.id)
    return job, created


def resume_jobs(database: Database, executor: Executor) -> list[str]:
    """Hand every unfinished job of this executor kind back to it (embedded mode after a restart: the local pool
    died with its process). Plans are idempotent, so a resumed job only runs its unfinished chunks. Returns the ids.

    For RQ the reconciler (:mod:`worker.reaper`) does this continuously; calling it is harmless but not needed.
    """
    with database.session() as s:
        jobs = queries.list_jobs(s, status=[JobStatus.queued, JobStatus.running], limit=100_000)
        ids = [j.id for j in jobs if j.executor == executor.kind and not j.cancel_requested]
    for job_id in ids:
        executor.submit_job(job_id)
    return ids


def cancel(database: Database, executor: Executor | None, job_id: str) -> Job | None:
    """Cancel a job: DB status ``canceled`` + flag (running chunks stop at the next check), queued work dropped.

    Returns the job (None if unknown). A job already succeeded/failed keeps its status.
    """
    with database.write() as s:
        job = queries.request_cancel(s, job_id)
    if job is not None and executor is not None:
        if isinstance(executor, RQExecutor):
            executor.cancel_job(job_id, n_chunks=job.n_chunks)
        else:
            executor.cancel_job(job_id)
    return job


def wait_for_job(
    database: Database,
    job_id: str,
    *,
    timeout_s: float | None = None,
    poll_s: float = 0.5,
    on_progress: Callable[[Job], None] | None = None,
) -> Job:
    """Poll the DB until the job is terminal (or ``timeout_s`` passes: ``TimeoutError``); returns the job."""
    deadline = None if timeout_s is None else time.monotonic() + timeout_s
    while True:
        with database.session() as s:
            job = queries.get_job(s, job_id)
        if job is None:
            raise LookupError(f"no job {job_id}")
        if on_progress is not None:
            on_progress(job)
        if JobStatus(job.status).is_terminal:
            return job
        if deadline is not None and time.monotonic() > deadline:
            raise TimeoutError(f"job {job_id} still {JobStatus(job.status).value} after {timeout_s} s")
        time.sleep(poll_s)

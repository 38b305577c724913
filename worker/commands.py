"""The job use cases every front end calls (API routes, dashboard, CLI): submit, cancel, wait, resume.

Never imports the simulator (``sim.engine``/dartpy): the API process may run without it. Outbox rule: the job row is
committed first, then the job is handed to the executor; if the hand-off fails (or the process dies in between), the
row stays ``queued`` and the reconciler (:mod:`worker.reaper`) or :func:`resume_jobs` enqueues it. Errors for the
caller are :class:`worker.errors.AppError` subclasses (``pydantic.ValidationError`` for a malformed body).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Mapping
from typing import Any

import sqlalchemy as sa
from sqlalchemy.exc import IntegrityError

from db import queries
from db.models import Job, JobStatus
from db.session import Database

from .errors import (
    IdempotencyKeyReused,
    JobFinished,
    JobLimitError,
    JobNotFound,
    UnknownGraspFile,
    UnknownHand,
    UnknownObject,
)
from .executors import Executor, LocalExecutor, RQExecutor
from .settings import Settings, get_settings
from .spec import JobSpec, check_callback_url, check_grasps_for_hand, submitted_settings
from .versions import software_versions

__all__ = [
    "JobLimitError",
    "UnknownHand",
    "UnknownObject",
    "cancel",
    "create_job",
    "make_executor",
    "resume_jobs",
    "submit",
    "wait_for_job",
]

log = logging.getLogger(__name__)


def make_executor(
    settings: Settings | None = None, *, database_url: str | None = None, n_workers: int | None = None
) -> Executor:
    """RQ when ``settings.redis_url`` is set, else a local process pool on ``database_url`` (embedded mode)."""
    settings = settings or get_settings()
    if settings.redis_url:
        return RQExecutor(settings)
    return LocalExecutor(settings, database_url=database_url, n_workers=n_workers)


def create_job(
    database: Database,
    request: JobSpec | Mapping[str, Any],
    *,
    idempotency_key: str | None = None,
    settings: Settings | None = None,
    executor_kind: str | None = None,
) -> tuple[Job, bool]:
    """Validate the request whole (:meth:`JobSpec.check`), insert the job row (committed), return ``(job, created)``.

    With an ``idempotency_key`` seen before and the same body, the existing job is returned and ``created`` is False
    (also when a concurrent request with that key committed first); with another body it is
    :class:`IdempotencyKeyReused`. A refinement job (``grasp_file``) gets ``sampling.n_candidates`` = the grasps it
    takes from the file. Raises ``pydantic.ValidationError`` for a malformed body, :class:`JobLimitError` (and its
    :class:`GraspsDoNotFitHand`), :class:`UnknownObject`, :class:`UnknownHand`, :class:`UnknownGraspFile`,
    :class:`CallbackNotAllowed`.
    """
    settings = settings or get_settings()
    spec = request if isinstance(request, JobSpec) else JobSpec.model_validate(dict(request))
    if spec.callback_url is not None:
        check_callback_url(spec.callback_url, list(settings.callback_allowed_hosts))
    if spec.grasp_file is not None:
        with database.session() as s:
            grasp_file = queries.get_grasp_file(s, spec.grasp_file.id)
            if grasp_file is None:
                raise UnknownGraspFile(f"no grasp file with id {spec.grasp_file.id}")
            grasps = grasp_file.grasps[: spec.grasp_file.limit]
            check_grasps_for_hand(spec.hand, grasp_file.format, grasps)
        spec = spec.with_candidates(len(grasps))
    spec.check(settings)  # JobLimitError before anything is stored
    try:
        job, created = _insert_job(database, spec, idempotency_key, settings, executor_kind)
    except IntegrityError:  # a concurrent request with the same Idempotency-Key committed first: this is its replay
        job, created = _insert_job(database, spec, idempotency_key, settings, executor_kind)
    if not created and submitted_settings(job.settings) != spec.stored_settings():
        raise IdempotencyKeyReused(job.id)
    return job, created


def _insert_job(
    database: Database, spec: JobSpec, idempotency_key: str | None, settings: Settings, executor_kind: str | None
) -> tuple[Job, bool]:
    with database.write() as s:
        if idempotency_key is not None:
            existing = s.scalars(sa.select(Job).where(Job.idempotency_key == idempotency_key)).one_or_none()
            if existing is not None:
                return existing, False
        if queries.get_object(s, spec.object_id) is None:
            raise UnknownObject(f"no object with id {spec.object_id}")
        hand = queries.find_hand(s, spec.hand)  # a name, or an uploaded hand's sha256 id
        if hand is None:
            raise UnknownHand(f"unknown hand {spec.hand!r}")
        job, created = queries.create_job(
            s,
            object_id=spec.object_id,
            hand_id=hand.id,
            settings=spec.stored_settings(),
            seed=spec.sampling.seed,
            idempotency_key=idempotency_key,
            chunk_size=spec.chunk_size or settings.chunk_size,
            n_candidates=spec.sampling.n_candidates,
            n_samples=spec.uncertainty.n_samples,
            software_versions=software_versions(),
            executor=executor_kind,
        )
        if created and spec.callback_url is not None:
            queries.create_callback(s, job.id, spec.callback_url)
        return job, created


def submit(
    database: Database,
    executor: Executor,
    request: JobSpec | Mapping[str, Any],
    *,
    idempotency_key: str | None = None,
    settings: Settings | None = None,
) -> tuple[Job, bool]:
    """:func:`create_job`, then hand a new job to the executor. Returns ``(job, created)``.

    A failed hand-off is logged and leaves the row ``queued`` for the reconciler (outbox rule).
    """
    job, created = create_job(
        database, request, idempotency_key=idempotency_key, settings=settings, executor_kind=executor.kind
    )
    if created:
        try:
            executor.submit_job(job.id)
        except Exception:  # the row stays queued; the reconciler enqueues it
            log.exception("enqueue of job %s failed; left queued for the reconciler", job.id)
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


def cancel(database: Database, executor: Executor | None, job_id: str, *, refuse_finished: bool = False) -> Job:
    """Cancel a job: DB status ``canceled`` + flag (running chunks stop at the next check), queued work dropped.

    Returns the job. A job already succeeded/failed keeps its status (or, with ``refuse_finished``, any finished job
    raises :class:`JobFinished`); an unknown id raises :class:`JobNotFound`. The DB flag is authoritative: if
    dropping the queued work fails, that is logged and the chunks still stop at their next check.
    """
    if refuse_finished:
        with database.session() as s:
            job = queries.get_job(s, job_id)
            if job is not None and JobStatus(job.status).is_terminal:
                raise JobFinished(job_id, JobStatus(job.status).value)
    with database.write() as s:
        found = queries.request_cancel(s, job_id)
    if found is None:
        raise JobNotFound(f"no job {job_id}")
    if executor is not None:
        try:
            executor.cancel_job(job_id)
        except Exception:  # the DB flag is authoritative; chunks check it before each candidate
            log.exception("cancel of job %s: dropping queued work failed", job_id)
    return found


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
            raise JobNotFound(f"no job {job_id}")
        if on_progress is not None:
            on_progress(job)
        if JobStatus(job.status).is_terminal:
            return job
        if deadline is not None and time.monotonic() > deadline:
            raise TimeoutError(f"job {job_id} still {JobStatus(job.status).value} after {timeout_s} s")
        time.sleep(poll_s)

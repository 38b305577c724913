"""``/v1/jobs``: submit (202 + Location, ``Idempotency-Key``), list, status, cancel.

Thin callers of the use cases (:mod:`worker.commands`) and the read models (:mod:`service.views`); their errors are
:class:`worker.errors.AppError` subclasses, which the app maps to problem+json (:mod:`service.api.problems`). The SQL
row is written first (status ``queued``) and committed; then the job is handed to the executor (outbox rule).
"""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Annotated

from fastapi import APIRouter, Header, Query, Request, Response

from db.models import JobStatus
from service import views
from service.api.deps import MAX_DB_INT, DatabaseDep, ExecutorDep, JobIdPath, OffsetQuery, SessionDep
from service.api.problems import problem_responses
from service.api.schemas import JobCreate, JobPublic, JobsPublic
from service.api.security import ReadAccess, SubmitAccess
from worker import commands

router = APIRouter(prefix="/v1/jobs", tags=["jobs"])


@router.post(
    "",
    status_code=202,
    response_model=JobPublic,
    dependencies=[SubmitAccess],
    responses=problem_responses(401, 403, 409, 422),
)
def create_job(
    body: JobCreate,
    request: Request,
    response: Response,
    db: DatabaseDep,
    executor: ExecutorDep,
    idempotency_key: Annotated[str | None, Header(alias="Idempotency-Key", max_length=200, min_length=1)] = None,
) -> JobPublic:
    """Submit a grasp-set job → 202 + ``Location``. The same ``Idempotency-Key`` with the same body returns the first
    job (nothing new is created or enqueued); with a different body it is a 409 problem."""
    job, _ = commands.submit(db, executor, body, idempotency_key=idempotency_key, settings=request.app.state.settings)
    response.headers["Location"] = f"/v1/jobs/{job.id}"
    with db.session() as s:
        return views.job_detail(s, job.id)


@router.get("", response_model=JobsPublic, dependencies=[ReadAccess])
def list_jobs(
    session: SessionDep,
    status: Annotated[list[JobStatus] | None, Query(description="filter by status (repeatable)")] = None,
    object_id: Annotated[int | None, Query(ge=1, le=MAX_DB_INT)] = None,
    limit: Annotated[int, Query(ge=1, le=1000)] = 100,
    offset: OffsetQuery = 0,
) -> JobsPublic:
    """Jobs, newest first."""
    rows = views.job_rows(session, status=status, object_id=object_id, limit=limit, offset=offset)
    now = datetime.now(UTC)
    return JobsPublic(
        data=[views.job_public(r, now) for r in rows],
        count=views.count_jobs(session, status=status, object_id=object_id),
    )


@router.get("/{job_id}", response_model=JobPublic, dependencies=[ReadAccess], responses=problem_responses(404))
def get_job(job_id: JobIdPath, session: SessionDep) -> JobPublic:
    """Status, per-stage counts, trials done/planned, trials/s, ETA, errors; ``grasp_set_id`` once succeeded."""
    return views.job_detail(session, job_id)


@router.delete(
    "/{job_id}", response_model=JobPublic, dependencies=[SubmitAccess], responses=problem_responses(401, 403, 404, 409)
)
def cancel_job(job_id: JobIdPath, db: DatabaseDep, executor: ExecutorDep) -> JobPublic:
    """Cancel a queued or running job: status ``canceled`` at once; queued work is dropped and running chunks stop
    at their next candidate. A finished job is a 409 problem."""
    commands.cancel(db, executor, job_id, refuse_finished=True)
    with db.session() as s:
        return views.job_detail(s, job_id)

"""``/v1/jobs``: submit (202 + Location, ``Idempotency-Key``), list, status, cancel.

The SQL row is written first (status ``queued``) and committed; then the job is handed to the executor. If the
hand-off fails the row stays ``queued`` and the worker side's reconciler enqueues it later (outbox rule).
"""

from __future__ import annotations

import logging
from datetime import UTC, datetime
from typing import Annotated

import sqlalchemy as sa
from fastapi import APIRouter, Header, Query, Request, Response
from sqlalchemy.exc import IntegrityError

from db import queries
from db.models import Candidate, GraspSet, GraspSetMember, Hand, Job, JobStatus
from service.api.deps import MAX_DB_INT, DatabaseDep, ExecutorDep, JobIdPath, OffsetQuery, SessionDep
from service.api.grasp_views import p_success_ci95
from service.api.problems import ProblemError, problem_responses
from service.api.schemas import CandidateFailure, JobCounts, JobCreate, JobPublic, JobsPublic, SelectedGrasp
from service.api.security import ReadAccess, SubmitAccess
from service.explain import explain_job
from worker import enqueue
from worker.job_settings import EFFECTIVE_KEY

log = logging.getLogger(__name__)
router = APIRouter(prefix="/v1/jobs", tags=["jobs"])
MAX_FAILURES = 20  # candidate failures listed in GET /v1/jobs/{id}
MAX_SELECTED = 10  # grasp-set members listed in GET /v1/jobs/{id}


def job_public(job: Job, hand_name: str, grasp_set_id: int | None, now: datetime | None = None) -> JobPublic:
    """The job's JSON; rates are from its timestamps: trials/s over the running time, ETA from the candidate rate."""
    rate, eta = queries.job_rate(job, now)
    links = {"self": f"/v1/jobs/{job.id}", "object": f"/v1/objects/{job.object_id}"}
    if grasp_set_id is not None:
        links["grasp_set"] = f"/v1/grasp-sets/{grasp_set_id}"
    return JobPublic(
        id=job.id,
        status=JobStatus(job.status).value,
        object_id=job.object_id,
        hand=hand_name,
        settings=job.settings,
        seed=job.seed,
        counts=JobCounts(
            candidates_planned=job.candidates_planned,
            candidates_done=job.candidates_done,
            stopped_prefilter=job.stopped_prefilter or 0,
            stopped_nominal=job.stopped_nominal,
            stopped_stage2=job.stopped_stage2,
            ran_full=job.ran_full,
            candidates_failed=job.candidates_failed,
            trials_infeasible=job.trials_infeasible or 0,
        ),
        trials_done=job.trials_done,
        trials_planned=job.trials_planned,
        progress=job.progress,
        trials_per_s=rate,
        eta_s=eta,
        error=job.error,
        grasp_set_id=grasp_set_id,
        executor=job.executor,
        created_at=job.created_at,
        friction=(job.settings.get(EFFECTIVE_KEY) or {}).get("friction"),
        sampler=(job.settings.get(EFFECTIVE_KEY) or {}).get("sampler"),
        started_at=job.started_at,
        finished_at=job.finished_at,
        links=links,
    )


def load_job_public(session, job_id: str) -> JobPublic:
    row = session.execute(
        sa.select(Job, Hand.name, GraspSet.id)
        .join(Hand, Hand.id == Job.hand_id)
        .outerjoin(GraspSet, GraspSet.job_id == Job.id)
        .where(Job.id == job_id)
    ).first()
    if row is None:
        raise ProblemError(404, "not-found", f"no job {job_id}")
    out = job_public(*row)
    failed = session.execute(
        sa.select(Candidate.index, Candidate.status, Candidate.stopped_early, Candidate.failure_reason)
        .where(Candidate.job_id == job_id, Candidate.failure_reason.is_not(None))
        .order_by(Candidate.index)
        .limit(MAX_FAILURES)
    ).all()
    out.failures = [
        CandidateFailure(candidate_index=i, status=getattr(st, "value", st), stopped_early=se, reason=r)
        for i, st, se, r in failed
    ]
    if out.grasp_set_id is not None:
        members = session.execute(
            sa.select(GraspSetMember.rank, Candidate)
            .join(Candidate, Candidate.id == GraspSetMember.candidate_id)
            .where(GraspSetMember.grasp_set_id == out.grasp_set_id)
            .order_by(GraspSetMember.rank)
            .limit(MAX_SELECTED)
        ).all()
        out.selected = [
            SelectedGrasp(
                rank=rank,
                candidate_index=c.index,
                dbu=c.dbu,
                dcu=c.dcu,
                p_success=c.p_success,
                p_success_ci95=p_success_ci95(c),
            )
            for rank, c in members
        ]
    out.explanation = explain_job(session, row[0])
    return out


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
    settings = request.app.state.settings
    try:
        try:
            job, created = enqueue.create_job(
                db,
                body,
                idempotency_key=idempotency_key,
                settings=settings,
                executor_kind=getattr(executor, "kind", None),
            )
        except IntegrityError:
            # A concurrent request with the same Idempotency-Key committed first: this one is its replay.
            job, created = enqueue.create_job(
                db,
                body,
                idempotency_key=idempotency_key,
                settings=settings,
                executor_kind=getattr(executor, "kind", None),
            )
    except enqueue.JobLimitError as exc:
        raise ProblemError(422, "job-limits", str(exc), title="Job outside the limits", errors=exc.errors) from exc
    except enqueue.UnknownHand as exc:
        raise ProblemError(422, "unknown-hand", f"{exc}; see GET /v1/hands") from exc
    except enqueue.UnknownObject as exc:
        raise ProblemError(422, "unknown-object", f"{exc}; upload it with POST /v1/objects") from exc
    submitted = {k: v for k, v in job.settings.items() if k != EFFECTIVE_KEY}
    if not created and submitted != body.stored_settings():
        raise ProblemError(
            409, "idempotency-key-reused", "this Idempotency-Key was used for a different job body", job_id=job.id
        )
    if created:
        try:
            executor.submit_job(job.id)
        except Exception:  # the row stays queued; the reconciler enqueues it (outbox rule)
            log.exception("enqueue of job %s failed; left queued for the reconciler", job.id)
    response.headers["Location"] = f"/v1/jobs/{job.id}"
    with db.session() as s:
        return load_job_public(s, job.id)


@router.get("", response_model=JobsPublic, dependencies=[ReadAccess])
def list_jobs(
    session: SessionDep,
    status: Annotated[list[JobStatus] | None, Query(description="filter by status (repeatable)")] = None,
    object_id: Annotated[int | None, Query(ge=1, le=MAX_DB_INT)] = None,
    limit: Annotated[int, Query(ge=1, le=1000)] = 100,
    offset: OffsetQuery = 0,
) -> JobsPublic:
    """Jobs, newest first."""
    q = (
        sa.select(Job, Hand.name, GraspSet.id)
        .join(Hand, Hand.id == Job.hand_id)
        .outerjoin(GraspSet, GraspSet.job_id == Job.id)
    )
    count_q = sa.select(sa.func.count()).select_from(Job)
    if status:
        q = q.where(Job.status.in_(status))
        count_q = count_q.where(Job.status.in_(status))
    if object_id is not None:
        q = q.where(Job.object_id == object_id)
        count_q = count_q.where(Job.object_id == object_id)
    rows = session.execute(q.order_by(Job.created_at.desc(), Job.id).limit(limit).offset(offset)).all()
    now = datetime.now(UTC)
    return JobsPublic(data=[job_public(j, h, g, now) for j, h, g in rows], count=session.scalar(count_q) or 0)


@router.get("/{job_id}", response_model=JobPublic, dependencies=[ReadAccess], responses=problem_responses(404))
def get_job(job_id: JobIdPath, session: SessionDep) -> JobPublic:
    """Status, per-stage counts, trials done/planned, trials/s, ETA, errors; ``grasp_set_id`` once succeeded."""
    return load_job_public(session, job_id)


@router.delete(
    "/{job_id}", response_model=JobPublic, dependencies=[SubmitAccess], responses=problem_responses(401, 403, 404, 409)
)
def cancel_job(job_id: JobIdPath, db: DatabaseDep, executor: ExecutorDep) -> JobPublic:
    """Cancel a queued or running job: status ``canceled`` at once; queued work is dropped and running chunks stop
    at their next candidate. A finished job is a 409 problem."""
    with db.session() as s:
        job = s.get(Job, job_id)
        if job is None:
            raise ProblemError(404, "not-found", f"no job {job_id}")
        if JobStatus(job.status).is_terminal:
            raise ProblemError(
                409,
                "job-finished",
                f"job {job_id} is already {JobStatus(job.status).value}",
                job_status=JobStatus(job.status).value,
            )
    try:
        enqueue.cancel(db, executor, job_id)
    except Exception:  # the DB flag is authoritative; chunks check it before each candidate
        log.exception("cancel of job %s: dropping queued work failed", job_id)
        with db.write() as s:
            queries.request_cancel(s, job_id)
    with db.session() as s:
        return load_job_public(s, job_id)

"""Read models of jobs, grasp sets and objects: what the API, the dashboard and the CLI all render.

The job + hand (+ object) + grasp-set join, the rate and ETA (:func:`db.queries.job_rate`) and the grasp-set members
(:func:`db.queries.grasp_set_members`) are written once, here and in ``db.queries``; the front ends format the
results (JSON schemas, HTML, rich tables). Functions take a ``Session`` and never commit. Missing rows raise
:class:`worker.errors.NotFound` (the API maps it to a 404 problem). Imports neither ``sim`` nor the web framework.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from datetime import datetime

import sqlalchemy as sa
from sqlalchemy.orm import Session

from db import queries
from db.models import Candidate, GraspSet, Hand, Job, JobStatus, Object
from service.api.grasp_views import grasp_public, p_success_ci95
from service.api.schemas import (
    CandidateFailure,
    GraspSetPublic,
    JobCounts,
    JobPublic,
    ObjectPublic,
    SelectedGrasp,
)
from service.explain import explain_job
from worker.errors import JobNotFound, NotFound
from worker.spec import EFFECTIVE_KEY

#: Candidate failures listed in one job's detail (``GET /v1/jobs/{id}``).
MAX_FAILURES = 20
#: Grasp-set members listed in one job's detail (the full set is at ``links.grasp_set``).
MAX_SELECTED = 10


@dataclass(frozen=True)
class JobRow:
    """A job with the names the views show beside it and its grasp set's id (None before it succeeded)."""

    job: Job
    hand_name: str | None
    object_name: str | None
    grasp_set_id: int | None


def _job_query(
    status: Sequence[JobStatus | str] | None = None, object_id: int | None = None, job_id: str | None = None
) -> sa.Select:
    q = (
        sa.select(Job, Hand.name, Object.name, GraspSet.id)
        .join(Hand, Hand.id == Job.hand_id, isouter=True)
        .join(Object, Object.id == Job.object_id, isouter=True)
        .outerjoin(GraspSet, GraspSet.job_id == Job.id)
    )
    if status:
        q = q.where(Job.status.in_(list(status)))
    if object_id is not None:
        q = q.where(Job.object_id == object_id)
    if job_id is not None:
        q = q.where(Job.id == job_id)
    return q


def job_rows(
    session: Session,
    *,
    status: Sequence[JobStatus | str] | None = None,
    object_id: int | None = None,
    job_id: str | None = None,
    limit: int | None = None,
    offset: int = 0,
) -> list[JobRow]:
    """Jobs, newest first (ties by id), filtered by status (any of), object and/or id."""
    q = _job_query(status, object_id, job_id).order_by(Job.created_at.desc(), Job.id).limit(limit).offset(offset)
    return [JobRow(j, h, o, g) for j, h, o, g in session.execute(q).all()]


def count_jobs(
    session: Session, *, status: Sequence[JobStatus | str] | None = None, object_id: int | None = None
) -> int:
    q = sa.select(sa.func.count()).select_from(Job)
    if status:
        q = q.where(Job.status.in_(list(status)))
    if object_id is not None:
        q = q.where(Job.object_id == object_id)
    return int(session.scalar(q) or 0)


def job_row(session: Session, job_id: str) -> JobRow:
    rows = job_rows(session, job_id=job_id)
    if not rows:
        raise JobNotFound(f"no job {job_id}")
    return rows[0]


def job_counts(job: Job) -> JobCounts:
    """The per-stage candidate counts of the API's ``counts`` (and of ``graspset generate --json``)."""
    return JobCounts(
        candidates_planned=job.candidates_planned,
        candidates_done=job.candidates_done,
        stopped_prefilter=job.stopped_prefilter or 0,
        stopped_nominal=job.stopped_nominal,
        stopped_stage2=job.stopped_stage2,
        ran_full=job.ran_full,
        candidates_failed=job.candidates_failed,
        trials_infeasible=job.trials_infeasible or 0,
    )


def job_public(row: JobRow, now: datetime | None = None) -> JobPublic:
    """The job's JSON; rates are from its timestamps: trials/s over the running time, ETA from the candidate rate."""
    job = row.job
    rate, eta = queries.job_rate(job, now)
    links = {"self": f"/v1/jobs/{job.id}", "object": f"/v1/objects/{job.object_id}"}
    if row.grasp_set_id is not None:
        links["grasp_set"] = f"/v1/grasp-sets/{row.grasp_set_id}"
    effective = job.settings.get(EFFECTIVE_KEY) or {}
    return JobPublic(
        id=job.id,
        status=JobStatus(job.status).value,
        object_id=job.object_id,
        hand=row.hand_name or "",
        settings=job.settings,
        seed=job.seed,
        counts=job_counts(job),
        trials_done=job.trials_done,
        trials_planned=job.trials_planned,
        progress=job.progress,
        trials_per_s=rate,
        eta_s=eta,
        error=job.error,
        grasp_set_id=row.grasp_set_id,
        executor=job.executor,
        created_at=job.created_at,
        friction=effective.get("friction"),
        sampler=effective.get("sampler"),
        started_at=job.started_at,
        finished_at=job.finished_at,
        links=links,
    )


def job_detail(session: Session, job_id: str) -> JobPublic:
    """One job's JSON with its first failures, its first grasp-set members and the explanation of a short set."""
    row = job_row(session, job_id)
    out = job_public(row)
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
    if row.grasp_set_id is not None:
        out.selected = [
            SelectedGrasp(
                rank=rank,
                candidate_index=c.index,
                dbu=c.dbu,
                dcu=c.dcu,
                p_success=c.p_success,
                p_success_ci95=p_success_ci95(c),
            )
            for rank, c in queries.grasp_set_members(session, row.grasp_set_id, limit=MAX_SELECTED)
        ]
    out.explanation = explain_job(session, row.job)
    cb = queries.get_callback(session, job_id)
    if cb is not None:
        out.callback = {
            "url": cb.url,
            "state": getattr(cb.state, "value", cb.state),
            "attempts": cb.attempts,
            "last_status": cb.last_status,
            "last_error": cb.last_error,
            "delivered_at": cb.delivered_at.isoformat() if cb.delivered_at else None,
        }
    return out


def grasp_set_public(session: Session, grasp_set_id: int) -> GraspSetPublic:
    """A grasp set with every member (rank 1 = best) and all its scores."""
    found = session.execute(
        sa.select(GraspSet, Hand.name).join(Hand, Hand.id == GraspSet.hand_id).where(GraspSet.id == grasp_set_id)
    ).first()
    if found is None:
        raise NotFound(f"no grasp set {grasp_set_id}")
    gs, hand_name = found
    return GraspSetPublic(
        id=gs.id,
        job_id=gs.job_id,
        object_id=gs.object_id,
        hand=hand_name,
        rule=gs.rule,
        n_members=gs.n_members,
        created_at=gs.created_at,
        grasps=[grasp_public(c, rank) for rank, c in queries.grasp_set_members(session, gs.id)],
        links={
            "self": f"/v1/grasp-sets/{gs.id}",
            "job": f"/v1/jobs/{gs.job_id}",
            "csv": f"/v1/grasp-sets/{gs.id}?format=csv",
        },
    )


def object_public(obj: Object) -> ObjectPublic:
    """An object's JSON: the canonical mesh's numbers (metres, kilograms) and its links."""
    base = f"/v1/objects/{obj.id}"
    return ObjectPublic(
        id=obj.id,
        name=obj.name,
        sha256=obj.sha256,
        source_sha256=obj.source_sha256,
        units_in=obj.units_in,
        n_vertices=obj.n_vertices,
        n_faces=obj.n_faces,
        volume_m3=obj.volume_m3,
        extents_m=obj.extents_m,
        mass_kg=obj.mass_kg,
        mu_hand=obj.mu_hand,
        mu_table=obj.mu_table,
        com_m=obj.com_m,
        inertia_kgm2=obj.inertia_kgm2,
        T_world_obj=obj.T_world_obj,
        is_convex=obj.is_convex,
        created_at=obj.created_at,
        links={"self": base, "mesh": f"{base}/mesh", "grasps": f"{base}/grasps"},
    )

"""Reads and idempotent writes on the grasp-set store, shared by the API, the workers and the dashboard.

Every write that a retried worker may repeat is keyed: ``INSERT … ON CONFLICT DO NOTHING`` on the natural
unique key, or a guarded ``UPDATE … WHERE status = 'pending'`` whose row count says whether this caller did the
work (and so may bump the job's counters in the same transaction).

Functions take a ``Session`` and never commit, except where the name says so; callers own the transaction
(``with database.write() as s: ...``).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from datetime import datetime
from typing import Any, cast

import sqlalchemy as sa
from sqlalchemy.dialects import postgresql, sqlite
from sqlalchemy.engine import CursorResult
from sqlalchemy.orm import Session, aliased, selectinload

from .keys import grasp_key, profile_of, settings_hash
from .models import (
    OBJECT_IDENTITY,
    OBJECT_IDENTITY_DEFAULTS,
    SCORE_COLUMNS,
    TERMINAL_STATUSES,
    CallbackState,
    Candidate,
    CandidateStatus,
    Chunk,
    ChunkStatus,
    GraspFile,
    GraspSet,
    GraspSetMember,
    Hand,
    HandPackage,
    Job,
    JobCallback,
    JobStatus,
    Object,
    Trial,
    utcnow,
)

#: ``stopped_early`` values (written by the workers; see sim.evaluation) that the job counters group: dropped after
#: perturbed trials (the seed's stage 2, or a sequential rule's reject) count as ``stopped_stage2``; accepted early by
#: a sequential rule count with the full runs as ``ran_full`` (kept).
DROPPED_AFTER_PERTURBED_TRIALS = frozenset({"stage2", "sprt_reject", "beta_reject"})
ACCEPTED_EARLY = frozenset({"sprt_accept", "beta_accept"})

#: Columns the planner query may order or filter by (the eight methods, their SEs, the success probability and its
#: Wilson 95 % bounds, trials run).
ORDERABLE = SCORE_COLUMNS + (
    "sau_se",
    "dau_se",
    "dbu_se",
    "dcu_se",
    "p_success",
    "p_success_lo",
    "p_success_hi",
    "trials_run",
)


def _insert(session: Session, table):
    """A dialect-specific INSERT that supports ``on_conflict_do_nothing`` (SQLite and PostgreSQL)."""
    name = session.get_bind().dialect.name
    if name == "postgresql":
        return postgresql.insert(table)
    if name == "sqlite":
        return sqlite.insert(table)
    raise NotImplementedError(f"unsupported database dialect {name!r}")


def _rowcount(result: Any) -> int:
    """Rows an ``UPDATE`` matched (``Session.execute`` is typed as returning a plain ``Result``)."""
    return cast(CursorResult[Any], result).rowcount


# ----------------------------------------------------------------------------------------------------- objects
def get_or_create_object(
    session: Session, *, sha256: str, mesh_bytes: bytes, mass_kg: float, mesh_format: str = "ply", **fields: Any
) -> tuple[Object, bool]:
    """The object with this identity — canonical-mesh ``sha256`` *and* ``mass_kg``, ``mu_hand``, ``mu_table``,
    ``units_in``, ``rest`` (:data:`db.models.OBJECT_IDENTITY`; missing ones take the column defaults) — inserting it
    if new. Returns ``(object, created)``. The same mesh with another mass, friction, units or resting rule is a new
    object; other fields (``name`` …) of an existing object are left as they are.

    ``fields`` are other :class:`db.models.Object` columns (``name``, ``units_in``, ``mu_hand``, ``com_m`` …).
    """
    values = {
        **OBJECT_IDENTITY_DEFAULTS,
        "sha256": sha256,
        "mesh_bytes": mesh_bytes,
        "mass_kg": float(mass_kg),
        "mesh_format": mesh_format,
        "created_at": utcnow(),
        **fields,
    }
    stmt = (
        _insert(session, Object)
        .values(**values)
        .on_conflict_do_nothing(index_elements=list(OBJECT_IDENTITY))
        .returning(Object.id)
    )
    created = session.execute(stmt).scalar() is not None
    where = [getattr(Object, k) == values[k] for k in OBJECT_IDENTITY]
    obj = session.scalars(sa.select(Object).where(*where)).one()
    return obj, created


def objects_with_mesh(session: Session, sha256: str) -> list[Object]:
    """Every object whose canonical mesh has this hash (one per set of physical properties), oldest first."""
    return list(session.scalars(sa.select(Object).where(Object.sha256 == sha256).order_by(Object.id)))


def get_object(session: Session, object_id: int) -> Object | None:
    return session.get(Object, object_id)


# ------------------------------------------------------------------------------------------------------- hands
def get_hand(session: Session, name: str) -> Hand | None:
    return session.scalars(sa.select(Hand).where(Hand.name == name)).one_or_none()


def list_hands(session: Session) -> list[Hand]:
    return list(session.scalars(sa.select(Hand).order_by(Hand.name)))


def find_hand(session: Session, name_or_id: str) -> Hand | None:
    """A hand by name, or an uploaded hand by its content hash (``sha256:<hex>``, or at least 12 leading hex digits)."""
    hand = get_hand(session, name_or_id)
    if hand is not None:
        return hand
    digest = name_or_id.removeprefix("sha256:").lower()
    if len(digest) < 12 or len(digest) > 64 or any(c not in "0123456789abcdef" for c in digest):
        return None
    rows = session.scalars(
        sa.select(Hand).join(HandPackage, HandPackage.hand_id == Hand.id).where(HandPackage.sha256.startswith(digest))
    ).all()
    return rows[0] if len(rows) == 1 else None


def hand_package(session: Session, hand_id: int) -> HandPackage | None:
    return session.scalars(sa.select(HandPackage).where(HandPackage.hand_id == hand_id)).one_or_none()


# -------------------------------------------------------------------------------------------------------- jobs
def create_job(
    session: Session,
    *,
    object_id: int,
    hand_id: int,
    settings: Mapping[str, Any],
    seed: int,
    idempotency_key: str | None = None,
    chunk_size: int = 10,
    n_candidates: int,
    n_samples: int,
    software_versions: Mapping[str, Any] | None = None,
    executor: str | None = None,
    job_id: str | None = None,
) -> tuple[Job, bool]:
    """Insert a queued job; with an ``idempotency_key`` already used, return that job instead.

    Returns ``(job, created)``. ``trials_planned`` = ``n_candidates × (1 + n_samples)`` (the worst case).
    """
    from .models import new_job_id

    values = {
        "id": job_id or new_job_id(),
        "idempotency_key": idempotency_key,
        "object_id": object_id,
        "hand_id": hand_id,
        "settings": dict(settings),
        "settings_hash": settings_hash(settings),
        "profile": profile_of(settings),
        "seed": int(seed),
        "chunk_size": int(chunk_size),
        "status": JobStatus.queued.value,
        "candidates_planned": int(n_candidates),
        "trials_planned": int(n_candidates) * (1 + int(n_samples)),
        "software_versions": dict(software_versions or {}),
        "executor": executor,
        "created_at": utcnow(),
        "updated_at": utcnow(),
        "n_chunks": 0,
        "candidates_done": 0,
        "stopped_prefilter": 0,
        "stopped_nominal": 0,
        "stopped_stage2": 0,
        "ran_full": 0,
        "candidates_failed": 0,
        "trials_done": 0,
        "trials_infeasible": 0,
        "progress": 0.0,
        "cancel_requested": False,
    }
    stmt = _insert(session, Job).values(**values)
    if idempotency_key is not None:
        stmt = stmt.on_conflict_do_nothing(index_elements=["idempotency_key"])
    created = session.execute(stmt.returning(Job.id)).scalar() is not None
    if created:
        job = session.get_one(Job, values["id"])
    else:
        job = session.scalars(sa.select(Job).where(Job.idempotency_key == idempotency_key)).one()
    return job, created


def get_job(session: Session, job_id: str) -> Job | None:
    return session.get(Job, job_id)


def list_jobs(
    session: Session,
    *,
    status: JobStatus | str | Sequence[JobStatus | str] | None = None,
    object_id: int | None = None,
    limit: int = 100,
    offset: int = 0,
) -> list[Job]:
    """Jobs, newest first, optionally filtered by status (one or several) and object."""
    stmt = sa.select(Job)
    if status is not None:
        statuses = [status] if isinstance(status, (str, JobStatus)) else list(status)
        stmt = stmt.where(Job.status.in_([JobStatus(s) for s in statuses]))
    if object_id is not None:
        stmt = stmt.where(Job.object_id == object_id)
    return list(session.scalars(stmt.order_by(Job.created_at.desc(), Job.id).limit(limit).offset(offset)))


def job_counts(job: Job) -> dict[str, int]:
    """The per-stage counts of a job as a JSON-ready dict (the API's ``counts``)."""
    return {
        "candidates_planned": job.candidates_planned,
        "candidates_done": job.candidates_done,
        "stopped_prefilter": job.stopped_prefilter or 0,
        "stopped_nominal": job.stopped_nominal,
        "stopped_stage2": job.stopped_stage2,
        "ran_full": job.ran_full,
        "failed": job.candidates_failed,
        "trials_done": job.trials_done,
        "trials_planned": job.trials_planned,
        "trials_infeasible": job.trials_infeasible or 0,
    }


def job_rate(job: Job, now: datetime | None = None) -> tuple[float | None, float | None]:
    """``(trials_per_s, eta_s)`` from the job's counters and timestamps (None when not computable).

    The ETA assumes the remaining candidates cost as much per candidate as the finished ones did.
    """
    if job.started_at is None or job.trials_done <= 0:
        return None, None
    end = job.finished_at or now or utcnow()
    elapsed = (end - job.started_at).total_seconds()
    if elapsed <= 0:
        return None, None
    rate = job.trials_done / elapsed
    if job.status in TERMINAL_STATUSES or job.candidates_done <= 0:
        return rate, (0.0 if job.status in TERMINAL_STATUSES else None)
    remaining = max(job.candidates_planned - job.candidates_done, 0)
    eta = remaining * (elapsed / job.candidates_done)
    return rate, eta


def request_cancel(session: Session, job_id: str) -> Job | None:
    """Mark a job canceled and flag it so running chunks stop at the next check (a job already succeeded, failed
    or canceled is left as it is). Returns the job (None if unknown). Queued queue entries are dropped by the
    executor (``Executor.cancel_job``).
    """
    session.execute(
        sa.update(Job)
        .where(Job.id == job_id, Job.status.in_([JobStatus.queued, JobStatus.running]))
        .values(status=JobStatus.canceled, cancel_requested=True, finished_at=utcnow(), updated_at=utcnow())
    )
    session.execute(
        sa.update(Chunk)
        .where(Chunk.job_id == job_id, Chunk.status == ChunkStatus.queued)
        .values(status=ChunkStatus.canceled)
    )
    job = session.get(Job, job_id)
    if job is not None:
        session.refresh(job)
    return job


def is_cancel_requested(session: Session, job_id: str) -> bool:
    return bool(session.scalar(sa.select(Job.cancel_requested).where(Job.id == job_id)))


def mark_job_running(session: Session, job_id: str) -> bool:
    """queued → running (sets ``started_at``); True if this call made the transition."""
    res = session.execute(
        sa.update(Job)
        .where(Job.id == job_id, Job.status == JobStatus.queued)
        .values(status=JobStatus.running, started_at=utcnow(), updated_at=utcnow())
    )
    return _rowcount(res) == 1


def mark_job_failed(session: Session, job_id: str, error: Mapping[str, Any]) -> bool:
    """Any non-terminal status → failed with a problem-style ``error``; True if this call did it."""
    res = session.execute(
        sa.update(Job)
        .where(Job.id == job_id, Job.status.in_([JobStatus.queued, JobStatus.running]))
        .values(status=JobStatus.failed, error=dict(error), finished_at=utcnow(), updated_at=utcnow())
    )
    return _rowcount(res) == 1


# ------------------------------------------------------------------------------------------------------ chunks
def create_chunks(session: Session, job_id: str, n_candidates: int, chunk_size: int) -> int:
    """Insert the chunk rows ``[0, n)`` of a job (idempotent); returns the number of chunks."""
    n_chunks = (n_candidates + chunk_size - 1) // chunk_size
    rows = [
        {
            "job_id": job_id,
            "index": i,
            "start": i * chunk_size,
            "stop": min((i + 1) * chunk_size, n_candidates),
            "status": ChunkStatus.queued.value,
            "attempts": 0,
        }
        for i in range(n_chunks)
    ]
    if rows:
        session.execute(_insert(session, Chunk).on_conflict_do_nothing(index_elements=["job_id", "index"]), rows)
    session.execute(sa.update(Job).where(Job.id == job_id).values(n_chunks=n_chunks))
    return n_chunks


def get_chunk(session: Session, job_id: str, index: int) -> Chunk | None:
    return session.scalars(sa.select(Chunk).where(Chunk.job_id == job_id, Chunk.index == index)).one_or_none()


def list_chunks(session: Session, job_id: str) -> list[Chunk]:
    return list(session.scalars(sa.select(Chunk).where(Chunk.job_id == job_id).order_by(Chunk.index)))


def claim_chunk(
    session: Session, job_id: str, index: int, worker: str | None, queue_job_id: str | None = None
) -> Chunk | None:
    """Mark a chunk running for this attempt (attempts += 1). None if it is already finished/canceled."""
    res = session.execute(
        sa.update(Chunk)
        .where(
            Chunk.job_id == job_id,
            Chunk.index == index,
            Chunk.status.in_([ChunkStatus.queued, ChunkStatus.running, ChunkStatus.failed]),
        )
        .values(
            status=ChunkStatus.running,
            attempts=Chunk.attempts + 1,
            worker=worker,
            started_at=utcnow(),
            heartbeat_at=utcnow(),
            queue_job_id=queue_job_id,
            error=None,
        )
    )
    if _rowcount(res) != 1:
        return None
    return get_chunk(session, job_id, index)


def finish_chunk(
    session: Session, job_id: str, index: int, status: ChunkStatus, error: Mapping[str, Any] | None = None
) -> None:
    session.execute(
        sa.update(Chunk)
        .where(Chunk.job_id == job_id, Chunk.index == index, Chunk.status != ChunkStatus.succeeded)
        .values(status=status, finished_at=utcnow(), error=dict(error) if error else None)
    )


def touch_chunk(session: Session, job_id: str, index: int) -> None:
    session.execute(sa.update(Chunk).where(Chunk.job_id == job_id, Chunk.index == index).values(heartbeat_at=utcnow()))


def lock_chunk(session: Session, job_id: str, index: int) -> Chunk | None:
    """The chunk row, locked for this transaction (``SELECT … FOR UPDATE`` on PostgreSQL; SQLite's write
    transactions are serial anyway): its ``stop`` is current, a concurrent :func:`split_chunk` waits or went first."""
    stmt = sa.select(Chunk).where(Chunk.job_id == job_id, Chunk.index == index).with_for_update()
    return session.scalars(stmt.execution_options(populate_existing=True)).one_or_none()


def split_chunk(session: Session, job_id: str, index: int, at: int) -> Chunk | None:
    """Move the candidates ``[at, stop)`` of chunk ``index`` into a new queued chunk (index = the job's
    ``n_chunks``, which grows by one); the old chunk ends at ``at``. None (nothing changed) unless
    ``start < at < stop``. The caller holds the job and chunk rows (:func:`lock_chunk`)."""
    chunk = lock_chunk(session, job_id, index)
    if chunk is None or not (chunk.start < at < chunk.stop):
        return None
    job = session.get_one(Job, job_id)
    new_index, stop = int(job.n_chunks), int(chunk.stop)
    session.add(Chunk(job_id=job_id, index=new_index, start=at, stop=stop, status=ChunkStatus.queued, attempts=0))
    chunk.stop = at
    session.execute(
        sa.update(Candidate)
        .where(Candidate.job_id == job_id, Candidate.index >= at, Candidate.index < stop)
        .values(chunk_index=new_index)
    )
    job.n_chunks = new_index + 1
    session.flush()
    return get_chunk(session, job_id, new_index)


def chunk_status_counts(session: Session, job_id: str) -> dict[str, int]:
    rows = session.execute(
        sa.select(Chunk.status, sa.func.count()).where(Chunk.job_id == job_id).group_by(Chunk.status)
    ).all()
    return {ChunkStatus(s).value: int(n) for s, n in rows}


# -------------------------------------------------------------------------------------------------- candidates
def insert_candidates(session: Session, job_id: str, rows: Iterable[Mapping[str, Any]]) -> int:
    """Insert planned candidates (idempotent on ``(job_id, index)``); returns how many rows were new.

    Each row: ``index, chunk_index, object_id, hand_id, px…qz, pose (4×4 list), joints (dict)``; ``grasp_key``
    (:func:`db.keys.grasp_key`) is filled in from pose and joints.
    """
    rows = [
        {
            "grasp_key": grasp_key(r["pose"], r.get("joints")),
            **r,
            "job_id": job_id,
            "status": CandidateStatus.pending.value,
            "trials_run": 0,
            "n_diverged": 0,
            "n_infeasible": 0,
        }
        for r in rows
    ]
    if not rows:
        return 0
    before = count_candidates(session, job_id)
    session.execute(_insert(session, Candidate).on_conflict_do_nothing(index_elements=["job_id", "index"]), rows)
    return count_candidates(session, job_id) - before


def count_candidates(session: Session, job_id: str, status: CandidateStatus | None = None) -> int:
    stmt = sa.select(sa.func.count()).select_from(Candidate).where(Candidate.job_id == job_id)
    if status is not None:
        stmt = stmt.where(Candidate.status == status)
    return int(session.scalar(stmt) or 0)


def chunk_candidates(session: Session, job_id: str, start: int, stop: int) -> list[Candidate]:
    stmt = (
        sa.select(Candidate)
        .where(Candidate.job_id == job_id, Candidate.index >= start, Candidate.index < stop)
        .order_by(Candidate.index)
    )
    return list(session.scalars(stmt))


def write_candidate_result(
    session: Session,
    candidate_id: int,
    job_id: str,
    *,
    status: CandidateStatus,
    scores: Mapping[str, float | None],
    trials_run: int,
    stopped_early: str | None,
    n_diverged: int = 0,
    n_infeasible: int = 0,
    failure_reason: str | None = None,
    result: Mapping[str, Any] | None = None,
    wall_time_s: float | None = None,
    worker: str | None = None,
    trials: Sequence[Mapping[str, Any]] = (),
    prefilter: Mapping[str, Any] | None = None,
    record: Mapping[str, Any] | None = None,
) -> bool:
    """Record a candidate's evaluation once. Returns False (and changes nothing) if it was already recorded.

    ``prefilter`` (the static pre-filter's verdict, JSON) is added to the candidate's ``provenance``; ``record`` is
    the executable grasp record (JSON: poses, approach, joints, the nominal trial's final state), stored as it is.

    ``scores`` maps method columns (``sa`` … ``dcu``, ``*_se``, ``p_success``, ``p_success_lo``/``_hi``) to values;
    ``trials`` are optional per-trial rows (``trial_index, perturbation, b, c, c_max, a, diverged, infeasible`` and
    optionally ``record``).
    The job's counters are bumped in the same transaction, so they stay exact under retries.
    """
    bad = set(scores) - set(ORDERABLE)
    if bad:
        raise ValueError(f"unknown score columns {sorted(bad)}")
    res = session.execute(
        sa.update(Candidate)
        .where(Candidate.id == candidate_id, Candidate.status == CandidateStatus.pending)
        .values(
            status=status,
            trials_run=int(trials_run),
            stopped_early=stopped_early,
            n_diverged=int(n_diverged),
            n_infeasible=int(n_infeasible),
            failure_reason=failure_reason,
            result=dict(result) if result is not None else None,
            record=dict(record) if record is not None else None,
            wall_time_s=wall_time_s,
            worker=worker,
            evaluated_at=utcnow(),
            **{k: (None if v is None else float(v)) for k, v in scores.items()},
        )
    )
    if _rowcount(res) != 1:
        return False
    if prefilter is not None:
        cand = session.get_one(Candidate, candidate_id)
        cand.provenance = {**(cand.provenance or {}), "prefilter": dict(prefilter)}
    if trials:
        trial_rows = [{"candidate_id": candidate_id, "infeasible": False, **t} for t in trials]
        session.execute(
            _insert(session, Trial).on_conflict_do_nothing(index_elements=["candidate_id", "trial_index"]), trial_rows
        )
    if status == CandidateStatus.done:
        mark_latest_score(session, candidate_id)
    failed = status == CandidateStatus.failed or stopped_early == "infeasible"
    dropped_perturbed = stopped_early in DROPPED_AFTER_PERTURBED_TRIALS
    kept = stopped_early is None or stopped_early in ACCEPTED_EARLY
    session.execute(
        sa.update(Job)
        .where(Job.id == job_id)
        .values(
            candidates_done=Job.candidates_done + 1,
            trials_done=Job.trials_done + int(trials_run),
            trials_infeasible=Job.trials_infeasible + int(n_infeasible),
            stopped_prefilter=Job.stopped_prefilter + int(stopped_early == "prefilter" and not failed),
            stopped_nominal=Job.stopped_nominal + int(stopped_early == "nominal" and not failed),
            stopped_stage2=Job.stopped_stage2 + int(dropped_perturbed and not failed),
            ran_full=Job.ran_full + int(kept and not failed),
            candidates_failed=Job.candidates_failed + int(failed),
            progress=sa.case(
                (Job.candidates_planned > 0, sa.cast(Job.candidates_done + 1, sa.Float) / Job.candidates_planned),
                else_=1.0,
            ),
            updated_at=utcnow(),
        )
    )
    return True


def mark_latest_score(session: Session, candidate_id: int) -> None:
    """Make ``is_latest`` true on the newest evaluated row of this candidate's grasp (object, hand, ``grasp_key``)
    and false on the others. On PostgreSQL a transaction-scoped advisory lock on the key serialises two jobs that
    finish the same grasp at once (SQLite has one writer anyway), so a grasp never has two newest rows."""
    c = session.get_one(Candidate, candidate_id)
    if c.grasp_key is None:
        return
    if session.get_bind().dialect.name == "postgresql":
        session.execute(sa.text("SELECT pg_advisory_xact_lock(:k)"), {"k": int(c.grasp_key[:15], 16)})
    same = (Candidate.object_id == c.object_id, Candidate.hand_id == c.hand_id, Candidate.grasp_key == c.grasp_key)
    head = session.scalar(
        sa.select(Candidate.id)
        .where(*same, Candidate.status == CandidateStatus.done)
        .order_by(Candidate.evaluated_at.desc(), Candidate.id.desc())
        .limit(1)
    )
    session.execute(
        sa.update(Candidate)
        .where(*same, Candidate.is_latest == sa.true(), Candidate.id != head)
        .values(is_latest=False)
        .execution_options(synchronize_session=False)
    )
    session.execute(
        sa.update(Candidate)
        .where(Candidate.id == head)
        .values(is_latest=True)
        .execution_options(synchronize_session=False)
    )


def get_candidate(session: Session, candidate_id: int) -> Candidate | None:
    return session.get(Candidate, candidate_id)


def list_candidates(session: Session, job_id: str) -> list[Candidate]:
    return list(session.scalars(sa.select(Candidate).where(Candidate.job_id == job_id).order_by(Candidate.index)))


def count_trials(session: Session, job_id: str) -> int:
    stmt = (
        sa.select(sa.func.count())
        .select_from(Trial)
        .join(Candidate, Trial.candidate_id == Candidate.id)
        .where(Candidate.job_id == job_id)
    )
    return int(session.scalar(stmt) or 0)


def candidate_public(c: Candidate) -> dict[str, Any]:
    """A candidate as a JSON-ready dict (pose as position + quaternion w,x,y,z and 4×4, all scores)."""
    return {
        "id": c.id,
        "job_id": c.job_id,
        "index": c.index,
        "status": CandidateStatus(c.status).value,
        "position_m": [c.px, c.py, c.pz],
        "quaternion_wxyz": [c.qw, c.qx, c.qy, c.qz],
        "pose": c.pose,
        "joints": c.joints,
        "scores": {k: getattr(c, k) for k in SCORE_COLUMNS},
        "standard_errors": {k: getattr(c, f"{k}_se") for k in ("sau", "dau", "dbu", "dcu")},
        "p_success": c.p_success,
        "p_success_ci95": [c.p_success_lo, c.p_success_hi] if c.p_success_lo is not None else None,
        "trials_run": c.trials_run,
        "stopped_early": c.stopped_early,
        "n_diverged": c.n_diverged,
        "n_infeasible": c.n_infeasible,
        "failure_reason": c.failure_reason,
    }


# -------------------------------------------------------------------------------------------------- grasp sets
def write_grasp_set(session: Session, job_id: str, rule: Mapping[str, Any], candidate_ids: Sequence[int]) -> GraspSet:
    """The job's grasp set with members ranked 1…n in the given order; the first writer wins (idempotent)."""
    job = session.get(Job, job_id)
    if job is None:
        raise LookupError(f"no job {job_id}")
    session.execute(
        _insert(session, GraspSet)
        .values(
            job_id=job_id,
            object_id=job.object_id,
            hand_id=job.hand_id,
            rule=dict(rule),
            n_members=len(candidate_ids),
            created_at=utcnow(),
        )
        .on_conflict_do_nothing(index_elements=["job_id"])
    )
    gs = session.scalars(sa.select(GraspSet).where(GraspSet.job_id == job_id)).one()
    if candidate_ids:
        rows = [
            {"grasp_set_id": gs.id, "rank": r, "candidate_id": int(cid)} for r, cid in enumerate(candidate_ids, start=1)
        ]
        session.execute(
            _insert(session, GraspSetMember).on_conflict_do_nothing(index_elements=["grasp_set_id", "rank"]), rows
        )
    return gs


def get_grasp_set(session: Session, grasp_set_id: int) -> GraspSet | None:
    """A grasp set with its ranked members and their candidates loaded."""
    stmt = (
        sa.select(GraspSet)
        .where(GraspSet.id == grasp_set_id)
        .options(selectinload(GraspSet.members).selectinload(GraspSetMember.candidate))
    )
    return session.scalars(stmt).one_or_none()


def grasp_set_members(session: Session, grasp_set_id: int, limit: int | None = None) -> list[tuple[int, Candidate]]:
    """``(rank, candidate)`` of a grasp set's members, best first (rank 1); the first ``limit`` if given."""
    stmt = (
        sa.select(GraspSetMember.rank, Candidate)
        .join(Candidate, Candidate.id == GraspSetMember.candidate_id)
        .where(GraspSetMember.grasp_set_id == grasp_set_id)
        .order_by(GraspSetMember.rank)
        .limit(limit)
    )
    return [(rank, c) for rank, c in session.execute(stmt).all()]


def grasp_set_id_for_job(session: Session, job_id: str) -> int | None:
    return session.scalar(sa.select(GraspSet.id).where(GraspSet.job_id == job_id))


def mark_job_succeeded(session: Session, job_id: str) -> bool:
    """running/queued → succeeded; True if this call made the transition."""
    res = session.execute(
        sa.update(Job)
        .where(Job.id == job_id, Job.status.in_([JobStatus.queued, JobStatus.running]))
        .values(status=JobStatus.succeeded, finished_at=utcnow(), updated_at=utcnow(), progress=1.0)
    )
    return _rowcount(res) == 1


# ----------------------------------------------------------------------------------------------- planner query
@dataclass(frozen=True)
class PlannerPage:
    """One page of the planner query: ``rows`` (best first), the ``total`` matching over all pages (-1 when not
    counted), and the provenance of the jobs the rows come from (by job id: rows with ``id``, ``seed``,
    ``settings_hash``, ``profile``, ``software_versions``). With a count limit, ``total_is_lower_bound`` is true when
    more rows match than the limit: ``total`` is then the limit ("at least this many")."""

    rows: list[Candidate]
    total: int
    jobs: dict[str, Any]
    total_is_lower_bound: bool = False


def planner_query(
    session: Session,
    object_id: int,
    hand_id: int,
    *,
    order_by: str = "dcu",
    min_scores: Mapping[str, float] | None = None,
    job_id: str | None = None,
    profile: str | None = None,
    settings_hash: str | None = None,
    distinct: bool = True,
    limit: int = 30,
    offset: int = 0,
    after: tuple[float, int] | None = None,
    with_total: bool = True,
    count_limit: int | None = None,
) -> PlannerPage:
    """The best evaluated grasps of an object for a hand, ``order_by`` descending (ties: newer row first).

    * ``min_scores``: keep rows with ``column >= value`` for each entry (e.g. ``{"dbu": 0.9, "p_success_lo": 0.8}``).
    * Which scores count: ``job_id`` takes that job's rows only (every row of it); otherwise, with ``distinct``
      (the default), one row per distinct grasp (``grasp_key``): its newest score — over all jobs, or over the jobs
      of ``profile`` / ``settings_hash`` when given. The thresholds apply to that newest score.
    * Pages: ``limit`` rows after ``offset`` rows, or after the keyset ``after = (order value, candidate id)`` of
      the last row of the previous page (a cursor: stable while rows are added). ``total`` counts every match, or
      with ``count_limit`` at most that many (then ``total_is_lower_bound`` says whether more match): the count
      stops reading after ``count_limit + 1`` matches, so its cost is bounded whatever the filters.

    Without a job filter the newest scores come from the ``is_latest`` flags and the partial indexes
    ``ix_candidates_latest_<col>`` (dcu, dbu, p_success, p_success_lo; each also holds the other three, migration
    0007), so a top-N reads N index entries and the total of any filter on those four columns is counted from one
    index without reading the table; with ``profile`` / ``settings_hash`` each row is checked for a newer one in
    scope (``ix_candidates_grasp_key``).
    Rows whose ordering score is NULL are left out.
    """
    if order_by not in ORDERABLE:
        raise ValueError(f"order_by must be one of {ORDERABLE}")
    col = getattr(Candidate, order_by)
    conds: list[Any] = [Candidate.object_id == object_id, Candidate.hand_id == hand_id, col.is_not(None)]
    scoped = job_id is None and (profile is not None or settings_hash is not None)
    latest_only = job_id is None and not scoped and distinct
    if not latest_only:  # is_latest is only ever set on a done row (mark_latest_score): no status check needed there
        conds.append(Candidate.status == CandidateStatus.done)
    for name, value in (min_scores or {}).items():
        if name not in ORDERABLE:
            raise ValueError(f"filter column must be one of {ORDERABLE}")
        conds.append(getattr(Candidate, name) >= float(value))
    if job_id is not None:
        conds.append(Candidate.job_id == job_id)
    elif scoped:
        conds += _job_scope(Job, profile, settings_hash)
        if distinct:
            newer, newer_job = aliased(Candidate), aliased(Job)
            conds.append(
                ~sa.exists()
                .where(
                    newer.object_id == Candidate.object_id,
                    newer.hand_id == Candidate.hand_id,
                    newer.grasp_key == Candidate.grasp_key,
                    newer.status == CandidateStatus.done,
                    newer.evaluated_at >= Candidate.evaluated_at,  # a range on ix_candidates_grasp_key
                    sa.or_(newer.evaluated_at > Candidate.evaluated_at, newer.id > Candidate.id),
                    newer_job.id == newer.job_id,
                    *_job_scope(newer_job, profile, settings_hash),
                )
                .correlate(Candidate)
            )
    elif latest_only:
        conds.append(Candidate.is_latest == sa.true())

    def base(stmt):
        stmt = stmt.where(*conds)
        return stmt.join(Job, Job.id == Candidate.job_id) if scoped else stmt

    page = base(sa.select(Candidate))
    if after is not None:
        page = page.where(
            sa.tuple_(col, Candidate.id) < sa.tuple_(sa.literal(float(after[0])), sa.literal(int(after[1])))
        )
    page = page.order_by(col.desc(), Candidate.id.desc()).limit(int(limit)).offset(int(offset))
    rows = list(session.scalars(page))
    total, lower_bound = -1, False
    if with_total and count_limit is None:
        total = int(session.scalar(base(sa.select(sa.func.count()).select_from(Candidate))) or 0)
    elif with_total:
        limit_n = max(0, int(count_limit or 0))
        matches = base(sa.select(Candidate.id)).limit(limit_n + 1).subquery()
        total = int(session.scalar(sa.select(sa.func.count()).select_from(matches)) or 0)
        lower_bound = total > limit_n
        total = min(total, limit_n)
    ids = {c.job_id for c in rows}
    cols = (Job.id, Job.seed, Job.settings_hash, Job.profile, Job.software_versions)
    jobs = {j.id: j for j in session.execute(sa.select(*cols).where(Job.id.in_(ids)))} if ids else {}
    return PlannerPage(rows=rows, total=total, jobs=jobs, total_is_lower_bound=lower_bound)


def _job_scope(job: Any, profile: str | None, settings_hash_: str | None) -> list[Any]:
    out = []
    if profile is not None:
        out.append(job.profile == profile)
    if settings_hash_ is not None:
        out.append(job.settings_hash == settings_hash_)
    return out


def top_grasps(
    session: Session,
    object_id: int,
    hand: int | str,
    *,
    order_by: str = "dcu",
    min_scores: Mapping[str, float] | None = None,
    limit: int = 30,
    job_id: str | None = None,
) -> list[Candidate]:
    """The rows of the first page of :func:`planner_query`; ``hand`` is a hand id or name ([] for an unknown
    hand)."""
    hand_id = hand if isinstance(hand, int) else session.scalar(sa.select(Hand.id).where(Hand.name == hand))
    if hand_id is None:
        return []
    return planner_query(
        session,
        object_id,
        hand_id,
        order_by=order_by,
        min_scores=min_scores,
        limit=limit,
        job_id=job_id,
        with_total=False,
    ).rows


# ------------------------------------------------------------------------------------------------- grasp files
def get_or_create_grasp_file(session: Session, *, sha256: str, **fields: Any) -> tuple[GraspFile, bool]:
    """The grasp file with these uploaded bytes' ``sha256``, inserting it if new. Returns ``(row, created)``."""
    stmt = (
        _insert(session, GraspFile)
        .values(sha256=sha256, created_at=utcnow(), **fields)
        .on_conflict_do_nothing(index_elements=["sha256"])
        .returning(GraspFile.id)
    )
    created = session.execute(stmt).scalar() is not None
    return session.scalars(sa.select(GraspFile).where(GraspFile.sha256 == sha256)).one(), created


def get_grasp_file(session: Session, grasp_file_id: int) -> GraspFile | None:
    return session.get(GraspFile, grasp_file_id)


# --------------------------------------------------------------------------------------------------- callbacks
def create_callback(session: Session, job_id: str, url: str) -> None:
    """Register the job's completion callback (idempotent)."""
    session.execute(
        _insert(session, JobCallback)
        .values(
            job_id=job_id,
            url=url,
            state=CallbackState.pending.value,
            attempts=0,
            next_attempt_at=utcnow(),
            created_at=utcnow(),
        )
        .on_conflict_do_nothing(index_elements=["job_id"])
    )


def get_callback(session: Session, job_id: str) -> JobCallback | None:
    return session.get(JobCallback, job_id)


def due_callbacks(session: Session, now: datetime, limit: int = 20) -> list[JobCallback]:
    """Pending callbacks of terminal jobs whose next attempt is due, oldest first."""
    stmt = (
        sa.select(JobCallback)
        .join(Job, Job.id == JobCallback.job_id)
        .where(
            JobCallback.state == CallbackState.pending,
            JobCallback.next_attempt_at <= now,
            Job.status.in_(TERMINAL_STATUSES),
        )
        .order_by(JobCallback.next_attempt_at)
        .limit(limit)
    )
    return list(session.scalars(stmt))


def claim_callback(session: Session, job_id: str, attempts: int, lease_until: datetime) -> bool:
    """Take attempt ``attempts + 1`` of a pending callback (a guarded UPDATE: one dispatcher wins), pushing its next
    attempt to ``lease_until`` in case this one dies. True if this caller has it."""
    res = session.execute(
        sa.update(JobCallback)
        .where(
            JobCallback.job_id == job_id,
            JobCallback.state == CallbackState.pending,
            JobCallback.attempts == attempts,
        )
        .values(attempts=attempts + 1, next_attempt_at=lease_until)
    )
    return _rowcount(res) == 1


def record_callback_attempt(
    session: Session,
    job_id: str,
    *,
    state: CallbackState,
    status: int | None,
    error: str | None,
    next_attempt_at: datetime | None = None,
) -> None:
    values: dict[str, Any] = {"state": state, "last_status": status, "last_error": error}
    if next_attempt_at is not None:
        values["next_attempt_at"] = next_attempt_at
    if state == CallbackState.delivered:
        values["delivered_at"] = utcnow()
    session.execute(sa.update(JobCallback).where(JobCallback.job_id == job_id).values(**values))

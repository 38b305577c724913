"""The job functions every executor runs: ``plan_job`` → ``run_chunk`` × n → ``finalize_job``.

Arguments are JSON-serialisable (RQ's JSON serializer) and each step is idempotent, so a retried or duplicated
execution (RQ is at-least-once) never duplicates or loses rows:

* ``plan_job`` samples candidates deterministically from the job seed (``np.random.default_rng(seed)``) and writes
  them together with the chunk rows in one transaction (``ON CONFLICT DO NOTHING``).
* ``run_chunk`` evaluates each still-pending candidate of its slice with ``sim.methods.evaluate_candidate`` and
  candidate i's generator ``sim.evaluation.candidate_rng(seed, i)``, writing its scores, trials and the job's
  counters in one transaction per candidate (a guarded UPDATE: only the first writer counts). It checks the cancel
  flag between trials and re-reads its slice's end after each candidate (a tail split, :mod:`worker.chunking`,
  may have given the rest to an idle worker). The last chunk to finish finalizes the job.
* ``finalize_job`` applies the job's selection rule (``sim.selection``) and writes the grasp set (``job_id``
  UNIQUE) and the ``succeeded`` status in one transaction. The pictures follow as their own queued step
  (``worker.visual_jobs.render_job``, enqueued by the executor when a step reports ``finalized``).
"""

from __future__ import annotations

import logging
import os
import socket
import time
import traceback
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import sqlalchemy as sa
from sqlalchemy.orm import Session

from db import queries
from db.models import Candidate, CandidateStatus, ChunkStatus, Hand, Job, JobStatus, Object
from db.session import Database
from sim.geometry import pose_to_pos_quat

from .chunking import planned_chunk_size
from .errors import JobLimitError, job_problem
from .hands import job_hand
from .records import executable_records
from .retry import is_transient
from .retry import write_retrying as _write_retrying
from .runtime import get_database
from .settings import Settings, get_settings
from .sim_inputs import load_object_model
from .spec import EFFECTIVE_KEY, JobSettings
from .versions import software_versions

if TYPE_CHECKING:
    from sim.hands.spec import HandSpec
    from sim.objects import ObjectModel

__all__ = ["candidate_record", "fail_job", "finalize_job", "load_object_model", "plan_job", "preload", "run_chunk"]

log = logging.getLogger(__name__)


def preload() -> None:
    """Import everything a job step needs (sim, dartpy) so forked work-horses / pool processes start warm
    (~0.5 s per chunk otherwise)."""
    import sim.evaluation
    import sim.hands
    import sim.methods
    import sim.objects
    import sim.sampler
    import sim.selection
    import sim.trial_settings
    import sim.visual  # noqa: F401 - the render step's pictures


def _db(database_url: str | None) -> tuple[Database, Settings]:
    settings = get_settings()
    return get_database(database_url or settings.database_url), settings


def _worker_name(worker: str | None) -> str:
    return worker or f"{socket.gethostname()}:{os.getpid()}"


def _timeout_exceptions() -> tuple[type[BaseException], ...]:
    """Exceptions that end the whole chunk, never one candidate: RQ's death penalty (``JobTimeoutException`` derives
    from ``Exception``, so a per-candidate ``except Exception`` would swallow it and run on without a deadline)."""
    try:
        from rq.timeouts import BaseTimeoutException
    except ImportError:  # embedded mode without rq installed
        return ()
    return (BaseTimeoutException,)


# --------------------------------------------------------------------------------------------------------- plan
def plan_job(job_id: str, database_url: str | None = None, workers: int | None = None) -> dict[str, Any]:
    """Sample and store the job's candidates and chunks (once; at least one chunk per worker when ``workers`` is
    given, :func:`worker.chunking.planned_chunk_size`). Returns ``{"chunks": [indices still to run]}``."""
    db, settings = _db(database_url)
    with db.write() as s:
        job = queries.get_job(s, job_id)
        if job is None or job.cancel_requested or JobStatus(job.status).is_terminal:
            return {"chunks": []}
        queries.mark_job_running(s, job_id)
        planned = job.n_chunks > 0
    if not planned:
        problem = _settings_problem(job.settings, settings)
        if problem is not None:  # bad science settings fail the job at once (no retry can fix them)
            with db.write() as s:
                queries.mark_job_failed(s, job_id, job_problem("invalid job settings", 422, problem))
            return {"chunks": []}
        _sample_and_store(db, settings, job_id, workers)
    with db.session() as s:
        chunks = [
            c.index
            for c in queries.list_chunks(s, job_id)
            if ChunkStatus(c.status) not in (ChunkStatus.succeeded, ChunkStatus.canceled)
        ]
        job = queries.get_job(s, job_id)
        n_chunks = job.n_chunks if job is not None else 0
    if n_chunks == 0:  # nothing sampled: finalize at once (an empty grasp set)
        finalize_job(job_id, database_url)
    return {"chunks": chunks}


def _settings_problem(stored: dict[str, Any], settings: Settings) -> str | None:
    """Why a stored job body cannot run (None if it can): the checks of submit time (:meth:`JobSettings.check`),
    again, for rows that got in another way (an older API, direct SQL)."""
    import pydantic

    try:
        JobSettings.from_stored(stored).check(settings)
    except JobLimitError as exc:
        return str(exc)
    except pydantic.ValidationError as exc:
        return f"ValidationError: {exc}"
    return None


def _sample_and_store(db: Database, settings: Settings, job_id: str, workers: int | None) -> None:
    from sim.sampler import sample_candidate_pool

    with db.session() as s:
        job = s.get_one(Job, job_id)
        obj_row = s.get_one(Object, job.object_id)
        hand_row = s.get_one(Hand, job.hand_id)
        spec = JobSettings.from_stored(job.settings)
        seed, chunk_size, n = job.seed, job.chunk_size, job.candidates_planned
        object_id, hand_id = obj_row.id, hand_row.id
        hand_name = hand_row.name
        obj = load_object_model(obj_row, settings)
    hand = job_hand(db, hand_name, settings.cache_dir)
    summary: dict[str, Any] = {}
    if spec.grasp_file is not None:  # a refinement job: the file's grasps in file order
        items = _grasp_file_items(db, spec, summary)
    else:
        rng = np.random.default_rng(int(seed))
        pool = sample_candidate_pool(obj, hand, n, rng, spec.sampler_settings(), summary=summary)
        items = [(c.grasp, c.provenance()) for c in pool]
    chunk_size = planned_chunk_size(len(items), chunk_size, workers)
    rows = []
    for i, (g, provenance) in enumerate(items):
        p, q = pose_to_pos_quat(g.pose)
        rows.append(
            {
                "index": i,
                "chunk_index": i // chunk_size,
                "object_id": object_id,
                "hand_id": hand_id,
                "px": float(p[0]),
                "py": float(p[1]),
                "pz": float(p[2]),
                "qw": float(q[0]),
                "qx": float(q[1]),
                "qy": float(q[2]),
                "qz": float(q[3]),
                "pose": g.pose.tolist(),
                "joints": dict(g.joints),
                "provenance": provenance,
            }
        )
    n_samples = spec.uncertainty.n_samples
    with db.write() as s:
        queries.insert_candidates(s, job_id, rows)
        queries.create_chunks(s, job_id, len(rows), chunk_size)
        job = s.get_one(Job, job_id)
        job.chunk_size = chunk_size
        job.candidates_planned = len(rows)
        job.trials_planned = len(rows) * (1 + n_samples)
        job.software_versions = {**(job.software_versions or {}), "worker": software_versions()}
        # The physics the trials will use, beside the submitted body (GET /v1/jobs/{id} shows it as "friction").
        # and how the candidates were sampled (sampler, near-duplicates merged, distinct approach directions).
        job.settings = {
            **job.settings,
            EFFECTIVE_KEY: {
                "friction": spec.trial_settings().effective_friction(obj.mu_hand, obj.mu_table),
                "sampler": summary,
            },
        }
        hand_row = s.get_one(Hand, hand_id)
        if not hand_row.joint_names:
            hand_row.joint_names = list(hand.preshape_dofs)


def _grasp_file_items(db: Database, spec: JobSettings, summary: dict[str, Any]) -> list[tuple[Any, dict[str, Any]]]:
    """``(Grasp, provenance)`` of a refinement job's grasp file, in file order (the first ``limit``); per-grasp
    ``targets`` travel in the provenance."""
    from sim.grasp import Grasp

    ref = spec.grasp_file
    assert ref is not None
    with db.session() as s:
        row = queries.get_grasp_file(s, ref.id)
        if row is None:
            raise LookupError(f"grasp file {ref.id} is gone")
        entries, name, fmt = row.grasps[: ref.limit], row.name, row.format
    summary.update(
        {"method": "grasp_file", "grasp_file_id": ref.id, "requested": len(entries), "returned": len(entries)}
    )
    items = []
    for i, e in enumerate(entries):
        g = Grasp.from_json(e)
        prov: dict[str, Any] = {
            "sampler": "grasp_file",
            "grasp_file_id": ref.id,
            "file": name,
            "format": fmt,
            "file_index": i,
        }
        if g.targets:
            prov["targets"] = dict(g.targets)
        items.append((g, prov))
    return items


# -------------------------------------------------------------------------------------------------------- chunk
class _CancelWatch:
    """``should_stop`` for the evaluation: polls the job's cancel flag at most every ``interval_s`` seconds."""

    def __init__(self, db: Database, job_id: str, interval_s: float) -> None:
        self.db, self.job_id, self.interval_s = db, job_id, interval_s
        self._last = 0.0
        self.canceled = False

    def __call__(self) -> bool:
        now = time.monotonic()
        if not self.canceled and now - self._last >= self.interval_s:
            self._last = now
            try:
                with self.db.session() as s:
                    self.canceled = queries.is_cancel_requested(s, self.job_id)
            except Exception as exc:  # the database is away: keep simulating, the writes retry on their own
                if not is_transient(exc):
                    raise
                log.warning("cancel check of job %s skipped: %s", self.job_id, type(exc).__name__)
        return self.canceled


@dataclass(frozen=True)
class _ChunkWork:
    """What a claimed chunk evaluates: its candidates still pending and the job's inputs (read in one transaction)."""

    start: int
    stop: int
    # (candidate id, index, pose T_obj_hand (4×4, m), joints, targets (a grasp file's; else empty))
    pending: list[tuple[int, int, Any, dict[str, Any], dict[str, Any]]]
    object_row: Object
    hand_name: str
    spec: JobSettings
    seed: int


def run_chunk(
    job_id: str, chunk_index: int, database_url: str | None = None, worker: str | None = None
) -> dict[str, Any]:
    """Evaluate the pending candidates of one chunk; returns ``{"status", "evaluated", "finalized"}``."""
    db, settings = _db(database_url)
    worker = _worker_name(worker)
    work = _claim_chunk(db, job_id, chunk_index, worker)
    if isinstance(work, str):
        return {"status": work, "evaluated": 0, "finalized": False}
    obj, hand = load_object_model(work.object_row, settings), job_hand(db, work.hand_name, settings.cache_dir)
    watch = _CancelWatch(db, job_id, settings.cancel_check_interval_s)
    evaluated = _evaluate_pending(db, settings, job_id, chunk_index, worker, work, obj, hand, watch)
    if watch.canceled:
        _write_retrying(
            db,
            settings,
            f"cancel chunk {job_id}/{chunk_index}",
            lambda s: queries.finish_chunk(s, job_id, chunk_index, ChunkStatus.canceled),
        )
        return {"status": "canceled", "evaluated": evaluated, "finalized": False}
    finalized = False
    if _finish_chunk(db, settings, job_id, chunk_index, work):
        finalized = finalize_job(job_id, database_url) is not None
    return {"status": "succeeded", "evaluated": evaluated, "finalized": finalized}


def _claim_chunk(db: Database, job_id: str, chunk_index: int, worker: str) -> _ChunkWork | str:
    """Claim the chunk and read its work, or the status that says why there is none (``missing``, ``canceled``,
    ``skipped``: the job is finished, ``already-done``: another worker has or had it)."""
    with db.write() as s:
        job = queries.get_job(s, job_id)
        if job is None:
            return "missing"
        if job.cancel_requested or JobStatus(job.status) == JobStatus.canceled:
            queries.finish_chunk(s, job_id, chunk_index, ChunkStatus.canceled)
            return "canceled"
        if JobStatus(job.status).is_terminal:  # succeeded/failed: a late duplicate of this entry has nothing to do
            return "skipped"
        chunk = queries.claim_chunk(s, job_id, chunk_index, worker)
        if chunk is None:
            return "already-done"
        pending = [
            (c.id, c.index, c.pose, c.joints, (c.provenance or {}).get("targets") or {})
            for c in queries.chunk_candidates(s, job_id, chunk.start, chunk.stop)
            if CandidateStatus(c.status) == CandidateStatus.pending
        ]
        return _ChunkWork(
            start=chunk.start,
            stop=chunk.stop,
            pending=pending,
            object_row=s.get_one(Object, job.object_id),
            hand_name=s.get_one(Hand, job.hand_id).name,
            spec=JobSettings.from_stored(job.settings),
            seed=job.seed,
        )


def _evaluate_pending(
    db: Database,
    settings: Settings,
    job_id: str,
    chunk_index: int,
    worker: str,
    work: _ChunkWork,
    obj: ObjectModel,
    hand: HandSpec,
    watch: _CancelWatch,
) -> int:
    """Evaluate and store each pending candidate until done or canceled; returns how many were stored. A candidate
    that cannot be evaluated is stored as failed with its reason; timeouts and database errors end the chunk."""
    from sim.evaluation import EvaluationCanceled, candidate_rng
    from sim.grasp import Grasp
    from sim.methods import evaluate_candidate

    trial_settings = work.spec.trial_settings()
    policy = work.spec.evaluation_policy(settings.keep_trials)
    passthrough: tuple[type[BaseException], ...] = (
        EvaluationCanceled,
        sa.exc.SQLAlchemyError,
        *_timeout_exceptions(),
    )
    evaluated = 0
    stop = work.stop
    for cand_id, index, pose, joints, targets in work.pending:
        if index >= stop:  # a tail split gave the rest of this chunk to another worker
            break
        if watch():
            break
        t0 = time.perf_counter()
        grasp = Grasp(pose=np.asarray(pose), joints=joints, targets=targets)
        try:
            scores = evaluate_candidate(
                obj,
                hand,
                grasp,
                settings=trial_settings,
                policy=policy,
                rng=candidate_rng(work.seed, index),
                should_stop=watch,
            )
        except EvaluationCanceled:
            break
        except passthrough:  # a timeout or the database: the whole chunk stops (and is retried / fails)
            raise
        except Exception as exc:  # a candidate that cannot be evaluated fails alone, with its reason
            if is_transient(exc):
                raise
            log.exception("candidate %s/%d failed", job_id, index)
            values, what = _failure_record(exc), f"store failed candidate {job_id}/{index}"
        else:
            try:
                record, trial_records = executable_records(
                    obj, hand, grasp, trial_settings, scores, per_trial=work.spec.records.per_trial
                )
            except Exception:  # the scores stand without a record (the 3-D view then re-simulates)
                log.exception("grasp record of candidate %s/%d failed", job_id, index)
                record, trial_records = None, {}
            values = {
                "status": CandidateStatus.done,
                **candidate_record(
                    scores, keep_trials=settings.keep_trials, record=record, trial_records=trial_records
                ),
            }
            values["result"] = {**(values.get("result") or {}), "trial_wall_s": _trial_wall_s(scores)}
            what = f"store candidate {job_id}/{index}"
        wall = time.perf_counter() - t0

        def store(s: Session, v: dict[str, Any] = values, w: float = wall, cid: int = cand_id, end: int = stop) -> int:
            queries.write_candidate_result(s, cid, job_id, wall_time_s=w, worker=worker, **v)
            queries.touch_chunk(s, job_id, chunk_index)
            chunk = queries.lock_chunk(s, job_id, chunk_index)
            return int(chunk.stop) if chunk is not None else end

        stop = _write_retrying(db, settings, what, store)
        evaluated += 1
    return evaluated


def _trial_wall_s(scores: Any) -> float:
    """Wall time of the candidate's dynamic trials (s; nominal + perturbed), without the pre-filter and the
    candidate's set-up: what the benchmarks call time inside trials."""
    gs = getattr(scores, "grasp_score", None)
    if gs is None:
        return 0.0
    total = float(getattr(gs.nominal, "wall_time_s", 0.0) or 0.0)
    for t in gs.trials:
        total += float(getattr(t.result, "wall_time_s", 0.0) or 0.0)
    return round(total, 6)


def _failure_record(exc: BaseException) -> dict[str, Any]:
    """``write_candidate_result`` arguments of a candidate whose evaluation raised ``exc``."""
    return {
        "status": CandidateStatus.failed,
        "scores": {},
        "trials_run": 0,
        "stopped_early": None,
        "failure_reason": f"{type(exc).__name__}: {exc}",
        "result": {"error": traceback.format_exception_only(type(exc), exc)[-1].strip()},
    }


def _finish_chunk(db: Database, settings: Settings, job_id: str, chunk_index: int, work: _ChunkWork) -> bool:
    """Mark the chunk succeeded (never with holes: a candidate left pending raises); True if every chunk of the job
    has now succeeded (this one finalizes it)."""

    def finish(s: Session) -> bool:
        chunk = queries.lock_chunk(s, job_id, chunk_index)  # its current slice: a tail split may have shortened it
        start, stop = (chunk.start, chunk.stop) if chunk is not None else (work.start, work.stop)
        left = s.scalar(
            sa.select(sa.func.count())
            .select_from(Candidate)
            .where(
                Candidate.job_id == job_id,
                Candidate.index >= start,
                Candidate.index < stop,
                Candidate.status == CandidateStatus.pending,
            )
        )
        if left:  # never mark a chunk done with holes (a candidate skipped by an error path)
            raise RuntimeError(f"chunk {chunk_index} still has {left} unevaluated candidates")
        queries.finish_chunk(s, job_id, chunk_index, ChunkStatus.succeeded)
        n_chunks = s.get_one(Job, job_id).n_chunks
        return queries.chunk_status_counts(s, job_id).get(ChunkStatus.succeeded.value, 0) == n_chunks

    return _write_retrying(db, settings, f"finish chunk {job_id}/{chunk_index}", finish)


def candidate_record(
    scores: Any,
    keep_trials: bool = True,
    record: dict[str, Any] | None = None,
    trial_records: dict[int, dict[str, Any]] | None = None,
) -> dict[str, Any]:
    """``db.queries.write_candidate_result`` keyword arguments from a ``sim.methods.MethodScores``; ``record`` and
    ``trial_records`` (by trial index) are the executable records of :func:`worker.records.executable_records`."""
    trial_records = trial_records or {}
    data = scores.to_json()
    score_cols = {k: data.get(k) for k in queries.ORDERABLE if k != "trials_run" and k in data}
    ci = data.get("p_success_ci95")
    score_cols["p_success_lo"], score_cols["p_success_hi"] = (ci[0], ci[1]) if ci is not None else (None, None)
    gs = getattr(scores, "grasp_score", None)
    trials: list[dict[str, Any]] = []
    n_diverged = 0
    failure_reason = None
    a_by_index = {int(t["index"]): t.get("a") for t in data.get("trials") or [] if "index" in t}
    if gs is not None:
        nominal = gs.nominal
        if getattr(nominal, "diverged", None):
            n_diverged += 1
        if getattr(nominal, "infeasible", False):
            failure_reason = f"infeasible: {getattr(nominal, 'infeasible_reason', None) or 'retreat pose collides'}"
        elif getattr(nominal, "diverged", None):
            failure_reason = f"nominal trial diverged: {nominal.diverged}"
        trials.append(
            {
                "trial_index": 0,
                "perturbation": None,
                "b": gs.db,
                "c": gs.dc,
                "c_max": getattr(nominal, "measure_c_max", None),
                "a": data.get("da"),
                "diverged": getattr(nominal, "diverged", None),
                "infeasible": bool(getattr(nominal, "infeasible", False)),
                "record": trial_records.get(0),
            }
        )
        for t in gs.trials:
            if t.diverged:
                n_diverged += 1
            trials.append(
                {
                    "trial_index": int(t.index),
                    "perturbation": [float(x) for x in t.translation_m] + [float(x) for x in t.rotvec_rad],
                    "b": t.measure_b,
                    "c": t.measure_c,
                    "c_max": t.measure_c_max,
                    "a": a_by_index.get(int(t.index)),
                    "diverged": t.diverged,
                    "infeasible": bool(t.infeasible),
                    "record": trial_records.get(int(t.index)),
                }
            )
    extra = {
        k: data[k]
        for k in ("static_trials", "static_start_in_collision", "wall_time_s", "dcu_max", "infeasible_share")
        if k in data
    }
    if gs is not None and gs.dcu_max is not None:
        extra["dcu_max"] = gs.dcu_max
    return {
        "scores": score_cols,
        "trials_run": int(data.get("trials_run") or 0),
        "stopped_early": data.get("stopped_early"),
        "n_diverged": n_diverged,
        "prefilter": data.get("prefilter"),
        "n_infeasible": int(data.get("n_infeasible") or 0),
        "failure_reason": failure_reason,
        "result": extra,
        "trials": trials if keep_trials else [],
        "record": record,
    }


# ----------------------------------------------------------------------------------------------------- finalize
def finalize_job(job_id: str, database_url: str | None = None) -> int | None:
    """Apply the selection rule, write the grasp set and mark the job succeeded (idempotent). The job is
    ``succeeded`` from here on; its pictures are the executor's next step (``worker.visual_jobs.render_job``).

    Returns the grasp set id, or None if the job is canceled/failed/missing or still has unfinished chunks.
    """
    from sim.errors import SimError

    db, _ = _db(database_url)
    with db.write() as s:
        job = queries.get_job(s, job_id)
        if job is None:
            return None
        existing = queries.grasp_set_id_for_job(s, job_id)
        if existing is not None:
            queries.mark_job_succeeded(s, job_id)
            return existing
        if JobStatus(job.status) in (JobStatus.canceled, JobStatus.failed) or job.cancel_requested:
            return None
        counts = queries.chunk_status_counts(s, job_id)
        if counts.get(ChunkStatus.succeeded.value, 0) != job.n_chunks:
            return None
        if queries.count_candidates(s, job_id, CandidateStatus.pending):
            return None  # a succeeded job never has unevaluated candidates (the reconciler re-runs their chunks)
        spec = JobSettings.from_stored(job.settings)
        rows = [c for c in queries.list_candidates(s, job_id) if CandidateStatus(c.status) == CandidateStatus.done]
        table = [{k: getattr(c, k) for k in queries.ORDERABLE} for c in rows]
        try:
            chosen = spec.selection_rule().apply(table)
        except SimError as exc:
            queries.mark_job_failed(s, job_id, job_problem("invalid selection rule", 422, str(exc)))
            return None
        gs = queries.write_grasp_set(
            s, job_id, {"rule": spec.selection.rule, "top_n": spec.selection.top_n}, [rows[i].id for i in chosen]
        )
        queries.mark_job_succeeded(s, job_id)
        return gs.id


def fail_job(job_id: str, detail: str, database_url: str | None = None) -> bool:
    """Mark a job failed (terminal error after retries); True if this call did it."""
    db, _ = _db(database_url)
    with db.write() as s:
        return queries.mark_job_failed(s, job_id, job_problem("job failed", 500, detail))

"""The job functions every executor runs: ``plan_job`` → ``run_chunk`` × n → ``finalize_job``.

Arguments are JSON-serialisable (RQ's JSON serializer) and each step is idempotent, so a retried or duplicated
execution (RQ is at-least-once) never duplicates or loses rows:

* ``plan_job`` samples candidates deterministically from the job seed (``np.random.default_rng(seed)``) and writes
  them together with the chunk rows in one transaction (``ON CONFLICT DO NOTHING``).
* ``run_chunk`` evaluates each still-pending candidate of its slice with ``sim.methods.evaluate_candidate`` and
  candidate i's generator ``sim.evaluation.candidate_rng(seed, i)``, writing its scores, trials and the job's
  counters in one transaction per candidate (a guarded UPDATE: only the first writer counts). It checks the cancel
  flag between trials. The last chunk to finish finalizes the job.
* ``finalize_job`` applies the job's selection rule (``sim.selection``) and writes the grasp set (``job_id``
  UNIQUE) and the ``succeeded`` status in one transaction.
"""

from __future__ import annotations

import logging
import math
import os
import socket
import time
import traceback
from typing import Any

import numpy as np
import sqlalchemy as sa

from db import queries
from db.models import Candidate, CandidateStatus, ChunkStatus, Hand, Job, JobStatus, Object
from db.session import Database
from sim.geometry import pose_to_pos_quat

from .job_settings import EFFECTIVE_KEY
from .retry import is_transient, retry_transient
from .runtime import get_database
from .settings import Settings, get_settings

log = logging.getLogger(__name__)

# Per-process caches (a process serves one object most of the time; RQ forks a fresh horse per chunk anyway).
_object_cache: dict[tuple[int, str], Any] = {}


def preload() -> None:
    """Import everything a job step needs (sim, dartpy) so forked work-horses / pool processes start warm
    (~0.5 s per chunk otherwise)."""
    import sim.evaluation
    import sim.hands
    import sim.methods
    import sim.objects
    import sim.sampler
    import sim.selection
    import sim.trial_settings  # noqa: F401

    try:
        from . import visual_jobs  # noqa: F401
    except ImportError:
        pass


def _db(database_url: str | None) -> tuple[Database, Settings]:
    settings = get_settings()
    return get_database(database_url or settings.database_url), settings


def _worker_name(worker: str | None) -> str:
    return worker or f"{socket.gethostname()}:{os.getpid()}"


def load_object_model(row: Object, settings: Settings):
    """The ``sim.objects.ObjectModel`` of an object row, rebuilt from the stored canonical mesh (cached per process;
    the convex decomposition is cached on local disk in ``settings.cache_dir``)."""
    from sim.objects import load_mesh, prepare_object

    # Keyed by everything the model is built from: another database (or a re-stored row) with the same id and mesh
    # but another mass or friction must not get a stale model.
    key = (row.id, row.sha256, row.mass_kg, row.mu_hand, row.mu_table, row.rest, row.name)
    model = _object_cache.get(key)
    if model is None:
        # validated at ingest (with the uploader's allow_multiple_bodies choice): accept what was stored
        mesh = load_mesh(row.mesh_bytes, file_type=row.mesh_format, units="m", allow_multiple_bodies=True)
        model = prepare_object(
            mesh,
            mass_kg=row.mass_kg,
            mu_hand=row.mu_hand,
            mu_table=row.mu_table,
            rest=row.rest,
            cache_dir=settings.cache_dir,
            name=row.name,
        )
        _object_cache.clear()
        _object_cache[key] = model
    return model


def _policy(job_settings: dict[str, Any], keep_trials: bool):
    from sim.evaluation import EvaluationPolicy

    unc = job_settings.get("uncertainty", {})
    et = job_settings.get("early_termination", {})
    return EvaluationPolicy(
        n_samples=int(unc.get("n_samples", 100)),
        e_p_m=float(unc.get("e_p_mm", 5.0)) / 1000.0,
        e_r_rad=math.radians(float(unc.get("e_r_deg", 5.0))),
        early_termination=bool(et.get("enabled", True)),
        stage2_samples=int(et.get("stage2_samples", 10)),
        stage2_threshold=float(et.get("stage2_threshold", 0.9)),
        prefilter=bool(et.get("prefilter", True)),
        keep_trials=keep_trials,
        infeasible_as_failure=bool(unc.get("infeasible_as_failure", False)),
    )


def _trial_settings(job_settings: dict[str, Any]):
    from sim.trial_settings import TrialSettings

    return TrialSettings.profile(job_settings.get("profile") or "default", **(job_settings.get("trial") or {}))


def _timeout_exceptions() -> tuple[type[BaseException], ...]:
    """Exceptions that end the whole chunk, never one candidate: RQ's death penalty (``JobTimeoutException`` derives
    from ``Exception``, so a per-candidate ``except Exception`` would swallow it and run on without a deadline)."""
    try:
        from rq.timeouts import BaseTimeoutException
    except ImportError:  # embedded mode without rq installed
        return ()
    return (BaseTimeoutException,)


def _write_retrying(db: Database, settings: Settings, what: str, fn) -> Any:
    """``fn(session)`` in one write transaction, retried with backoff while the database is unreachable."""

    def attempt():
        with db.write() as s:
            return fn(s)

    return retry_transient(
        attempt,
        what=what,
        window_s=settings.transient_retry_window_s,
        base_s=settings.retry_backoff_base_s,
        cap_s=settings.retry_backoff_cap_s,
    )


def _worker_versions() -> dict[str, str]:
    from .enqueue import software_versions

    return software_versions()


# --------------------------------------------------------------------------------------------------------- plan
def plan_job(job_id: str, database_url: str | None = None) -> dict[str, Any]:
    """Sample and store the job's candidates and chunks (once). Returns ``{"chunks": [indices still to run]}``."""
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
                queries.mark_job_failed(
                    s,
                    job_id,
                    {"type": "about:blank", "title": "invalid job settings", "status": 422, "detail": problem},
                )
            return {"chunks": []}
        _sample_and_store(db, settings, job_id)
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


def _settings_problem(job_settings: dict[str, Any], settings: Settings) -> str | None:
    """Why the job's trial / sampler / evaluation settings cannot be built (None if they can)."""
    from sim.errors import SimError
    from sim.sampler import SamplerSettings

    from .limits import JobLimitError, check_job

    try:
        check_job(job_settings, settings)
    except JobLimitError as exc:
        return str(exc)
    try:
        _trial_settings(job_settings)
        _policy(job_settings, settings.keep_trials)
        SamplerSettings(**(job_settings.get("sampler") or {}))
    except (SimError, TypeError, ValueError) as exc:
        return f"{type(exc).__name__}: {exc}"
    return None


def _sample_and_store(db: Database, settings: Settings, job_id: str) -> None:
    from sim.hands import get_hand
    from sim.sampler import SamplerSettings, sample_candidate_pool

    with db.session() as s:
        job = queries.get_job(s, job_id)
        obj_row = queries.get_object(s, job.object_id)
        hand_row = s.get(Hand, job.hand_id)
        job_settings = dict(job.settings)
        seed, chunk_size, n = job.seed, job.chunk_size, job.candidates_planned
        object_id, hand_id = obj_row.id, hand_row.id
        hand_name = hand_row.name
        obj = load_object_model(obj_row, settings)
    hand = get_hand(hand_name)
    rng = np.random.default_rng(int(seed))
    summary: dict[str, Any] = {}
    pool = sample_candidate_pool(
        obj, hand, n, rng, SamplerSettings(**(job_settings.get("sampler") or {})), summary=summary
    )
    rows = []
    for i, c in enumerate(pool):
        g = c.grasp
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
                "provenance": c.provenance(),
            }
        )
    n_samples = int(job_settings.get("uncertainty", {}).get("n_samples", 100))
    with db.write() as s:
        queries.insert_candidates(s, job_id, rows)
        queries.create_chunks(s, job_id, len(rows), chunk_size)
        job = queries.get_job(s, job_id)
        job.candidates_planned = len(rows)
        job.trials_planned = len(rows) * (1 + n_samples)
        job.software_versions = {**(job.software_versions or {}), "worker": _worker_versions()}
        # The physics the trials will use, beside the submitted body (GET /v1/jobs/{id} shows it as "friction").
        # and how the candidates were sampled (sampler, near-duplicates merged, distinct approach directions).
        job.settings = {
            **job.settings,
            EFFECTIVE_KEY: {
                "friction": _trial_settings(job_settings).effective_friction(obj.mu_hand, obj.mu_table),
                "sampler": summary,
            },
        }
        hand_row = s.get(Hand, hand_id)
        if not hand_row.joint_names:
            hand_row.joint_names = list(hand.preshape_dofs)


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


def run_chunk(
    job_id: str, chunk_index: int, database_url: str | None = None, worker: str | None = None
) -> dict[str, Any]:
    """Evaluate the pending candidates of one chunk; returns ``{"status", "evaluated", "finalized"}``."""
    from sim.evaluation import EvaluationCanceled, candidate_rng
    from sim.grasp import Grasp
    from sim.hands import get_hand
    from sim.methods import evaluate_candidate

    db, settings = _db(database_url)
    worker = _worker_name(worker)
    with db.write() as s:
        job = queries.get_job(s, job_id)
        if job is None:
            return {"status": "missing", "evaluated": 0, "finalized": False}
        if job.cancel_requested or JobStatus(job.status) == JobStatus.canceled:
            queries.finish_chunk(s, job_id, chunk_index, ChunkStatus.canceled)
            return {"status": "canceled", "evaluated": 0, "finalized": False}
        if JobStatus(job.status).is_terminal:  # succeeded/failed: a late duplicate of this entry has nothing to do
            return {"status": "skipped", "evaluated": 0, "finalized": False}
        chunk = queries.claim_chunk(s, job_id, chunk_index, worker)
        if chunk is None:
            return {"status": "already-done", "evaluated": 0, "finalized": False}
        pending = [
            c
            for c in queries.chunk_candidates(s, job_id, chunk.start, chunk.stop)
            if CandidateStatus(c.status) == CandidateStatus.pending
        ]
        pending = [(c.id, c.index, c.pose, c.joints) for c in pending]
        obj_row = queries.get_object(s, job.object_id)
        hand_name = s.get(Hand, job.hand_id).name
        job_settings, seed = dict(job.settings), job.seed
    obj = load_object_model(obj_row, settings)
    hand = get_hand(hand_name)
    trial_settings = _trial_settings(job_settings)
    policy = _policy(job_settings, settings.keep_trials)
    watch = _CancelWatch(db, job_id, settings.cancel_check_interval_s)
    evaluated = 0
    passthrough = (EvaluationCanceled, sa.exc.SQLAlchemyError, *_timeout_exceptions())
    for cand_id, index, pose, joints in pending:
        if watch():
            break
        t0 = time.perf_counter()
        try:
            scores = evaluate_candidate(
                obj,
                hand,
                Grasp(pose=np.asarray(pose), joints=joints),
                settings=trial_settings,
                policy=policy,
                rng=candidate_rng(seed, index),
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
            failure = {
                "status": CandidateStatus.failed,
                "scores": {},
                "trials_run": 0,
                "stopped_early": None,
                "failure_reason": f"{type(exc).__name__}: {exc}",
                "result": {"error": traceback.format_exception_only(type(exc), exc)[-1].strip()},
            }
            wall = time.perf_counter() - t0
            _write_retrying(
                db,
                settings,
                f"store failed candidate {job_id}/{index}",
                lambda s, f=failure, w=wall, cid=cand_id: (
                    queries.write_candidate_result(s, cid, job_id, wall_time_s=w, worker=worker, **f),
                    queries.touch_chunk(s, job_id, chunk_index),
                ),
            )
            evaluated += 1
            continue
        record = candidate_record(scores, keep_trials=settings.keep_trials)
        wall = time.perf_counter() - t0
        _write_retrying(
            db,
            settings,
            f"store candidate {job_id}/{index}",
            lambda s, r=record, w=wall, cid=cand_id: (
                queries.write_candidate_result(
                    s, cid, job_id, status=CandidateStatus.done, wall_time_s=w, worker=worker, **r
                ),
                queries.touch_chunk(s, job_id, chunk_index),
            ),
        )
        evaluated += 1
    if watch.canceled:
        _write_retrying(
            db,
            settings,
            f"cancel chunk {job_id}/{chunk_index}",
            lambda s: queries.finish_chunk(s, job_id, chunk_index, ChunkStatus.canceled),
        )
        return {"status": "canceled", "evaluated": evaluated, "finalized": False}

    def finish(s):
        left = s.scalar(
            sa.select(sa.func.count())
            .select_from(Candidate)
            .where(
                Candidate.job_id == job_id,
                Candidate.index >= chunk.start,
                Candidate.index < chunk.stop,
                Candidate.status == CandidateStatus.pending,
            )
        )
        if left:  # never mark a chunk done with holes (a candidate skipped by an error path)
            raise RuntimeError(f"chunk {chunk_index} still has {left} unevaluated candidates")
        queries.finish_chunk(s, job_id, chunk_index, ChunkStatus.succeeded)
        return queries.chunk_status_counts(s, job_id), queries.get_job(s, job_id).n_chunks

    counts, n_chunks = _write_retrying(db, settings, f"finish chunk {job_id}/{chunk_index}", finish)
    finalized = False
    if counts.get(ChunkStatus.succeeded.value, 0) == n_chunks:
        finalized = finalize_job(job_id, database_url) is not None
    return {"status": "succeeded", "evaluated": evaluated, "finalized": finalized}


def candidate_record(scores: Any, keep_trials: bool = True) -> dict[str, Any]:
    """``db.queries.write_candidate_result`` keyword arguments from a ``sim.methods.MethodScores``."""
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
    }


# ----------------------------------------------------------------------------------------------------- finalize
def finalize_job(job_id: str, database_url: str | None = None) -> int | None:
    """Apply the selection rule, write the grasp set and mark the job succeeded (idempotent).

    Returns the grasp set id, or None if the job is canceled/failed/missing or still has unfinished chunks.
    """
    from sim.errors import SimError
    from sim.selection import SelectionRule

    db, settings = _db(database_url)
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
        sel = dict(job.settings.get("selection") or {})
        rows = [c for c in queries.list_candidates(s, job_id) if CandidateStatus(c.status) == CandidateStatus.done]
        table = [{k: getattr(c, k) for k in queries.ORDERABLE} for c in rows]
        try:
            rule = SelectionRule.parse(sel.get("rule", "DcU|DbU>=0.9"), top_n=int(sel.get("top_n", 30)))
            chosen = rule.apply(table)
        except SimError as exc:
            queries.mark_job_failed(
                s, job_id, {"type": "about:blank", "title": "invalid selection rule", "status": 422, "detail": str(exc)}
            )
            return None
        gs = queries.write_grasp_set(
            s,
            job_id,
            {"rule": sel.get("rule", "DcU|DbU>=0.9"), "top_n": int(sel.get("top_n", 30))},
            [rows[i].id for i in chosen],
        )
        queries.mark_job_succeeded(s, job_id)
        grasp_set_id = gs.id
    _render_artefacts(job_id, db, settings)
    return grasp_set_id


def _render_artefacts(job_id: str, db: Database, settings: Settings) -> None:
    """The dashboard's per-grasp pictures (GLB + PNG); a rendering failure never fails the job."""
    try:
        from .visual_jobs import render_grasp_set_artefacts
    except ImportError:
        return
    try:
        render_grasp_set_artefacts(job_id, db, settings)
    except Exception:  # pictures are optional
        log.exception("rendering artefacts of job %s failed", job_id)


def fail_job(job_id: str, detail: str, database_url: str | None = None) -> bool:
    """Mark a job failed (terminal error after retries); True if this call did it."""
    db, _ = _db(database_url)
    with db.write() as s:
        return queries.mark_job_failed(
            s, job_id, {"type": "about:blank", "title": "job failed", "status": 500, "detail": detail}
        )


def job_status(job_id: str, database_url: str | None = None) -> JobStatus | None:
    db, _ = _db(database_url)
    with db.session() as s:
        status = s.scalar(sa.select(Job.status).where(Job.id == job_id))
    return None if status is None else JobStatus(status)

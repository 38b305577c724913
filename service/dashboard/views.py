"""The dashboard's presentation of the read models (:mod:`service.views`): plain dicts, so templates, the SSE stream
and the JSON polling endpoint all show the same numbers.

Rates and ETAs are :func:`db.queries.job_rate`'s: trials per second of wall time since the job started, and the mean
time per evaluated candidate extrapolated to the candidates left (early termination makes later candidates cheaper
or dearer, so it is an estimate); the dashboard shows an ETA only while the job runs.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections import Counter
from datetime import UTC, datetime
from typing import Any

import sqlalchemy as sa
from sqlalchemy.orm import Session

from db import queries
from db.models import Candidate, Chunk, GraspSet, GraspSetMember, Hand, Job, JobStatus
from service.views import job_rows
from worker import defaults

from .svg import FunnelStage, ScatterPoint

# Two-sided 95 % normal quantile: the dashboard shows mean ± 1.96·SE as the confidence interval.
Z95 = 1.959963984540054

STAGE_ORDER = ("prefilter", "nominal", "stage2", "full", "failed")


def _status(v: Any) -> str:
    return v.value if isinstance(v, JobStatus) else str(v)


def _iso(t: datetime | None) -> str | None:
    return None if t is None else t.astimezone(UTC).strftime("%Y-%m-%d %H:%M:%S UTC")


def _seconds(a: datetime | None, b: datetime | None) -> float | None:
    if a is None:
        return None
    return max(((b or datetime.now(UTC)) - a).total_seconds(), 0.0)


def seconds_since(t: datetime) -> float:
    """Seconds from ``t`` (aware UTC) to now."""
    return (datetime.now(UTC) - t).total_seconds()


def fmt_duration(s: float | None) -> str:
    """``1h 02m``, ``3m 05s``, ``12s``; ``–`` for None."""
    if s is None or not math.isfinite(s):
        return "–"
    s = int(round(s))
    if s >= 3600:
        return f"{s // 3600}h {s % 3600 // 60:02d}m"
    if s >= 60:
        return f"{s // 60}m {s % 60:02d}s"
    return f"{s}s"


def job_summary(job: Job, object_name: str | None, hand_name: str | None) -> dict[str, Any]:
    """The numbers the jobs table and its live updates show for one job."""
    status = _status(job.status)
    planned = int(job.candidates_planned or 0)
    done = int(job.candidates_done or 0)
    failed = int(job.candidates_failed or 0)
    nominal, stage2, full = int(job.stopped_nominal or 0), int(job.stopped_stage2 or 0), int(job.ran_full or 0)
    prefiltered = int(job.stopped_prefilter or 0)
    elapsed = _seconds(job.started_at, job.finished_at)
    trials_done, trials_planned = int(job.trials_done or 0), int(job.trials_planned or 0)
    rate, eta = queries.job_rate(job)
    if status != "running":
        eta = None
    denom = max(planned, 1)
    segments: list[dict[str, Any]] = [
        {
            "stage": "prefilter",
            "label": "pre-filter: no opposing contacts",
            "count": prefiltered,
            "pct": 100.0 * prefiltered / denom,
        },
        {"stage": "nominal", "label": "stopped at nominal", "count": nominal, "pct": 100.0 * nominal / denom},
        {"stage": "stage2", "label": "stopped after first 10", "count": stage2, "pct": 100.0 * stage2 / denom},
        {"stage": "full", "label": "ran full N", "count": full, "pct": 100.0 * full / denom},
        {"stage": "failed", "label": "failed / infeasible", "count": failed, "pct": 100.0 * failed / denom},
    ]
    over = sum(s["pct"] for s in segments) - 100.0
    if over > 0:  # counters of a candidate that is both infeasible and stopped never exceed 100 % in the bar
        segments[-1]["pct"] = max(segments[-1]["pct"] - over, 0.0)
    error = job.error or None
    return {
        "id": job.id,
        "object_id": job.object_id,
        "object": object_name or f"object {job.object_id}",
        "hand": hand_name or f"hand {job.hand_id}",
        "status": status,
        "terminal": status in ("succeeded", "failed", "canceled"),
        "cancel_requested": bool(job.cancel_requested),
        "candidates_planned": planned,
        "candidates_done": done,
        "candidates_failed": failed,
        "stopped_prefilter": prefiltered,
        "stopped_nominal": nominal,
        "stopped_stage2": stage2,
        "ran_full": full,
        "segments": segments,
        "progress_pct": 100.0 * done / denom if planned else (100.0 if status == "succeeded" else 0.0),
        "trials_done": trials_done,
        "trials_planned": trials_planned,
        "trials_per_s": rate,
        "trials_per_s_text": "–" if rate is None else f"{rate:.1f}",
        "eta_s": eta,
        "eta_text": fmt_duration(eta) if status == "running" else "–",
        "elapsed_s": elapsed,
        "elapsed_text": fmt_duration(elapsed),
        "created_at": _iso(job.created_at),
        "started_at": _iso(job.started_at),
        "finished_at": _iso(job.finished_at),
        "error_title": (error or {}).get("title") or (error or {}).get("detail") if error else None,
        "executor": job.executor,
    }


def list_jobs(session: Session, limit: int = 200) -> list[dict[str, Any]]:
    """Every job, newest first (up to ``limit``), as :func:`job_summary` dicts."""
    return [job_summary(r.job, r.object_name, r.hand_name) for r in job_rows(session, limit=limit)]


def _ci(se: float | None) -> float | None:
    return None if se is None else Z95 * se


def grasp_set_rows(session: Session, job_id: str) -> tuple[GraspSet | None, list[dict[str, Any]]]:
    """The job's grasp set and its ranked members with the scores the table shows."""
    gs = session.scalars(sa.select(GraspSet).where(GraspSet.job_id == job_id)).first()
    if gs is None:
        return None, []
    out = []
    for rank, c in queries.grasp_set_members(session, gs.id):
        out.append(
            {
                "rank": rank,
                "index": c.index,
                "dbu": c.dbu,
                "dbu_ci": _ci(c.dbu_se),
                "dcu": c.dcu,
                "dcu_ci": _ci(c.dcu_se),
                "p_success": c.p_success,
                "p_success_ci95": None if c.p_success_lo is None else [c.p_success_lo, c.p_success_hi],
                "dau": c.dau,
                "sa": c.sa,
                "db": c.db,
                "dc": c.dc,
                "trials_run": c.trials_run,
                "position_mm": [round(1000 * v, 1) for v in (c.px, c.py, c.pz)],
                "quat_wxyz": [round(v, 4) for v in (c.qw, c.qx, c.qy, c.qz)],
                "joints": c.joints,
            }
        )
    return gs, out


def _top_indices(values: list[tuple[int, float | None]], n: int) -> set[int]:
    """Indices of the ``n`` largest non-null positive values (ties broken by candidate index)."""
    ranked = sorted(((v, i) for i, v in values if v is not None and v > 0), key=lambda t: (-t[0], t[1]))
    return {i for _, i in ranked[:n]}


def scatter_points(session: Session, job_id: str, selected: dict[int, int]) -> list[ScatterPoint]:
    """Every evaluated candidate's (DbU, DcU); ``selected`` maps candidate index → rank. The top-N by Sa and by
    SaU (N = the selected set's size) are flagged, as Fig. 13 of the seed marks them."""
    rows = session.execute(
        sa.select(
            Candidate.index,
            Candidate.dbu,
            Candidate.dcu,
            Candidate.db,
            Candidate.dc,
            Candidate.stopped_early,
            Candidate.status,
            Candidate.sa,
            Candidate.sau,
        )
        .where(Candidate.job_id == job_id)
        .order_by(Candidate.index)
    ).all()
    rows = [r for r in rows if getattr(r[6], "value", r[6]) != "pending"]
    n = len(selected)
    sa_top = _top_indices([(r[0], r[7]) for r in rows], n) if n else set()
    sau_top = _top_indices([(r[0], r[8]) for r in rows], n) if n else set()
    pts = []
    for idx, dbu, dcu, db_, dc_, stopped, _status, _sa, _sau in rows:
        # A candidate dropped at the nominal trial has no perturbed mean; it is drawn at its nominal scores.
        x = dbu if dbu is not None else db_
        y = dcu if dcu is not None else dc_
        pts.append(
            ScatterPoint(
                index=idx,
                dbu=x,
                dcu=y,
                stopped_early=stopped,
                rank=selected.get(idx),
                sa_top=idx in sa_top,
                sau_top=idx in sau_top,
            )
        )
    return pts


def funnel(job: Job) -> tuple[list[FunnelStage], str | None]:
    """Candidates entering each early-termination stage (seed Section VI, Fig. 15) and the trials saved."""
    done = int(job.candidates_done or 0)
    failed = int(job.candidates_failed or 0)
    past_nominal = max(done - int(job.stopped_nominal or 0) - failed, 0)
    full = int(job.ran_full or 0)
    settings = job.settings or {}
    n = int((settings.get("uncertainty") or {}).get("n_samples") or 0)
    et = settings.get("early_termination") or {}
    k = int(et.get("stage2_samples") or defaults.STAGE2_SAMPLES)
    if n:
        k = min(k, n)
    if et.get("enabled", defaults.EARLY_TERMINATION) is False:
        stages = [
            FunnelStage("planned", int(job.candidates_planned or 0)),
            FunnelStage("evaluated", done, int(job.trials_done or 0)),
            FunnelStage("ran full N" + (f" = {n}" if n else ""), full),
        ]
        return stages, f"early termination off: {int(job.trials_done or 0)} trials run"
    stages = [
        FunnelStage("planned", int(job.candidates_planned or 0)),
        FunnelStage("nominal trial run", done, done),
        FunnelStage(f"passed nominal → first {k}", past_nominal),
        FunnelStage(f"passed first {k} → full N" + (f" = {n}" if n else ""), full),
    ]
    note = None
    if job.trials_planned:
        saved = int(job.trials_planned) - int(job.trials_done or 0)
        if _status(job.status) == "succeeded":
            note = (
                f"{int(job.trials_done or 0)} of {int(job.trials_planned)} worst-case trials run: early termination "
                f"saved {saved} ({100.0 * saved / int(job.trials_planned):.0f} %)"
            )
        else:
            note = f"{int(job.trials_done or 0)} of {int(job.trials_planned)} worst-case trials run so far"
    return stages, note


def candidate_failures(session: Session, job_id: str, limit: int = 50) -> tuple[list[tuple[str, int]], list[dict]]:
    """Failure reasons grouped with counts, and the first ``limit`` failed/infeasible candidates."""
    rows = session.execute(
        sa.select(
            Candidate.index, Candidate.status, Candidate.stopped_early, Candidate.failure_reason, Candidate.n_diverged
        )
        .where(Candidate.job_id == job_id)
        .where(
            sa.or_(
                Candidate.failure_reason.is_not(None),
                Candidate.status == "failed",
                Candidate.stopped_early == "infeasible",
            )
        )
        .order_by(Candidate.index)
    ).all()
    counts: Counter[str] = Counter()
    listed: list[dict[str, Any]] = []
    for idx, status, stopped, reason, n_div in rows:
        reason = reason or ("infeasible" if stopped == "infeasible" else str(getattr(status, "value", status)))
        counts[reason.split(":")[0][:120]] += 1
        if len(listed) < limit:
            listed.append(
                {"index": idx, "status": getattr(status, "value", status), "reason": reason, "n_diverged": n_div}
            )
    return counts.most_common(), listed


def object_grasp_sets(session: Session, object_id: int) -> list[dict[str, Any]]:
    """Every grasp set of an object across jobs, newest first, with its best member's DbU/DcU."""
    rows = session.execute(
        sa.select(GraspSet, Hand.name, Job.status)
        .join(Hand, Hand.id == GraspSet.hand_id, isouter=True)
        .join(Job, Job.id == GraspSet.job_id, isouter=True)
        .where(GraspSet.object_id == object_id)
        .order_by(GraspSet.created_at.desc())
    ).all()
    out = []
    for gs, hand_name, status in rows:
        first = queries.grasp_set_members(session, gs.id, limit=1)
        best = (first[0][1].dbu, first[0][1].dcu) if first else None
        out.append(
            {
                "id": gs.id,
                "job_id": gs.job_id,
                "hand": hand_name,
                "rule": gs.rule,
                "n_members": gs.n_members,
                "created_at": _iso(gs.created_at),
                "job_status": _status(status) if status else None,
                "best_dbu": best[0] if best else None,
                "best_dcu": best[1] if best else None,
            }
        )
    return out


def object_jobs(session: Session, object_id: int) -> list[dict[str, Any]]:
    """The jobs of an object, newest first, as :func:`job_summary` dicts."""
    return [job_summary(r.job, None, r.hand_name) for r in job_rows(session, object_id=object_id)]


#: Columns of the dashboard's candidates CSV (one row per candidate; a ``rank`` column follows).
CANDIDATE_CSV_COLUMNS = tuple(
    "index status stopped_early trials_run px py pz qw qx qy qz sa sau sau_se da dau dau_se db dbu dbu_se dc dcu "
    "dcu_se p_success p_success_lo p_success_hi n_infeasible n_diverged failure_reason wall_time_s".split()
)


def candidates_csv(session: Session, job_id: str) -> str:
    """Every candidate of the job with all eight methods' scores (metres, unit quaternions) and its grasp-set rank."""
    rank_of = dict(
        session.execute(
            sa.select(GraspSetMember.candidate_id, GraspSetMember.rank)
            .join(Candidate, Candidate.id == GraspSetMember.candidate_id)
            .where(Candidate.job_id == job_id)
        ).all()
    )
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow([*CANDIDATE_CSV_COLUMNS, "rank"])
    for c in session.scalars(sa.select(Candidate).where(Candidate.job_id == job_id).order_by(Candidate.index)):
        vals = [getattr(c, k) for k in CANDIDATE_CSV_COLUMNS]
        vals[1] = getattr(vals[1], "value", vals[1])
        w.writerow(["" if v is None else v for v in vals] + [rank_of.get(c.id, "")])
    return buf.getvalue()


def mean_candidate_wall_s(session: Session, job_id: str) -> float | None:
    """Mean wall time per evaluated candidate (s), None before the first."""
    mean = session.scalar(sa.select(sa.func.avg(Candidate.wall_time_s)).where(Candidate.job_id == job_id))
    return None if mean is None else float(mean)


def chunk_errors(session: Session, job_id: str, limit: int = 50) -> list[dict[str, Any]]:
    """The first ``limit`` chunks that recorded an error: index, attempts and the error as one line."""
    # A JSON null is not SQL NULL on every dialect, so empty errors are dropped here rather than in SQL.
    chunks = session.scalars(sa.select(Chunk).where(Chunk.job_id == job_id).order_by(Chunk.index))
    return [{"index": c.index, "attempts": c.attempts, "error": error_text(c.error)} for c in chunks if c.error][:limit]


def error_text(err: Any) -> str:
    """A stored problem (``title: detail``) or any other error value as one line."""
    if isinstance(err, dict):
        return ": ".join(str(err[k]) for k in ("title", "detail") if err.get(k)) or json.dumps(err)
    return str(err)

"""Why a finished job's grasp set is empty or short: counts per stage, the best scores seen, what usually helps.

Shared by ``GET /v1/jobs/{id}`` (the ``explanation`` field), ``graspset generate`` and the dashboard's job page.
Read-only: it looks at the job's candidate rows (scores of the method of Kim et al. 2013: Db, Dc from the
unperturbed trial; DbU, DcU the means over the perturbed trials) and its selection rule.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from typing import Any

import sqlalchemy as sa
from sqlalchemy.orm import Session

from db.models import Candidate, GraspSet, Job, JobStatus
from db.queries import DROPPED_AFTER_PERTURBED_TRIALS
from worker import defaults

_FILTER_RE = re.compile(r"^\s*([A-Za-z_][A-Za-z0-9_]*)\s*(>=|<=|>|<)\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*$")

#: The score columns whose best values are reported.
BEST_MEASURES = ("db", "dc", "dbu", "dcu")
_NAMES = {"sa": "Sa", "sau": "SaU", "da": "Da", "dau": "DaU", "db": "Db", "dbu": "DbU", "dc": "Dc", "dcu": "DcU"}


def measure_name(column: str) -> str:
    """The paper's spelling of a score column (``dbu`` → ``DbU``); other columns as given."""
    return _NAMES.get(column.lower(), column)


def _rule(job: Job) -> tuple[str, int, list[tuple[str, str, float]]]:
    """``(rule text, top_n, [(measure, op, threshold)…])`` of the job's selection settings."""
    sel = (job.settings or {}).get("selection") or {}
    text = str(sel.get("rule") or defaults.SELECTION_RULE)
    top_n = int(sel.get("top_n") or defaults.TOP_N)
    # The filter grammar of sim.selection ("MEASURE OP NUMBER" after each "|"), read here without importing sim.
    filters = [
        (m.group(1).lower(), m.group(2), float(m.group(3)))
        for part in text.split("|")[1:]
        if (m := _FILTER_RE.match(part))
    ]
    return text, top_n, filters


def explain_job(session: Session, job: Job) -> dict[str, Any] | None:
    """An explanation for a finished job whose grasp set has fewer grasps than asked for (else ``None``).

    Keys: ``summary`` (one sentence), ``rule``, ``top_n``, ``grasp_set_size``, ``stages`` (candidates at each step:
    ``planned``, ``infeasible`` — the open hand started inside the object or table —, ``not_lifted_nominal`` — the
    unperturbed trial did not lift the object (B = 0: the fingers closed on air or lost it) —, ``stopped_stage2`` —
    the first perturbed trials averaged B below the threshold —, ``ran_full``, ``failed`` (errors),
    ``passed_rule``), ``best`` (the highest ``db``, ``dc``, ``dbu``, ``dcu`` seen and the candidate that had it) and
    ``hints`` (what usually helps, most likely first).
    """
    if JobStatus(job.status) != JobStatus.succeeded:
        return None
    n_members = session.scalar(sa.select(GraspSet.n_members).where(GraspSet.job_id == job.id)) or 0
    text, top_n, filters = _rule(job)
    if n_members >= top_n:
        return None
    rows = session.execute(
        sa.select(
            Candidate.index,
            Candidate.stopped_early,
            Candidate.status,
            Candidate.db,
            Candidate.dc,
            Candidate.dbu,
            Candidate.dcu,
            Candidate.dbu_se,
        ).where(Candidate.job_id == job.id)
    ).all()
    stages, best = _stages_and_best(rows, n_members)
    hints = _hints(stages, best, filters, n_members, top_n)
    summary = _summary(stages, n_members, text, top_n)
    return {
        "summary": summary,
        "rule": text,
        "top_n": top_n,
        "grasp_set_size": int(n_members),
        "stages": stages,
        "best": best,
        "hints": hints,
    }


def _stages_and_best(rows: Sequence[Any], n_members: int) -> tuple[dict[str, int], dict[str, Any]]:
    """Candidates per step and the best of each :data:`BEST_MEASURES` seen (value, candidate index)."""
    stages = {
        "planned": len(rows),
        "infeasible": 0,
        "not_lifted_nominal": 0,
        "stopped_stage2": 0,
        "ran_full": 0,
        "failed": 0,
        "passed_rule": n_members,
    }
    best: dict[str, dict[str, Any] | None] = {m: None for m in BEST_MEASURES}
    for r in rows:
        status = getattr(r.status, "value", r.status)
        if status == "failed":
            stages["failed"] += 1
        elif r.stopped_early == "infeasible":
            stages["infeasible"] += 1
        elif r.stopped_early == "nominal":
            stages["not_lifted_nominal"] += 1
        elif r.stopped_early in DROPPED_AFTER_PERTURBED_TRIALS:
            stages["stopped_stage2"] += 1
        elif status == "done":
            stages["ran_full"] += 1
        for m in BEST_MEASURES:
            v, seen = getattr(r, m), best[m]
            if v is not None and (seen is None or v > seen["value"]):
                best[m] = {"value": round(float(v), 4), "candidate_index": int(r[0])}  # r[0]: Candidate.index
    return stages, best


def _hints(
    stages: dict[str, int],
    best: dict[str, Any],
    filters: list[tuple[str, str, float]],
    n_members: int,
    top_n: int,
) -> list[str]:
    """What usually helps, most likely first."""
    n = max(stages["planned"], 1)
    hints: list[str] = []
    if stages["not_lifted_nominal"] + stages["infeasible"] >= 0.5 * n:
        hints.append(
            "Most candidates failed before any perturbed trial (the open hand started in collision, or "
            "the unperturbed grasp did not lift the object). Check the mesh units and mass first (an object "
            "10× too large or heavy cannot be held); then sample more candidates (--candidates / "
            "sampling.n_candidates) — on small or thin objects only a few approaches fit the hand."
        )
    if stages["stopped_stage2"] >= 0.3 * n:
        hints.append(
            "Many grasps held without pose error but dropped the object under it (stopped after the first "
            "10 perturbed trials). If your robot places the object more precisely than 5 mm / 5°, lower "
            "--e-p-mm / --e-r-deg; or lower the early-termination threshold (--stage2-threshold)."
        )
    for measure, op, threshold in filters:
        b = best.get(measure)
        if b is not None and op in (">=", ">") and b["value"] < threshold:
            name = measure_name(measure)
            hints.append(
                f"The rule keeps only candidates with {name} {op} {threshold:g}, and the best {name} seen "
                f"was {b['value']:.3f} (candidate {b['candidate_index']}). Relax the rule (e.g. --rule "
                f'"DcU|{name}>={max(0.0, round(b["value"] - 0.05, 1)):g}") or evaluate more candidates.'
            )
    if stages["failed"]:
        hints.append(f"{stages['failed']} candidates failed with an error; their reasons are in the job's failures.")
    if 0 < n_members < top_n and not hints:
        hints.append(
            f"Only {n_members} of the {stages['planned']} candidates passed the rule; more candidates give a "
            f"fuller set."
        )
    if not hints:
        hints.append("Sample more candidates, or relax the selection rule.")
    return hints


def _summary(stages: dict[str, int], n_members: int, text: str, top_n: int) -> str:
    """One sentence: how many grasps passed the rule and where the candidates were lost."""
    lost = stages["not_lifted_nominal"] + stages["infeasible"]
    return (
        f"{'No grasp' if n_members == 0 else f'Only {n_members} grasps'} passed the rule {text!r} "
        f"(top {top_n}): of {stages['planned']} candidates, {lost} failed before the perturbed trials "
        f"({stages['infeasible']} started in collision, {stages['not_lifted_nominal']} did not lift the object "
        f"unperturbed), {stages['stopped_stage2']} stopped after the first perturbed trials, "
        f"{stages['ran_full']} ran all of them."
    )


def format_explanation(expl: dict[str, Any]) -> list[str]:
    """The explanation as plain text lines (CLI)."""
    best = (
        ", ".join(
            f"{measure_name(m)} {b['value']:.3f} (cand. {b['candidate_index']})"
            for m, b in expl["best"].items()
            if b is not None
        )
        or "none (no candidate was scored)"
    )
    return [expl["summary"], f"best scores seen: {best}", *[f"hint: {h}" for h in expl["hints"]]]

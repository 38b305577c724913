"""Candidate rows → API grasp representations (JSON model and CSV rows)."""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Iterable

from db.models import Candidate
from service.api.schemas import GraspPose, GraspPublic, GraspScores

SCORE_FIELDS = tuple(GraspScores.model_fields)

CSV_COLUMNS = (
    "rank",
    "candidate_id",
    "job_id",
    "candidate_index",
    "px",
    "py",
    "pz",
    "qw",
    "qx",
    "qy",
    "qz",
    *SCORE_FIELDS,
    "p_success",
    "p_success_lo",
    "p_success_hi",
    "n_infeasible",
    "trials_run",
    "stopped_early",
    "joints",
    "sampler",
    "face",
    "approach_x",
    "approach_y",
    "approach_z",
    "roll_rad",
    "standoff_m",
    "prefilter_passed",
    "provenance",
    "pre_grasp_px",
    "pre_grasp_py",
    "pre_grasp_pz",
    "approach_distance_m",
    "final_width_m",
    "final_joints",
    "contact_links",
    "record",
)


def p_success_ci95(c: Candidate) -> list[float] | None:
    """``[low, high]`` of the candidate's Wilson 95 % interval, or None."""
    return None if c.p_success_lo is None or c.p_success_hi is None else [c.p_success_lo, c.p_success_hi]


def grasp_public(c: Candidate, rank: int | None = None) -> GraspPublic:
    return GraspPublic(
        rank=rank,
        candidate_id=c.id,
        job_id=c.job_id,
        candidate_index=c.index,
        pose=GraspPose(position_m=[c.px, c.py, c.pz], quaternion_wxyz=[c.qw, c.qx, c.qy, c.qz], matrix=c.pose),
        joints=c.joints or {},
        scores=GraspScores(**{f: getattr(c, f) for f in SCORE_FIELDS}),
        p_success=c.p_success,
        p_success_ci95=p_success_ci95(c),
        n_infeasible=c.n_infeasible or 0,
        trials_run=c.trials_run,
        stopped_early=c.stopped_early,
        provenance=c.provenance,
        record=c.record,
    )


def _provenance_cells(prov: dict | None) -> list:
    """The provenance columns of a CSV row (empty cells when the candidate has none)."""
    if not prov:
        return [""] * 9
    approach = prov.get("approach") or ["", "", ""]
    pf = (prov.get("prefilter") or {}).get("passed")
    return [
        prov.get("sampler", ""),
        prov.get("face", ""),
        *approach,
        prov.get("roll_rad", ""),
        prov.get("standoff_m", ""),
        "" if pf is None else int(bool(pf)),
        json.dumps(prov, sort_keys=True),
    ]


def _record_cells(rec: dict | None) -> list:
    """The record columns of a CSV row: the pre-grasp position (m; its orientation is the grasp's), the approach
    distance, the nominal trial's final width (jaw), final joints and contact links, and the whole record (JSON)."""
    if not rec:
        return [""] * 8
    nominal = rec.get("nominal") or {}
    pre = (rec.get("pre_grasp") or {}).get("position_m") or ["", "", ""]
    width = nominal.get("final_width_m")
    final = nominal.get("final_joints")
    return [
        *pre,
        rec.get("approach_distance_m", ""),
        "" if width is None else width,
        "" if final is None else json.dumps(final, sort_keys=True),
        " ".join(nominal.get("contact_links") or []),
        json.dumps(rec, sort_keys=True),
    ]


def grasps_csv(grasps: Iterable[GraspPublic]) -> str:
    """One row per grasp; position in m, quaternion (w, x, y, z), joints as a JSON object; the executable record's
    main fields in their own columns and whole as JSON."""
    out = io.StringIO()
    w = csv.writer(out, lineterminator="\n")
    w.writerow(CSV_COLUMNS)
    for g in grasps:
        p, q = g.pose.position_m, g.pose.quaternion_wxyz
        scores = g.scores.model_dump()
        lo, hi = g.p_success_ci95 if g.p_success_ci95 is not None else ("", "")
        w.writerow(
            [
                g.rank,
                g.candidate_id,
                g.job_id,
                g.candidate_index,
                *p,
                *q,
                *("" if scores[f] is None else scores[f] for f in SCORE_FIELDS),
                "" if g.p_success is None else g.p_success,
                lo,
                hi,
                g.n_infeasible,
                g.trials_run,
                g.stopped_early or "",
                json.dumps(g.joints, sort_keys=True),
                *_provenance_cells(g.provenance),
                *_record_cells(g.record),
            ]
        )
    return out.getvalue()

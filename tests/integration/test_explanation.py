"""An empty or short grasp set is explained — counts per stage, best scores seen, hints — in the job JSON
(``service.explain.explain_job``, used by ``GET /v1/jobs/{id}`` and ``graspset generate``) and on the dashboard's
job page, with the measure legend saying what C means for a drop. Rows are written directly on SQLite."""

from __future__ import annotations

from datetime import UTC, datetime, timedelta

from fastapi.testclient import TestClient

from db.migrate import upgrade
from db.models import CandidateStatus, GraspSet, JobStatus
from db.session import Database
from service.explain import explain_job
from tests.integration.test_dashboard import _app, _candidate, _hand, _job, _object


def _empty_job(db: Database) -> str:
    """12 candidates: 6 not lifted unperturbed, 1 infeasible, 4 stopped at stage 2, 1 ran all; best DbU 0.8 < 0.9."""
    now = datetime.now(UTC)
    with db.write() as s:
        obj, hand = _object(s, "mugy"), _hand(s)
        job = _job(
            s,
            obj,
            hand,
            JobStatus.succeeded,
            candidates_planned=12,
            candidates_done=12,
            stopped_nominal=6,
            stopped_stage2=4,
            ran_full=1,
            trials_planned=12 * 21,
            trials_done=60,
            started_at=now - timedelta(seconds=40),
            finished_at=now - timedelta(seconds=10),
        )
        for i in range(12):
            if i < 6:
                kw = dict(stopped_early="nominal", db=0.0, dc=0.5, trials_run=1)
            elif i == 6:
                kw = dict(stopped_early="infeasible", failure_reason="infeasible: hand intersects table", trials_run=1)
            elif i < 11:
                kw = dict(stopped_early="stage2", db=1.0, dc=0.7, dbu=0.3 + 0.05 * (i - 7), dcu=0.3, trials_run=11)
            else:
                kw = dict(db=1.0, dc=0.8, dbu=0.8, dbu_se=0.05, dcu=0.6, trials_run=21)
            _candidate(s, job, i, status=CandidateStatus.done, **kw)
        s.add(
            GraspSet(
                job_id=job.id, object_id=obj.id, hand_id=hand.id, rule={"rule": "DcU|DbU>=0.9", "top_n": 3}, n_members=0
            )
        )
        return job.id


def test_empty_grasp_set_is_explained(tmp_path) -> None:
    url = f"sqlite:///{tmp_path}/expl.db"
    upgrade(url)
    db = Database(url)
    try:
        job_id = _empty_job(db)
        with db.session() as s:
            from db.models import Job

            expl = explain_job(s, s.get(Job, job_id))
        assert expl is not None and expl["grasp_set_size"] == 0 and expl["top_n"] == 3
        assert expl["stages"] == {
            "planned": 12,
            "infeasible": 1,
            "not_lifted_nominal": 6,
            "stopped_stage2": 4,
            "ran_full": 1,
            "failed": 0,
            "passed_rule": 0,
        }
        assert expl["best"]["dbu"] == {"value": 0.8, "candidate_index": 11}
        assert expl["summary"].startswith("No grasp passed the rule 'DcU|DbU>=0.9'")
        hints = " ".join(expl["hints"])
        assert "units and mass" in hints and "--e-p-mm" in hints and "best DbU seen was 0.800" in hints

        with TestClient(_app(db, tmp_path)) as client:
            html = client.get(f"/dashboard/jobs/{job_id}").text
        assert 'id="explanation"' in html and "No grasp passed the rule" in html and "DbU 0.800 (candidate 11)" in html
        assert 'id="measure-legend"' in html and "a drop scores C ≈ 0.5" in html
    finally:
        db.dispose()


def test_full_grasp_set_needs_no_explanation(tmp_path) -> None:
    url = f"sqlite:///{tmp_path}/full.db"
    upgrade(url)
    db = Database(url)
    try:
        with db.write() as s:
            obj, hand = _object(s, "mugz"), _hand(s)
            job = _job(s, obj, hand, JobStatus.succeeded)
            s.add(
                GraspSet(
                    job_id=job.id, object_id=obj.id, hand_id=hand.id, rule={"rule": "DcU", "top_n": 3}, n_members=3
                )
            )
            running = _job(s, obj, hand, JobStatus.running)
            s.flush()
            assert explain_job(s, job) is None and explain_job(s, running) is None
    finally:
        db.dispose()

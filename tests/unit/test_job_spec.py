"""The job body (worker.spec), its defaults (worker.defaults), the use cases' errors and the lint boundaries."""

from __future__ import annotations

import math
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient

from service.api.problems import PROBLEM_MEDIA_TYPE, install_problem_handlers
from sim.evaluation import EvaluationPolicy
from sim.selection import SelectionRule
from sim.trial_settings import TrialSettings
from worker import defaults
from worker.errors import IdempotencyKeyReused, JobFinished, JobLimitError, UnknownHand
from worker.settings import Settings
from worker.spec import EFFECTIVE_KEY, JobSettings, JobSpec

ROOT = Path(__file__).resolve().parents[2]


def test_job_defaults_are_the_simulators_defaults():
    policy, job = EvaluationPolicy(), JobSettings()
    assert job.evaluation_policy() == policy  # N, e_p, e_R, early termination, pre-filter, infeasible rule
    assert (defaults.N_SAMPLES, defaults.STAGE2_SAMPLES, defaults.STAGE2_THRESHOLD) == (
        policy.n_samples,
        policy.stage2_samples,
        policy.stage2_threshold,
    )
    assert defaults.E_P_MM / 1000.0 == policy.e_p_m and math.radians(defaults.E_R_DEG) == policy.e_r_rad
    assert job.trial_settings() == TrialSettings()
    assert job.selection_rule() == SelectionRule.parse("DcU|DbU>=0.9", top_n=30)


def test_a_stored_body_builds_the_same_settings_as_the_submitted_one():
    spec = JobSpec(object_id=3, hand="barrett", profile="paper", trial={"lift_height_m": 0.05})
    stored = {**spec.stored_settings(), EFFECTIVE_KEY: {"friction": {"mu_hand": 0.5}}}
    again = JobSettings.from_stored(stored)
    assert again == spec.settings()
    assert again.trial_settings() == TrialSettings.profile("paper", lift_height_m=0.05)
    # A body stored before profiles and the pre-filter existed (no such keys; explicit nulls) takes today's defaults.
    old = {"object_id": 3, "hand": "barrett", "sampling": {"n_candidates": 5}, "profile": None, "trial": None}
    assert JobSettings.from_stored(old) == JobSettings(sampling={"n_candidates": 5})


def test_the_stopping_rule_reaches_the_evaluation_policy():
    job = JobSettings.model_validate({"early_termination": {"stopping": "sprt", "alpha": 0.1, "p_star": 0.8}})
    policy = job.evaluation_policy()
    assert (policy.stopping, policy.alpha, policy.beta, policy.p_star) == ("sprt", 0.1, defaults.BETA, 0.8)
    from sim.stopping import STOPPING_RULES

    assert defaults.STOPPING_RULES == STOPPING_RULES and defaults.STOPPING == EvaluationPolicy().stopping
    assert (defaults.P_STAR, defaults.ALPHA, defaults.BETA, defaults.SPRT_DELTA, defaults.STOP_ON_ACCEPT) == (
        EvaluationPolicy().p_star,
        EvaluationPolicy().alpha,
        EvaluationPolicy().beta,
        EvaluationPolicy().sprt_delta,
        EvaluationPolicy().stop_on_accept,
    )
    with pytest.raises(ValueError):
        JobSettings.model_validate({"early_termination": {"stopping": "wald"}})
    with pytest.raises(ValueError):
        JobSettings.model_validate({"early_termination": {"stopping": "sprt", "alpha": 0.7}})


def test_job_counters_group_every_stop_the_evaluation_can_write():
    """db cannot import sim: its groups of ``stopped_early`` values must cover sim's (dropped after perturbed
    trials → stopped_stage2; accepted early by a sequential rule → ran_full)."""
    from db.queries import ACCEPTED_EARLY, DROPPED_AFTER_PERTURBED_TRIALS
    from sim import evaluation as ev

    assert DROPPED_AFTER_PERTURBED_TRIALS == ev.DROP_REASONS - {ev.STOP_NOMINAL, ev.STOP_PREFILTER, ev.STOP_INFEASIBLE}
    assert ACCEPTED_EARLY == {ev.STOP_SPRT_ACCEPT, ev.STOP_BETA_ACCEPT}


def test_check_lists_every_problem_before_anything_is_stored():
    spec = JobSpec(object_id=1, hand="barrett", trial={"dt": 5.0}, sampler={"grid_spacing_m": 50.0})
    with pytest.raises(JobLimitError) as info:
        spec.check(Settings())
    locs = [e["loc"] for e in info.value.errors]
    assert ["trial", "dt"] in locs and ["sampler", "grid_spacing_m"] in locs
    with pytest.raises(JobLimitError, match="trial: TypeError"):
        JobSpec(object_id=1, hand="barrett", trial={"no_such_field": 1}).check(Settings())
    JobSpec(object_id=1, hand="barrett").check(Settings())  # the defaults pass


def test_app_errors_become_problems_in_one_place():
    app = FastAPI()
    install_problem_handlers(app)

    @app.get("/finished")
    def finished() -> None:
        raise JobFinished("j1", "succeeded")

    @app.get("/hand")
    def hand() -> None:
        raise UnknownHand("unknown hand 'x'")

    @app.get("/reused")
    def reused() -> None:
        raise IdempotencyKeyReused("j2")

    @app.get("/limits")
    def limits() -> None:
        raise JobLimitError([{"loc": ["trial", "dt"], "msg": "too big"}])

    with TestClient(app) as c:
        r = c.get("/finished")
        assert r.status_code == 409 and r.headers["content-type"].startswith(PROBLEM_MEDIA_TYPE)
        assert r.json()["type"] == "urn:graspset:problem:job-finished" and r.json()["job_status"] == "succeeded"
        body = c.get("/hand").json()
        assert body["status"] == 422 and body["detail"] == "unknown hand 'x'; see GET /v1/hands"
        assert c.get("/reused").json()["job_id"] == "j2"
        body = c.get("/limits").json()
        assert body["title"] == "Job outside the limits"
        assert body["errors"] == [{"loc": ["trial", "dt"], "msg": "too big"}]


@pytest.mark.skipif(shutil.which("ruff", path=str(Path(sys.executable).parent)) is None, reason="ruff not installed")
@pytest.mark.parametrize(
    ("path", "source", "banned"),
    [
        ("sim/probe.py", "import dartpy\n", True),
        ("sim/engine.py", "import dartpy\n", False),  # the one seam
        ("sim/probe.py", "from worker.spec import JobSpec\n", True),
        ("sim/probe.py", "import sqlalchemy\n", True),
        ("db/probe.py", "from sim.grasp import Grasp\n", True),
        ("db/probe.py", "import service.app\n", True),
        ("worker/probe.py", "import dartpy\n", True),
        ("worker/probe.py", "from sim.grasp import Grasp\n", False),
    ],
)
def test_ruff_enforces_the_import_boundaries(path, source, banned):
    ruff = str(Path(sys.executable).parent / "ruff")
    out = subprocess.run(
        [ruff, "check", "--select", "TID251", "--stdin-filename", path, "-"],
        input=source,
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=60,
        check=False,
    )
    assert ("TID251" in out.stdout) is banned, out.stdout + out.stderr


def test_settings_sim_refuses_are_a_job_limit_error_not_a_crash():
    """sim's InvalidSettings (not a ValueError) from a settings object is listed like the others: an SPRT p* too close
    to 0 for its indifference band (found by the schema fuzz run: POST /v1/jobs answered 500)."""
    spec = JobSpec(object_id=1, hand="barrett", early_termination={"stopping": "sprt", "p_star": 0.03125})
    with pytest.raises(JobLimitError) as e:
        spec.check(Settings(database_url="sqlite://", redis_url=None))
    assert "SPRT" in str(e.value.errors) and e.value.errors[0]["loc"] == ["uncertainty"]

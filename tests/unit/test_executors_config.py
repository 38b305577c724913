"""Settings, the job body, queue ids and the import boundaries of the enqueue side (no services needed)."""

from __future__ import annotations

import subprocess
import sys

import pytest
from pydantic import ValidationError

from worker.executors import rq_job_id
from worker.settings import Settings
from worker.spec import JobSettings
from worker.spec import JobSpec as JobRequest


def test_settings_read_the_environment(monkeypatch, tmp_path):
    monkeypatch.setenv("GRASPSET_DATA_DIR", str(tmp_path))
    monkeypatch.setenv("GRASPSET_REDIS_URL", "")
    monkeypatch.setenv("GRASPSET_CHUNK_SIZE", "7")
    monkeypatch.setenv("GRASPSET_API_KEYS_SUBMIT", '["k1", "k2"]')
    monkeypatch.delenv("GRASPSET_DATABASE_URL", raising=False)
    s = Settings()
    assert s.database_url == f"sqlite:///{tmp_path.resolve() / 'graspset.db'}"
    assert s.redis_url is None and s.embedded
    assert s.chunk_size == 7 and s.api_keys_submit == ["k1", "k2"]
    monkeypatch.setenv("GRASPSET_DATABASE_URL", "postgresql+psycopg://u@h/db")
    monkeypatch.setenv("GRASPSET_REDIS_URL", "redis://h:6379/3")
    s = Settings()
    assert s.database_url == "postgresql+psycopg://u@h/db" and not s.embedded
    monkeypatch.setenv("GRASPSET_CHUNK_SIZE", "0")
    with pytest.raises(ValidationError):
        Settings()


def test_job_body_has_the_seed_defaults():
    body = JobRequest.model_validate({"object_id": 3, "hand": "barrett"})
    st = body.settings()
    assert (st.sampling.n_candidates, st.uncertainty.n_samples) == (1000, 100)  # seed Section VI
    assert (st.uncertainty.e_p_mm, st.uncertainty.e_r_deg) == (5.0, 5.0)  # seed Section III-C
    assert st.early_termination.enabled and st.early_termination.stage2_samples == 10
    assert st.early_termination.stage2_threshold == 0.9
    assert (st.selection.rule, st.selection.top_n) == ("DcU|DbU>=0.9", 30)
    assert set(JobSettings.model_fields) >= {"sampling", "uncertainty", "early_termination", "selection"}


@pytest.mark.parametrize(
    "bad",
    [
        {"object_id": 1},  # no hand
        {"object_id": 1, "hand": "barrett", "sampling": {"n_candidates": 0}},
        {"object_id": 1, "hand": "barrett", "uncertainty": {"e_p_mm": -1}},
        {"object_id": 1, "hand": "barrett", "uncertainty": {"e_p_m": 0.005}},  # unknown key (wrong unit)
        {"object_id": 1, "hand": "barrett", "colour": "red"},
    ],
)
def test_job_body_rejects_bad_values(bad):
    with pytest.raises(ValidationError):
        JobRequest.model_validate(bad)


def test_queue_ids_are_deterministic_and_valid():
    assert rq_job_id("abc", "plan") == "gs-abc-plan"
    assert rq_job_id("abc", 3) == "gs-abc-c00003"
    assert ":" not in rq_job_id("abc", 12345)


def test_enqueue_side_does_not_import_sim():
    code = (
        "import sys, worker.commands, worker.executors, worker.reaper, worker.settings, worker.spec; "
        "bad = [m for m in sys.modules if m == 'sim' or m.startswith('sim.') or m == 'dartpy']; "
        "print(bad); sys.exit(1 if bad else 0)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=False)
    assert out.returncode == 0, out.stdout + out.stderr


def test_db_imports_nothing_of_ours():
    code = (
        "import sys, db.models, db.session, db.queries, db.migrate; "
        "bad = [m for m in sys.modules if m.split('.')[0] in ('sim', 'worker', 'service')]; "
        "print(bad); sys.exit(1 if bad else 0)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=False)
    assert out.returncode == 0, out.stdout + out.stderr

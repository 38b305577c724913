"""The pieces of benchmarks/paper_job.py that are not timing: the seed's job body (checked against the service
defaults, which carry the seed's values), the tail measures on hand-made chunk intervals, the funnel counts, and the
peak-RSS sampler on a real child process of known size. No services, no simulation."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from datetime import UTC, datetime, timedelta
from types import SimpleNamespace

from benchmarks.funnel import funnel_counts
from benchmarks.paper_job import (
    FULL_CANDIDATES,
    QUICK_CANDIDATES,
    ProgressLog,
    RssSampler,
    all_busy_tail_s,
    job_body,
    worker_finish_spread_s,
)
from worker import defaults
from worker.spec import JobSettings

T0 = datetime(2026, 12, 16, 12, 0, tzinfo=UTC)


def _t(s: float) -> datetime:
    return T0 + timedelta(seconds=s)


def test_the_job_is_the_seeds():
    body = job_body(FULL_CANDIDATES, 100, seed=1)
    spec = JobSettings.model_validate({k: v for k, v in body.items() if k != "hand"})
    assert FULL_CANDIDATES == defaults.N_CANDIDATES == 1000 and QUICK_CANDIDATES * 10 == FULL_CANDIDATES
    assert spec.uncertainty.n_samples == defaults.N_SAMPLES == 100
    assert (spec.uncertainty.e_p_mm, spec.uncertainty.e_r_deg) == (defaults.E_P_MM, defaults.E_R_DEG) == (5.0, 5.0)
    assert spec.early_termination.enabled is defaults.EARLY_TERMINATION is True
    assert (spec.selection.rule, spec.selection.top_n) == (defaults.SELECTION_RULE, defaults.TOP_N)
    assert body["hand"] == "barrett"


def test_worker_finish_spread_is_first_to_last_worker_end():
    chunks = [("a", _t(10)), ("b", _t(12)), ("a", _t(30)), ("b", _t(21)), ("c", None), (None, _t(99))]
    assert worker_finish_spread_s(chunks) == 9.0  # a's last end 30 s, b's 21 s
    assert worker_finish_spread_s([("a", _t(5))]) == 0.0
    assert worker_finish_spread_s([]) is None


def test_all_busy_tail_counts_from_the_last_moment_every_worker_ran():
    # Two workers: busy together until 20 s (a chunk ends), then one chunk alone until 35 s.
    intervals = [(_t(0), _t(10)), (_t(0), _t(20)), (_t(10.5), _t(35))]
    assert all_busy_tail_s(intervals, 2) == 15.0
    # A queue hop between chunks (10 → 10.5 s) does not end "all busy" as long as they overlap again later.
    intervals = [(_t(0), _t(10)), (_t(10.5), _t(30)), (_t(0), _t(29))]
    assert all_busy_tail_s(intervals, 2) == 1.0
    assert all_busy_tail_s([(_t(3), _t(8))], 2) == 5.0  # never both busy: the whole span
    assert all_busy_tail_s([], 2) is None


def test_funnel_counts_by_stage():
    stopped = ["prefilter", "nominal", "nominal", "stage2", None, None, None, "infeasible"]
    stopped += ["sprt_reject", "beta_reject", "sprt_accept", "beta_accept"]  # sequential rules: as the job counts them
    assert funnel_counts(stopped) == {
        "candidates": 12,
        "prefilter_rejects": 1,
        "nominal_infeasible": 1,
        "nominal_failures": 2,
        "stage2_drops": 3,
        "full_runs": 5,
    }


def test_rss_sampler_sees_a_child_and_its_peak():
    code = "import time; b = bytearray(80 * 1024 * 1024); b[::4096] = b'x' * len(b[::4096]); time.sleep(3)"
    with RssSampler(period_s=0.1) as rss:
        child = subprocess.Popen([sys.executable, "-c", code])
        try:
            deadline = time.monotonic() + 20
            while rss.peak_mb.get(child.pid, 0.0) < 80 and time.monotonic() < deadline:
                time.sleep(0.1)
        finally:
            child.wait(30)
    assert rss.peak_mb[child.pid] >= 80  # the 80 MB it touched, plus the interpreter
    assert rss.peak_mb[child.pid] < 400
    assert child.pid in rss.children_of(rss.parent[child.pid])


def test_the_progress_log_writes_a_line_per_period_and_the_last_state(tmp_path):
    path = tmp_path / "progress.jsonl"
    log = ProgressLog(path, "embedded", every_s=3600.0)

    def job(status: str, done: int, trials: int):
        return SimpleNamespace(status=status, candidates_done=done, candidates_planned=10, trials_done=trials)

    log(job("running", 1, 40))  # the first poll always writes
    log(job("running", 2, 90))  # within the period: nothing
    log(job("succeeded", 10, 400))  # terminal: always written
    lines = [json.loads(x) for x in path.read_text().splitlines()]
    assert [(x["status"], x["candidates_done"], x["trials_done"]) for x in lines] == [
        ("running", 1, 40),
        ("succeeded", 10, 400),
    ]
    assert all(x["backend"] == "embedded" and x["candidates_planned"] == 10 and x["elapsed_s"] >= 0 for x in lines)
    ProgressLog(None, "rq")(job("running", 1, 1))  # no path: writes nothing, raises nothing

"""worker.retry: full-jitter backoff, transient vs permanent errors, the retry window."""

from __future__ import annotations

import random

import pytest
import redis.exceptions
import sqlalchemy.exc

from worker.retry import backoff_delay, is_transient, retry_transient


def _op_error():
    return sqlalchemy.exc.OperationalError("SELECT 1", {}, Exception("server closed the connection unexpectedly"))


def test_backoff_is_bounded_and_jittered():
    rng = random.Random(1)
    delays = [backoff_delay(n, base_s=0.5, cap_s=10, rng=rng) for n in range(12)]
    assert all(0 <= d <= min(10, 0.5 * 2**n) for n, d in enumerate(delays))
    assert len({round(d, 6) for d in delays}) == len(delays)  # jittered: no two the same
    assert max(backoff_delay(30, cap_s=10, rng=rng) for _ in range(100)) <= 10


def test_transient_classification():
    assert is_transient(_op_error())
    assert is_transient(redis.exceptions.ConnectionError("Connection refused"))
    assert is_transient(redis.exceptions.TimeoutError())
    assert not is_transient(ValueError("bad settings"))
    assert not is_transient(sqlalchemy.exc.IntegrityError("INSERT", {}, Exception("duplicate key")))
    from rq.timeouts import JobTimeoutException

    assert not is_transient(JobTimeoutException("Task exceeded maximum timeout value (5 seconds)"))


def test_retry_transient_retries_until_success_without_real_sleeps():
    calls, sleeps = [], []

    def flaky():
        calls.append(1)
        if len(calls) < 4:
            raise _op_error()
        return "ok"

    assert retry_transient(flaky, sleep=sleeps.append, window_s=60) == "ok"
    assert len(calls) == 4 and len(sleeps) == 3


def test_permanent_errors_propagate_at_once():
    calls = []

    def bad():
        calls.append(1)
        raise ValueError("a bug")

    with pytest.raises(ValueError):
        retry_transient(bad, sleep=lambda s: None)
    assert len(calls) == 1


def test_window_gives_up_with_the_transient_error():
    now = [0.0]

    def clock():
        return now[0]

    def sleep(s):
        now[0] += max(s, 1.0)

    def down():
        raise redis.exceptions.ConnectionError("down")

    with pytest.raises(redis.exceptions.ConnectionError):
        retry_transient(down, window_s=30, sleep=sleep, clock=clock)
    assert 30 <= now[0] <= 45


class _FakeRQJob:
    def __init__(self, retries_left):
        self.retries_left = retries_left
        self.id = "gs-x-c00000"
        self.worker_name = "w"


def _patch_tasks(monkeypatch, current, run_chunk):
    from worker import jobs, rq_tasks
    from worker.settings import Settings

    failed = []
    monkeypatch.setattr(rq_tasks, "_current", lambda: current)
    monkeypatch.setattr(
        rq_tasks,
        "get_settings",
        lambda: Settings(transient_retry_window_s=0, retry_max=3, crash_retry_base_s=0, database_url="sqlite://"),
    )
    monkeypatch.setattr(jobs, "run_chunk", run_chunk)
    monkeypatch.setattr(jobs, "fail_job", lambda job_id, detail, *a, **k: failed.append(detail))
    return rq_tasks, failed


def test_an_outage_outlasting_the_window_refunds_the_retry(monkeypatch):
    current = _FakeRQJob(retries_left=0)  # even on the last attempt

    def down(*a, **k):
        raise _op_error()

    rq_tasks, failed = _patch_tasks(monkeypatch, current, down)
    with pytest.raises(sqlalchemy.exc.OperationalError):
        rq_tasks.chunk("job", 0)
    assert current.retries_left == 1 and failed == []  # RQ will run it again; the job is not failed


def test_a_timeout_on_the_last_attempt_fails_the_job_saying_so(monkeypatch):
    from rq.timeouts import JobTimeoutException

    current = _FakeRQJob(retries_left=0)

    def slow(*a, **k):
        raise JobTimeoutException("Task exceeded maximum timeout value (10 seconds)")

    rq_tasks, failed = _patch_tasks(monkeypatch, current, slow)
    with pytest.raises(JobTimeoutException):
        rq_tasks.chunk("job", 0)
    assert current.retries_left == 0 and len(failed) == 1 and "timed out" in failed[0]

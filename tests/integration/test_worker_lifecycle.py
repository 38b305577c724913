"""A ``graspset worker`` that starts loudly and stops quickly: one start-up line (queue, Redis, database, versions),
``--check`` healthy from the first second (a "starting" marker until RQ registers it), and an idle worker that exits
within 5 s of SIGTERM."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
import uuid

import pytest

from .service_data_helpers import ROOT, start_worker, wait_for, worker_env

pytestmark = [pytest.mark.redis, pytest.mark.postgres]


def _check(env: dict, name: str) -> int:
    return subprocess.run(
        [sys.executable, "-m", "service", "worker", "--check", "--name", name],
        env=env,
        cwd=ROOT,
        capture_output=True,
        timeout=60,
    ).returncode


def test_worker_announces_itself_is_healthy_at_once_and_stops_quickly(redis_url, pg_url, tmp_path):
    from redis import Redis
    from rq import Worker

    queue = f"gs-life-{uuid.uuid4().hex[:8]}"
    name = f"gs-life-{uuid.uuid4().hex[:6]}"
    env = worker_env(redis_url, pg_url, queue, str(tmp_path / "cache"))
    t0 = time.monotonic()
    proc = start_worker(env, name, tmp_path)
    try:
        wait_for(lambda: _check(env, name) == 0, timeout_s=20, what="--check healthy")
        healthy_after = time.monotonic() - t0
        conn = Redis.from_url(redis_url)
        wait_for(
            lambda: any(w.name.startswith(name) for w in Worker.all(connection=conn)),
            timeout_s=120,
            what="the worker registered",
        )
        assert _check(env, name) == 0
        time.sleep(1.0)  # idle in its dequeue loop
        t_term = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=30)
        stopped_in = time.monotonic() - t_term
        conn.close()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    log = (tmp_path / f"{name}.log").read_text()
    line = next(ln for ln in log.splitlines() if ln.startswith(f"graspset worker {name}:"))
    assert f"queue '{queue}'" in line and "Redis redis://" in line and "database postgresql" in line
    assert "graspset " in line and "rq " in line
    print(f"--check healthy {healthy_after:.1f} s after start; idle worker stopped {stopped_in:.1f} s after SIGTERM")
    assert stopped_in < 5.0
    assert _check(env, name) == 1  # gone, marker removed

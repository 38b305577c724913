"""Fault tests against real processes (issue 10): a private PostgreSQL cluster and private Redis servers that the
test stops and restarts, real ``python -m worker.rq_worker`` subprocesses. Each test prints one line of the fault
table — submitted / succeeded / lost / duplicated and the time to recover — and asserts 0 lost, 0 duplicated.

Slow (``-m slow``): each takes 20–120 s on a quiet 2-core machine.
"""

from __future__ import annotations

import json
import os
import signal
import time
import uuid

import pytest

from db import queries
from db.migrate import upgrade
from db.models import JobStatus
from worker import commands as enqueue
from worker.executors import RQExecutor
from worker.runtime import get_database
from worker.settings import Settings

from .fault_helpers import PrivatePostgres, PrivateRedis, row_report
from .service_data_helpers import (
    delete_queue_keys,
    horse_pids,
    job_body,
    start_worker,
    stop_workers,
    store_object,
    wait_for,
    worker_env,
)

pytestmark = [pytest.mark.slow, pytest.mark.redis, pytest.mark.postgres]
CACHE = os.path.expanduser("~/.cache/graspset")
ARTIFACT_ROOT = os.path.join(
    os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))), "test-artifacts"
)


def _record(name: str, report: dict, **extra) -> None:
    """Print the fault-table line and append it to test-artifacts/fault_table.jsonl."""
    line = {"fault": name, **report, **extra}
    print("FAULT", json.dumps(line))
    os.makedirs(ARTIFACT_ROOT, exist_ok=True)
    with open(os.path.join(ARTIFACT_ROOT, "fault_table.jsonl"), "a") as f:
        f.write(json.dumps(line) + "\n")


@pytest.fixture()
def private_pg():
    import shutil
    import tempfile

    root = tempfile.mkdtemp(prefix="graspset-fault-pg.")  # /tmp/pytest-of-root is not traversable by postgres
    os.chmod(root, 0o755)
    try:
        pg = PrivatePostgres(os.path.join(root, "pgroot"))
    except RuntimeError as exc:
        pytest.skip(str(exc))
    yield pg
    from worker import runtime

    runtime.reset()
    pg.close()
    shutil.rmtree(root, ignore_errors=True)


def _setup(tmp_path, box_mesh, database_url, redis_url, **env_extra):
    upgrade(database_url)
    queue = f"gs-fault-{uuid.uuid4().hex[:8]}"
    settings = Settings(database_url=database_url, redis_url=redis_url, queue_name=queue, retry_max=3)
    db = get_database(database_url)
    ex = RQExecutor(settings)
    oid = store_object(db, box_mesh, mass_kg=0.1, name="box")
    env = worker_env(redis_url, database_url, queue, CACHE, **env_extra)
    return {"db": db, "ex": ex, "oid": oid, "env": env, "queue": queue, "logs": tmp_path, "settings": settings}


def _submit(ctx, n=4, samples=8, chunk_size=4, **kw):
    job, _ = enqueue.submit(
        ctx["db"], ctx["ex"], job_body(ctx["oid"], n=n, samples=samples, chunk_size=chunk_size, early=False, **kw)
    )
    return job.id


def _done(db, job_id):
    with db.session() as s:
        return queries.get_job(s, job_id).candidates_done


def _status(db, job_id):
    with db.session() as s:
        return JobStatus(queries.get_job(s, job_id).status)


def test_postgres_stopped_10s_mid_chunk(tmp_path, box_mesh, private_pg, redis_url):
    ctx = _setup(tmp_path, box_mesh, private_pg.url, redis_url)
    w = start_worker(ctx["env"], f"w-pg-{uuid.uuid4().hex[:4]}", tmp_path)
    try:
        job_id = _submit(ctx, n=6, samples=8, chunk_size=6)
        wait_for(lambda: _done(ctx["db"], job_id) >= 1, 240, what="a candidate written")
        private_pg.stop("fast")
        t_down = time.monotonic()
        time.sleep(10)
        private_pg.start()
        t_up = time.monotonic()
        job = enqueue.wait_for_job(ctx["db"], job_id, timeout_s=300)
        recovered = time.monotonic() - t_up
        report = row_report(ctx["db"], [job_id])
        _record(
            "PostgreSQL stopped 10 s mid-chunk",
            report,
            outage_s=round(t_up - t_down, 1),
            finished_after_restart_s=round(recovered, 1),
        )
        assert JobStatus(job.status) == JobStatus.succeeded, job.error
        assert report["lost"] == 0 and report["duplicated"] == 0
        with ctx["db"].session() as s:
            attempts = {c.index: c.attempts for c in queries.list_chunks(s, job_id)}
        assert w.poll() is None
        print("chunk attempts", attempts)
    finally:
        stop_workers([w])
        delete_queue_keys(redis_url, ctx["queue"], [])
        ctx["ex"].close()


def test_hung_chunk_past_its_timeout_fails_the_job_with_that_reason(tmp_path, box_mesh, pg_url, redis_url):
    """RQ's JobTimeoutException is not swallowed per candidate: each attempt of a chunk whose one candidate outlives
    job_timeout_s dies; after the last retry the job is failed saying so — never succeeded with the hole."""
    ctx = _setup(
        tmp_path,
        box_mesh,
        pg_url,
        redis_url,
        GRASPSET_JOB_TIMEOUT_S="10",
        GRASPSET_RETRY_MAX="1",
        GRASPSET_CRASH_RETRY_BASE_S="0.1",
    )
    ctx["ex"].settings = ctx["settings"].model_copy(update={"job_timeout_s": 10, "retry_max": 1})
    w = start_worker(ctx["env"], f"w-to-{uuid.uuid4().hex[:4]}", tmp_path)
    try:
        t0 = time.monotonic()
        job_id = _submit(
            ctx,
            n=2,
            samples=200,
            chunk_size=2,
            trial={"dt": 0.002, "close_timeout_s": 1.0, "lift_height_m": 0.05, "hold_s": 10.0},
        )
        job = enqueue.wait_for_job(ctx["db"], job_id, timeout_s=240)
        elapsed = time.monotonic() - t0
        report = row_report(ctx["db"], [job_id])
        _record(
            "chunk hung past job_timeout_s (10 s, retry_max 1)",
            report,
            outcome=JobStatus(job.status).value,
            reason=(job.error or {}).get("detail", "")[:120],
            finished_s=round(elapsed, 1),
        )
        assert JobStatus(job.status) == JobStatus.failed
        assert "timed out" in job.error["detail"]
        assert report["duplicated"] == 0
        with ctx["db"].session() as s:
            assert queries.grasp_set_id_for_job(s, job_id) is None
            assert [c.attempts for c in queries.list_chunks(s, job_id)] == [2]
        assert w.poll() is None
    finally:
        stop_workers([w])
        delete_queue_keys(redis_url, ctx["queue"], [])
        ctx["ex"].close()


def _start_worker(env, name, log_dir, *extra):
    import subprocess
    import sys

    from .service_data_helpers import ROOT

    log = open(log_dir / f"{name}.log", "wb")
    return subprocess.Popen(
        [sys.executable, "-m", "worker.rq_worker", "--name", name, *extra],
        env=env,
        cwd=ROOT,
        stdout=log,
        stderr=subprocess.STDOUT,
        start_new_session=True,
    )


@pytest.fixture()
def private_redis_factory(tmp_path):
    made = []

    def make(aof: bool):
        r = PrivateRedis(tmp_path / f"redis-{len(made)}", aof=aof)
        made.append(r)
        return r

    yield make
    for r in made:
        r.close()


@pytest.mark.parametrize("aof", [True, False], ids=["aof-on", "aof-off"])
def test_redis_restarted_mid_job(tmp_path, box_mesh, pg_url, private_redis_factory, aof):
    """Redis killed mid-chunk and back after 5 s. Workers run without their own reaper: the API process's reaper
    (the app's lifespan, in this test process) re-queues what Redis lost (AOF off) — recovery with no worker's
    reaper alive. The workers themselves ride out the outage (same processes before and after)."""
    from fastapi.testclient import TestClient

    from service.app import create_app

    redis = private_redis_factory(aof)
    ctx = _setup(tmp_path, box_mesh, pg_url, redis.url)
    api_settings = ctx["settings"].model_copy(
        update={"reaper_interval_s": 2.0, "reconcile_interval_s": 5.0, "job_monitoring_interval_s": 5}
    )
    workers = [_start_worker(ctx["env"], f"w-r{i}-{uuid.uuid4().hex[:4]}", tmp_path, "--no-reaper") for i in range(2)]
    app = create_app(api_settings, database=ctx["db"], dashboard=False)
    try:
        with TestClient(app) as client:
            ids = []
            for seed in (1, 2):
                body = job_body(ctx["oid"], n=4, samples=6, chunk_size=2, early=False, seed=seed)
                r = client.post("/v1/jobs", json=body)
                assert r.status_code == 202, r.text
                ids.append(r.json()["id"])
            wait_for(lambda: _done(ctx["db"], ids[0]) >= 1, 240, what="a candidate written")
            redis.kill()
            t_down = time.monotonic()
            time.sleep(5)
            redis.start()
            t_up = time.monotonic()
            for j in ids:
                enqueue.wait_for_job(ctx["db"], j, timeout_s=300)
            recovered = time.monotonic() - t_up
            report = row_report(ctx["db"], ids)
            _record(
                f"Redis killed 5 s mid-job (AOF {'on' if aof else 'off'}), API reaper only",
                report,
                outage_s=round(t_up - t_down, 1),
                finished_after_restart_s=round(recovered, 1),
                workers_survived=sum(w.poll() is None for w in workers),
            )
            assert report["succeeded"] == len(ids), [(_status(ctx["db"], j)) for j in ids]
            assert report["lost"] == 0 and report["duplicated"] == 0
            assert all(w.poll() is None for w in workers), "a worker died with the Redis outage"
    finally:
        stop_workers(workers)
        ctx["ex"].close()


def _mid_chunk(ctx, job_id, worker):
    def ready():
        hs = horse_pids(worker.pid)
        return hs[0] if hs and _done(ctx["db"], job_id) >= 1 else None

    return wait_for(ready, 240, poll_s=0.1, what="a chunk in progress")


def _attempts(db, job_id):
    with db.session() as s:
        return {c.index: c.attempts for c in queries.list_chunks(s, job_id)}


@pytest.mark.parametrize("mode", ["warm", "cold"])
def test_sigterm_mid_chunk(tmp_path, box_mesh, pg_url, redis_url, mode):
    """Warm: one SIGTERM — the worker finishes the running chunk, then exits. Cold: a second SIGTERM kills the
    horse; the abandoned entry is re-queued by a surviving worker's reaper after the heartbeat TTL (5 + 60 s)."""
    ctx = _setup(tmp_path, box_mesh, pg_url, redis_url)
    w1 = start_worker(ctx["env"], f"w-t1-{uuid.uuid4().hex[:4]}", tmp_path)
    w2 = None
    try:
        job_id = _submit(ctx, n=6, samples=8, chunk_size=6)
        _mid_chunk(ctx, job_id, w1)
        t_sig = time.monotonic()
        w1.send_signal(signal.SIGTERM)
        if mode == "cold":
            time.sleep(1.5)  # RQ ignores a second signal within 1 s of the first
            w1.send_signal(signal.SIGTERM)
        w1.wait(timeout=300)
        exited_s = time.monotonic() - t_sig
        w2 = start_worker(ctx["env"], f"w-t2-{uuid.uuid4().hex[:4]}", tmp_path)
        job = enqueue.wait_for_job(ctx["db"], job_id, timeout_s=300)
        recovered = time.monotonic() - t_sig
        report = row_report(ctx["db"], [job_id])
        attempts = _attempts(ctx["db"], job_id)
        _record(
            f"SIGTERM mid-chunk ({mode})",
            report,
            worker_exited_s=round(exited_s, 1),
            job_done_after_signal_s=round(recovered, 1),
            chunk_attempts=max(attempts.values()),
        )
        assert JobStatus(job.status) == JobStatus.succeeded, job.error
        assert report["lost"] == 0 and report["duplicated"] == 0
        if mode == "warm":
            assert attempts == {0: 1}, attempts  # the running chunk finished before the worker left
        else:
            assert attempts[0] >= 2, attempts  # the horse was killed; the chunk ran again
    finally:
        stop_workers([w for w in (w1, w2) if w is not None])
        delete_queue_keys(redis_url, ctx["queue"], [])
        ctx["ex"].close()


def test_orphan_horse(tmp_path, box_mesh, pg_url, redis_url):
    """SIGKILL the worker parent only: its horse runs on as an orphan and finishes the chunk; a new worker's reaper
    later re-queues the entry (heartbeat TTL), whose run finds the chunk done. No duplicate rows."""
    ctx = _setup(tmp_path, box_mesh, pg_url, redis_url)
    w1 = start_worker(ctx["env"], f"w-o1-{uuid.uuid4().hex[:4]}", tmp_path)
    w2 = None
    try:
        job_id = _submit(ctx, n=6, samples=8, chunk_size=3)
        horse = _mid_chunk(ctx, job_id, w1)
        t_kill = time.monotonic()
        os.kill(w1.pid, signal.SIGKILL)
        w1.wait(timeout=10)
        w2 = start_worker(ctx["env"], f"w-o2-{uuid.uuid4().hex[:4]}", tmp_path)
        job = enqueue.wait_for_job(ctx["db"], job_id, timeout_s=300)
        recovered = time.monotonic() - t_kill
        # let the reaper re-run the orphan's entry (after the TTL) and check nothing doubled
        time.sleep(2)
        report = row_report(ctx["db"], [job_id])
        orphan_alive = os.path.exists(f"/proc/{horse}")
        _record(
            "orphan horse (parent SIGKILLed)",
            report,
            job_done_after_kill_s=round(recovered, 1),
            orphan_still_running=orphan_alive,
        )
        assert JobStatus(job.status) == JobStatus.succeeded, job.error
        assert report["lost"] == 0 and report["duplicated"] == 0
    finally:
        stop_workers([w for w in (w1, w2) if w is not None])
        delete_queue_keys(redis_url, ctx["queue"], [])
        ctx["ex"].close()


def test_crash_between_insert_and_enqueue(tmp_path, box_mesh, pg_url, redis_url):
    """The API committed the job row and died before enqueueing: the reconciler (in the worker's reaper process)
    enqueues it after its grace period."""
    ctx = _setup(tmp_path, box_mesh, pg_url, redis_url)
    w = start_worker(ctx["env"], f"w-c-{uuid.uuid4().hex[:4]}", tmp_path)
    try:
        t0 = time.monotonic()
        job, created = enqueue.create_job(
            ctx["db"],
            job_body(ctx["oid"], n=2, samples=4, chunk_size=2, early=False),
            settings=ctx["settings"],
            executor_kind="rq",
        )
        assert created
        job = enqueue.wait_for_job(ctx["db"], job.id, timeout_s=240)
        recovered = time.monotonic() - t0
        report = row_report(ctx["db"], [job.id])
        _record("crash between insert and enqueue", report, job_done_after_insert_s=round(recovered, 1))
        assert JobStatus(job.status) == JobStatus.succeeded, job.error
        assert report["lost"] == 0 and report["duplicated"] == 0
    finally:
        stop_workers([w])
        delete_queue_keys(redis_url, ctx["queue"], [])
        ctx["ex"].close()

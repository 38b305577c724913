"""The reconciler (real Redis + PostgreSQL + a real RQ worker): DB jobs whose queue entries never arrived (the
API died between commit and enqueue) or were lost (Redis restarted without persistence) are enqueued again and
succeed; an entry that failed for good marks its job failed."""

from __future__ import annotations

import subprocess
import sys
import uuid
from datetime import timedelta

import pytest
import sqlalchemy as sa

from db import queries
from db.migrate import upgrade
from db.models import Job, JobStatus, utcnow
from worker import commands as enqueue
from worker.executors import RQExecutor, rq_job_id
from worker.jobs import plan_job
from worker.reaper import maintain_once
from worker.runtime import get_database
from worker.settings import Settings

from .service_data_helpers import (
    ROOT,
    assert_exact_rows,
    delete_queue_keys,
    job_body,
    store_object,
    worker_env,
)

pytestmark = [pytest.mark.redis, pytest.mark.postgres]


def _age(db, job_id, seconds=120):
    with db.write() as s:
        s.execute(sa.update(Job).where(Job.id == job_id).values(updated_at=utcnow() - timedelta(seconds=seconds)))


def test_reconciler_enqueues_lost_work_and_fails_dead_entries(redis_url, pg_url, box_mesh, tmp_path):
    upgrade(pg_url)
    queue = f"gs-rec-{uuid.uuid4().hex[:8]}"
    settings = Settings(database_url=pg_url, redis_url=redis_url, queue_name=queue, reconcile_interval_s=5)
    db = get_database(pg_url)
    ex = RQExecutor(settings)
    oid = store_object(db, box_mesh, mass_kg=0.1, name="box")
    ids = []
    try:
        # 1. Committed but never enqueued.
        never, _ = enqueue.create_job(db, job_body(oid, n=2, samples=1, seed=11), executor_kind="rq")
        # 2. Planned (chunks in SQL) but the chunk entries were lost with Redis.
        lost, _ = enqueue.create_job(db, job_body(oid, n=2, samples=1, seed=12, chunk_size=1), executor_kind="rq")
        assert plan_job(lost.id, pg_url) == {"chunks": [0, 1]}
        # 3. A plan entry that failed for good.
        dead, _ = enqueue.create_job(db, job_body(oid, n=2, samples=1, seed=13), executor_kind="rq")
        ex.queue.enqueue("worker.rq_tasks.plan", dead.id, job_id=rq_job_id(dead.id, "plan"))
        ex.queue.remove(rq_job_id(dead.id, "plan"))
        ex.fetch(rq_job_id(dead.id, "plan")).set_status("failed")
        ids = [never.id, lost.id, dead.id]
        fresh, _ = enqueue.create_job(db, job_body(oid, n=2, samples=1, seed=14), executor_kind="rq")
        ids.append(fresh.id)  # inside the grace period: left alone (its enqueue may be on the way)
        for j in (never, lost, dead):
            _age(db, j.id)
        out = maintain_once(settings, ex, force=True)
        assert out["requeued"] == 1 + 2 and out["failed"] == 1
        assert ex.queue.count == 3
        env = worker_env(redis_url, pg_url, queue, str(tmp_path / "cache"))
        subprocess.run(
            [sys.executable, "-m", "worker.rq_worker", "--burst", "--no-reaper"],
            env=env,
            cwd=ROOT,
            timeout=300,
            check=True,
            capture_output=True,
        )
        with db.session() as s:
            status = {j: JobStatus(queries.get_job(s, j).status) for j in ids}
            dead_error = queries.get_job(s, dead.id).error
        assert status == {
            never.id: JobStatus.succeeded,
            lost.id: JobStatus.succeeded,
            dead.id: JobStatus.failed,
            fresh.id: JobStatus.queued,
        }
        assert "planning failed" in dead_error["detail"]
        for j in (never.id, lost.id):
            assert_exact_rows(db, j)
    finally:
        for j in ids:  # leave no open RQ job behind in the shared database for other tests' reconcilers
            with db.write() as s:
                queries.request_cancel(s, j)
        delete_queue_keys(redis_url, queue, ids)
        ex.close()

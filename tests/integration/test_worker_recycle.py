"""``python -m worker.rq_worker --max-jobs K`` serves K queue entries and exits 0 (its supervisor starts a fresh
process); the next process carries on where it stopped, and the job succeeds."""

from __future__ import annotations

import subprocess
import sys
import uuid

import pytest

from db import queries
from db.migrate import upgrade
from db.models import JobStatus
from worker import commands as enqueue
from worker.executors import RQExecutor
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


def test_worker_exits_after_max_jobs_and_the_next_one_finishes(redis_url, pg_url, box_mesh, tmp_path):
    upgrade(pg_url)
    queue = f"gs-recycle-{uuid.uuid4().hex[:8]}"
    settings = Settings(database_url=pg_url, redis_url=redis_url, queue_name=queue)
    db = get_database(pg_url)
    ex = RQExecutor(settings)
    oid = store_object(db, box_mesh, mass_kg=0.1, name="box")
    env = worker_env(redis_url, pg_url, queue, str(tmp_path / "cache"))
    job, _ = enqueue.submit(db, ex, job_body(oid, n=2, samples=1, chunk_size=1))
    try:
        first = subprocess.run(
            [sys.executable, "-m", "worker.rq_worker", "--max-jobs", "1", "--no-reaper"],
            env=env,
            cwd=ROOT,
            timeout=300,
            capture_output=True,
            check=False,
        )
        assert first.returncode == 0, first.stderr.decode()[-2000:]
        with db.session() as s:
            j = queries.get_job(s, job.id)
            assert JobStatus(j.status) == JobStatus.running and j.n_chunks == 2 and j.candidates_done == 0
        assert ex.queue.count == 2  # the plan ran; both chunks wait for the next process
        rest = subprocess.run(
            [sys.executable, "-m", "worker.rq_worker", "--burst", "--no-reaper"],
            env=env,
            cwd=ROOT,
            timeout=300,
            capture_output=True,
            check=False,
        )
        assert rest.returncode == 0, rest.stderr.decode()[-2000:]
        with db.session() as s:
            assert JobStatus(queries.get_job(s, job.id).status) == JobStatus.succeeded
        assert_exact_rows(db, job.id)
    finally:
        with db.write() as s:
            queries.request_cancel(s, job.id)
        delete_queue_keys(redis_url, queue, [job.id])
        ex.close()

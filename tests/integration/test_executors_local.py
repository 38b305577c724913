"""Embedded mode: the local process-pool executor runs whole jobs on SQLite (no Redis), a retried chunk changes no
rows, and cancel stops a running job with its pool free."""

from __future__ import annotations

import pytest
import sqlalchemy as sa

from db import queries
from db.migrate import upgrade
from db.models import Candidate, Chunk, ChunkStatus, JobStatus
from worker import commands as enqueue
from worker.executors import LocalExecutor
from worker.jobs import plan_job, run_chunk
from worker.runtime import get_database
from worker.settings import Settings

from .service_data_helpers import assert_exact_rows, job_body, store_object, wait_for


@pytest.fixture()
def embedded(tmp_path):
    url = f"sqlite:///{tmp_path / 'embedded.db'}"
    upgrade(url)
    settings = Settings(database_url=url, redis_url=None, local_workers=2, retry_max=2)
    db = get_database(url)
    ex = LocalExecutor(settings, database_url=url, n_workers=2)
    yield db, ex, url
    ex.close(wait=False)


def _scores(db, job_id):
    with db.session() as s:
        return [
            (c.index, c.db, c.dbu, c.dcu, c.trials_run, c.stopped_early) for c in queries.list_candidates(s, job_id)
        ]


def test_embedded_job_succeeds_with_exact_rows(embedded, box_mesh):
    db, ex, _url = embedded
    oid = store_object(db, box_mesh, mass_kg=0.1, name="box")
    job, created = enqueue.submit(db, ex, job_body(oid, n=4, samples=2, chunk_size=2), idempotency_key="e2e-1")
    assert created
    again, created = enqueue.submit(db, ex, job_body(oid, n=4, samples=2, chunk_size=2), idempotency_key="e2e-1")
    assert again.id == job.id and not created
    job = enqueue.wait_for_job(db, job.id, timeout_s=300)
    assert JobStatus(job.status) == JobStatus.succeeded, job.error
    counts = assert_exact_rows(db, job.id)
    assert counts["candidates"] == 4
    with db.session() as s:
        assert [c.status for c in queries.list_chunks(s, job.id)] == ["succeeded", "succeeded"]
        assert queries.get_job(s, job.id).started_at is not None


def test_retried_plan_and_chunk_change_no_rows(embedded, box_mesh):
    """At-least-once delivery: the plan and a chunk run twice (as after a lost acknowledgement); nothing doubles,
    nothing is lost, and the scores stay bit-identical."""
    db, _ex, url = embedded
    oid = store_object(db, box_mesh, mass_kg=0.1, name="box")
    job, _ = enqueue.create_job(db, job_body(oid, n=4, samples=2, chunk_size=2))
    first = plan_job(job.id, url)
    assert first == {"chunks": [0, 1]} and plan_job(job.id, url) == first
    assert run_chunk(job.id, 0, url)["evaluated"] == 2
    before = _scores(db, job.id)
    # The worker died after writing its rows but before recording the chunk: the entry runs again.
    with db.write() as s:
        s.execute(sa.update(Chunk).where(Chunk.job_id == job.id, Chunk.index == 0).values(status=ChunkStatus.failed))
    out = run_chunk(job.id, 0, url)
    assert out == {"status": "succeeded", "evaluated": 0, "finalized": False}
    assert _scores(db, job.id) == before
    out = run_chunk(job.id, 1, url)
    assert out["evaluated"] == 2 and out["finalized"]
    assert run_chunk(job.id, 1, url)["status"] == "skipped"  # a late duplicate after success
    assert_exact_rows(db, job.id)
    with db.session() as s:
        assert queries.list_chunks(s, job.id)[0].attempts == 2
        assert JobStatus(queries.get_job(s, job.id).status) == JobStatus.succeeded


def test_cancel_stops_a_running_embedded_job(embedded, box_mesh):
    db, ex, _url = embedded
    oid = store_object(db, box_mesh, mass_kg=0.1, name="box")
    job, _ = enqueue.submit(db, ex, job_body(oid, n=12, samples=4, chunk_size=2, early=False))

    def started():
        with db.session() as s:
            return queries.get_job(s, job.id).candidates_done >= 1

    wait_for(started, 300, what="the first evaluated candidate")
    out = enqueue.cancel(db, ex, job.id)
    assert JobStatus(out.status) == JobStatus.canceled
    wait_for(lambda: ex.pending() == 0, 60, what="the pool to drain")
    with db.session() as s:
        job = queries.get_job(s, job.id)
        pending = s.scalar(
            sa.select(sa.func.count())
            .select_from(Candidate)
            .where(Candidate.job_id == job.id, Candidate.status == "pending")
        )
        chunks = queries.chunk_status_counts(s, job.id)
    assert JobStatus(job.status) == JobStatus.canceled
    assert pending > 0, "cancel came too late to test anything"
    assert chunks.get("running", 0) == 0 and chunks.get("queued", 0) == 0
    with db.session() as s:
        assert queries.grasp_set_id_for_job(s, job.id) is None


def test_a_killed_pool_process_is_replaced_and_the_job_succeeds(embedded, box_mesh):
    import os
    import signal

    db, ex, _url = embedded
    oid = store_object(db, box_mesh, mass_kg=0.1, name="box")
    job, _ = enqueue.submit(db, ex, job_body(oid, n=4, samples=8, chunk_size=2, early=False))

    def busy_pid():
        with db.session() as s:
            done = queries.get_job(s, job.id).candidates_done
        procs = list(getattr(ex._pool, "_processes", {}) or {})
        return procs[0] if done >= 1 and procs else None

    victim = wait_for(busy_pid, 300, poll_s=0.1, what="a running pool process")
    os.kill(victim, signal.SIGKILL)
    job = enqueue.wait_for_job(db, job.id, timeout_s=300)
    assert JobStatus(job.status) == JobStatus.succeeded, job.error
    assert_exact_rows(db, job.id)
    with db.session() as s:
        assert max(c.attempts for c in queries.list_chunks(s, job.id)) >= 2  # lost work was really re-run


def test_invalid_trial_settings_fail_the_job_at_plan_time(embedded, box_mesh):
    db, _ex, url = embedded
    oid = store_object(db, box_mesh, mass_kg=0.1, name="box")
    with pytest.raises(enqueue.JobLimitError, match="dt"):  # refused at submit (worker.limits) ...
        enqueue.create_job(db, job_body(oid, n=2, samples=1, trial={"dt": 5.0}))
    body = job_body(oid, n=2, samples=1, trial={"dt": 5.0})
    with db.write() as s:  # ... and, if a row got in anyway (older API, direct SQL), at plan time
        hand = queries.get_hand(s, "barrett")
        job, _ = queries.create_job(
            s, object_id=oid, hand_id=hand.id, settings=body, seed=1, n_candidates=2, n_samples=1
        )
    assert plan_job(job.id, url) == {"chunks": []}
    with db.session() as s:
        job = queries.get_job(s, job.id)
        assert JobStatus(job.status) == JobStatus.failed
        assert job.error["status"] == 422 and "dt" in job.error["detail"]
        assert queries.count_candidates(s, job.id) == 0


def test_unfinished_embedded_jobs_resume_after_a_restart(embedded, box_mesh):
    """The process that ran an embedded job died half-way (one chunk written, one not): a new executor resumes it."""
    db, ex, url = embedded
    oid = store_object(db, box_mesh, mass_kg=0.1, name="box")
    job, _ = enqueue.create_job(db, job_body(oid, n=4, samples=1, chunk_size=2), executor_kind="local")
    plan_job(job.id, url)
    run_chunk(job.id, 0, url)
    with db.write() as s:  # chunk 1 was running when the process died
        s.execute(sa.update(Chunk).where(Chunk.job_id == job.id, Chunk.index == 1).values(status=ChunkStatus.running))
    assert enqueue.resume_jobs(db, ex) == [job.id]
    job = enqueue.wait_for_job(db, job.id, timeout_s=300)
    assert JobStatus(job.status) == JobStatus.succeeded, job.error
    assert_exact_rows(db, job.id)
    with db.session() as s:
        assert [c.attempts for c in queries.list_chunks(s, job.id)] == [1, 1]  # chunk 0 was not run again

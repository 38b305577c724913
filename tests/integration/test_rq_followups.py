"""The steps after a job's chunks on the RQ executor (real Redis, a fresh PostgreSQL database, real
``python -m worker.rq_worker`` processes): the render step is its own queue entry after the finalizing chunk, and a
worker whose chunk finished with nothing of its job left in the queue splits the tail of the other worker's chunk."""

from __future__ import annotations

import uuid

import pytest

from db import queries
from db.models import JobStatus
from worker import commands as enqueue
from worker.artefacts import available_ranks, read_render_record
from worker.executors import rq_job_id
from worker.jobs import plan_job
from worker.settings import get_settings

from .service_data_helpers import (
    assert_exact_rows,
    pictured_job_body,
    rq_context,
    start_worker,
    wait_for,
)

pytestmark = [pytest.mark.redis, pytest.mark.postgres]


@pytest.fixture()
def rq(redis_url, pg_url, tmp_path, box_mesh):
    # The workers inherit this session's GRASPSET_DATA_DIR (tests/conftest.py): the pictures land there.
    with rq_context(redis_url, pg_url, tmp_path, box_mesh, GRASPSET_TAIL_SPLIT_MIN_S="0") as ctx:
        yield ctx


def _start(ctx, n: int) -> list[str]:
    names = [f"w-{uuid.uuid4().hex[:6]}" for _ in range(n)]
    ctx["procs"].extend(start_worker(ctx["env"], name, ctx["logs"]) for name in names)
    return names


def test_the_render_step_is_its_own_entry_after_the_finalizing_chunk(rq):
    _start(rq, 1)
    db, ex = rq["db"], rq["ex"]
    job, _ = enqueue.submit(db, ex, pictured_job_body(rq["oid"], n=3, samples=1, chunk_size=3))
    rq["job_ids"].append(job.id)
    job = enqueue.wait_for_job(db, job.id, timeout_s=300, poll_s=0.2)
    assert JobStatus(job.status) == JobStatus.succeeded, job.error
    data_dir = get_settings().data_dir
    record = wait_for(lambda: read_render_record(data_dir, job.id), 240, what="the render step's record")
    assert record["status"] == "succeeded", record
    with db.session() as s:
        n = len(queries.grasp_set_members(s, queries.grasp_set_id_for_job(s, job.id)))
    assert record["rendered"] == n >= 1
    assert available_ranks(data_dir, job.id, "glb") == set(range(1, n + 1))
    entry = ex.fetch(rq_job_id(job.id, "render"))
    assert entry is not None and entry.func_name == "worker.rq_tasks.render"
    assert wait_for(lambda: entry.get_status(refresh=True) == "finished", 30, what="the render entry to finish")
    assert entry.retries_left is None  # never retried: a failed render must not run (or fail anything) again


def test_an_idle_rq_worker_takes_the_tail_of_a_running_chunk(rq):
    db, ex = rq["db"], rq["ex"]
    job, _ = enqueue.create_job(db, pictured_job_body(rq["oid"], n=12, samples=3, chunk_size=10), executor_kind="rq")
    rq["job_ids"].append(job.id)
    assert plan_job(job.id, rq["url"]) == {"chunks": [0, 1]}  # [0, 10) and [10, 12), planned here
    names = _start(rq, 2)
    ex.submit_job(job.id)  # the plan entry finds the job planned and enqueues its two chunks
    job = enqueue.wait_for_job(db, job.id, timeout_s=600, poll_s=0.2)
    assert JobStatus(job.status) == JobStatus.succeeded, job.error
    assert_exact_rows(db, job.id)
    with db.session() as s:
        chunks = queries.list_chunks(s, job.id)
        cands = queries.list_candidates(s, job.id)
    assert job.n_chunks == len(chunks) >= 3, [(c.index, c.start, c.stop, c.worker) for c in chunks]
    assert chunks[0].stop < 10 and all(c.status == "succeeded" for c in chunks)
    workers = {c.worker for c in chunks}  # both processes ran chunks (RQ adds a suffix to the names we gave)
    assert len(workers) == 2 and all(any(w.startswith(f"{n}-") for n in names) for w in workers), workers
    by_index = {c.index: c for c in chunks}
    for cand in cands:
        chunk = by_index[cand.chunk_index]
        assert chunk.start <= cand.index < chunk.stop and cand.worker == chunk.worker

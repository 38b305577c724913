"""The steps after a job's chunks on the embedded executor (SQLite, local pool, no Redis): finalize marks the job
succeeded without rendering; the pictures are their own queued step that the executor runs before it shuts down
(also for ``graspset generate``); a render failure is recorded and leaves the job succeeded; a finished chunk with
nothing of its job left in the queue splits the tail of a running chunk for the idle worker."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest
import sqlalchemy as sa

from db import queries
from db.migrate import upgrade
from db.models import Candidate, JobStatus
from worker import commands as enqueue
from worker.artefacts import available_ranks, read_render_record
from worker.executors import LocalExecutor
from worker.jobs import plan_job, run_chunk
from worker.runtime import get_database
from worker.settings import Settings, get_settings, use_settings

from .service_data_helpers import assert_exact_rows, pictured_job_body, store_object

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")


@pytest.fixture()
def store(tmp_path):
    url = f"sqlite:///{tmp_path / 'followups.db'}"
    upgrade(url)
    settings = Settings(
        database_url=url, redis_url=None, data_dir=tmp_path / "data", local_workers=2, retry_max=1, tail_split_min_s=0
    )
    previous = get_settings()
    use_settings(settings)  # render_job in this process reads the process settings, as a pool process does
    yield get_database(url), settings, url
    use_settings(previous)


def _members(db, job_id) -> int:
    with db.session() as s:
        gs = queries.grasp_set_id_for_job(s, job_id)
        return len(queries.grasp_set_members(s, gs)) if gs is not None else -1


def test_finalize_leaves_the_pictures_to_the_render_step(store, box_mesh):
    from worker.visual_jobs import render_job

    db, settings, url = store
    oid = store_object(db, box_mesh, mass_kg=0.1, name="box")
    job, _ = enqueue.create_job(db, pictured_job_body(oid, n=3, samples=1, chunk_size=3))
    assert plan_job(job.id, url) == {"chunks": [0]}
    out = run_chunk(job.id, 0, url)
    assert out["finalized"]
    with db.session() as s:
        assert JobStatus(queries.get_job(s, job.id).status) == JobStatus.succeeded
    n = _members(db, job.id)
    assert n >= 1
    # The job is succeeded and nothing is drawn yet: that is the next step's work.
    assert available_ranks(settings.data_dir, job.id, "glb") == set()
    assert read_render_record(settings.data_dir, job.id) is None
    record = render_job(job.id, url)
    assert record["status"] == "succeeded" and record["rendered"] == n and record["error"] is None
    assert available_ranks(settings.data_dir, job.id, "glb") == set(range(1, n + 1))
    assert available_ranks(settings.data_dir, job.id, "png") == set(range(1, n + 1))
    assert read_render_record(settings.data_dir, job.id) == record


def test_a_render_failure_is_recorded_and_the_job_stays_succeeded(store, box_mesh):
    from worker.visual_jobs import render_job

    db, settings, url = store
    oid = store_object(db, box_mesh, mass_kg=0.1, name="box")
    job, _ = enqueue.create_job(db, pictured_job_body(oid, n=2, samples=1, chunk_size=2))
    plan_job(job.id, url)
    assert run_chunk(job.id, 0, url)["finalized"]
    with db.write() as s:  # a stored pose no picture can be made of (not 4×4)
        s.execute(sa.update(Candidate).where(Candidate.job_id == job.id).values(pose=[[1.0, 0.0]]))
    record = render_job(job.id, url)
    assert record["status"] == "failed" and record["rendered"] == 0 and record["error"]
    assert read_render_record(settings.data_dir, job.id)["status"] == "failed"
    with db.session() as s:
        j = queries.get_job(s, job.id)
        assert JobStatus(j.status) == JobStatus.succeeded and j.error is None


def test_the_embedded_executor_runs_the_render_step_before_it_shuts_down(store, box_mesh):
    db, settings, url = store
    oid = store_object(db, box_mesh, mass_kg=0.1, name="box")
    ex = LocalExecutor(settings, database_url=url, n_workers=2)
    try:
        job, _ = enqueue.submit(db, ex, pictured_job_body(oid, n=4, samples=1, chunk_size=2))
        job = enqueue.wait_for_job(db, job.id, timeout_s=300, poll_s=0.1)
        assert JobStatus(job.status) == JobStatus.succeeded, job.error
    finally:
        ex.close()  # right after success, as `graspset generate` does: the queued render step still runs
    assert ex.pending() == 0
    record = read_render_record(settings.data_dir, job.id)
    assert record is not None and record["status"] == "succeeded", record
    n = _members(db, job.id)
    assert record["rendered"] == n >= 1
    assert available_ranks(settings.data_dir, job.id, "glb") == set(range(1, n + 1))


def test_an_idle_embedded_worker_takes_the_tail_of_a_running_chunk(store, box_mesh):
    """Chunks [0, 10) and [10, 12) on 2 processes: the second process is done after 2 candidates while the first has
    several left, so it splits them (tail_split_min_s = 0) instead of idling; every candidate still runs exactly once.
    (With [0, 6) and [6, 8) the first chunk's cheap candidates sometimes left only its running one and one more by
    then, which is never split.)"""
    db, settings, url = store
    oid = store_object(db, box_mesh, mass_kg=0.1, name="box")
    job, _ = enqueue.create_job(db, pictured_job_body(oid, n=12, samples=3, chunk_size=10), executor_kind="local")
    assert plan_job(job.id, url) == {"chunks": [0, 1]}  # planned without a worker count: the job's chunk size
    ex = LocalExecutor(settings, database_url=url, n_workers=2)
    try:
        ex.submit_job(job.id)  # already planned: the executor runs the two chunks
        job = enqueue.wait_for_job(db, job.id, timeout_s=600, poll_s=0.2)
    finally:
        ex.close()
    assert JobStatus(job.status) == JobStatus.succeeded, job.error
    assert_exact_rows(db, job.id)
    with db.session() as s:
        chunks = queries.list_chunks(s, job.id)
        cands = queries.list_candidates(s, job.id)
    assert job.n_chunks == len(chunks) >= 3, [(c.index, c.start, c.stop) for c in chunks]
    assert chunks[0].stop < 10  # the first chunk gave candidates away
    assert all(c.status == "succeeded" for c in chunks)
    # The slices still tile [0, 12) and each candidate was written by the worker of the chunk that holds it.
    edges = sorted((c.start, c.stop) for c in chunks)
    assert edges[0][0] == 0 and edges[-1][1] == 12 and all(a[1] == b[0] for a, b in zip(edges, edges[1:]))
    by_index = {c.index: c for c in chunks}
    for cand in cands:
        chunk = by_index[cand.chunk_index]
        assert chunk.start <= cand.index < chunk.stop
        assert cand.worker == chunk.worker


def test_graspset_generate_waits_for_the_pictures(tmp_path, mug_mesh):
    mesh = tmp_path / "mug.stl"
    mug_mesh.export(mesh)
    env = {k: v for k, v in os.environ.items() if not k.startswith("GRASPSET_")}
    env["GRASPSET_CACHE_DIR"] = str(tmp_path / "cache")
    args = ["generate", str(mesh), "--mass", "0.08", "--hand", "barrett", "--candidates", "4", "--samples", "1"]
    args += ["--seed", "5", "--workers", "2", "--rule", "DcU", "--db", f"sqlite:///{tmp_path}/gen.db", "--json"]
    out = subprocess.run(
        [sys.executable, "-m", "service", *args], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=900
    )
    assert out.returncode == 0, out.stderr[-3000:]
    result = json.loads(out.stdout)
    data_dir = tmp_path / "graspset-data"
    record = read_render_record(data_dir, result["job_id"])
    assert record is not None and record["status"] == "succeeded", out.stderr[-3000:]
    assert record["rendered"] == len(result["grasp_set"])
    assert available_ranks(data_dir, result["job_id"], "png") == set(range(1, len(result["grasp_set"]) + 1))

"""Killing work on the RQ executor (real Redis, a fresh PostgreSQL database, real ``python -m worker.rq_worker``
processes): SIGKILL the work-horse mid-chunk, and separately the whole worker (parent + horse); the job still
succeeds and every candidate has exactly one row. Cancel a running job: canceled, queue drained, workers idle.

Workers run with a 5 s heartbeat (a dead worker's chunk expires after 65 s) and a 2 s reaper period.
"""

from __future__ import annotations

import os
import signal
import time
import uuid

import pytest

from db import queries
from db.models import JobStatus
from worker import commands as enqueue

from .service_data_helpers import (
    assert_exact_rows,
    horse_pids,
    job_body,
    rq_context,
    start_worker,
    wait_for,
)

pytestmark = [pytest.mark.redis, pytest.mark.postgres]


@pytest.fixture()
def rq_setup(redis_url, pg_url, tmp_path, box_mesh):
    with rq_context(redis_url, pg_url, tmp_path, box_mesh) as ctx:
        yield ctx


def _job(db, job_id):
    with db.session() as s:
        return queries.get_job(s, job_id)


def _running_horse(proc) -> int | None:
    kids = horse_pids(proc.pid)
    return kids[0] if kids else None


def _chunk_attempts(db, job_id) -> dict[int, int]:
    with db.session() as s:
        return {c.index: c.attempts for c in queries.list_chunks(s, job_id)}


def _submit(ctx, **kw):
    job, _ = enqueue.submit(ctx["db"], ctx["ex"], job_body(ctx["oid"], **kw))
    ctx["job_ids"].append(job.id)
    return job


def _mid_chunk(ctx, job_id, workers):
    """Wait until a candidate has been written and the given workers each have a horse; returns the horse pids."""

    def ready():
        j = _job(ctx["db"], job_id)
        assert not JobStatus(j.status).is_terminal, f"job ended early: {j.status} {j.error}"
        horses = [_running_horse(p) for p in workers]
        return horses if j.candidates_done >= 1 and all(horses) else None

    return wait_for(ready, 240, poll_s=0.1, what="a chunk in progress")


def test_sigkill_the_work_horse_mid_chunk(rq_setup):
    ctx = rq_setup
    w = start_worker(ctx["env"], f"w-horse-{uuid.uuid4().hex[:4]}", ctx["logs"])
    ctx["procs"].append(w)
    job = _submit(ctx, n=4, samples=8, chunk_size=4, early=False)
    (horse,) = _mid_chunk(ctx, job.id, [w])
    done_before = _job(ctx["db"], job.id).candidates_done
    assert done_before < 4, "the chunk finished before the kill"
    os.kill(horse, signal.SIGKILL)
    job = enqueue.wait_for_job(ctx["db"], job.id, timeout_s=240)
    assert JobStatus(job.status) == JobStatus.succeeded, job.error
    assert_exact_rows(ctx["db"], job.id)
    assert _chunk_attempts(ctx["db"], job.id)[0] >= 2  # the killed chunk really ran again
    assert w.poll() is None  # the worker itself survived
    _assert_same_as_in_process(ctx["db"], job.id)


_FRESH_EVALUATION = """
import json, sys
import numpy as np
from sim.evaluation import candidate_rng
from sim.grasp import Grasp
from sim.hands import get_hand
from sim.methods import evaluate_candidate
from worker.sim_inputs import evaluation_policy as _policy, load_object_model, trial_settings as _trial_settings
from worker.runtime import get_database
from worker.settings import Settings
from db import queries

job_id, database_url, index = sys.argv[1], sys.argv[2], int(sys.argv[3])
db = get_database(database_url)
with db.session() as s:
    job = queries.get_job(s, job_id)
    cand = next(c for c in queries.list_candidates(s, job_id) if c.index == index)
    obj_row = queries.get_object(s, job.object_id)
    pose, joints, seed, settings = cand.pose, cand.joints, job.seed, dict(job.settings)
obj = load_object_model(obj_row, Settings())
scores = evaluate_candidate(obj, get_hand("barrett"), Grasp(pose=np.asarray(pose), joints=joints),
                            settings=_trial_settings(settings), policy=_policy(settings, True),
                            rng=candidate_rng(seed, index)).to_json()
print(json.dumps({k: scores.get(k) for k in ("db", "dbu", "dc", "dcu", "da", "sa", "trials_run")}))
"""


def _assert_same_as_in_process(db, job_id):
    """The stored scores of the best candidate (largest DcU) equal a fresh evaluation with candidate_rng(seed, i) in a
    new process: a killed-and-retried, distributed run gives bit-identical numbers."""
    import json
    import subprocess
    import sys

    with db.session() as s:
        cand = max(queries.list_candidates(s, job_id), key=lambda c: c.dcu if c.dcu is not None else -1.0)
        stored = {k: getattr(cand, k) for k in ("db", "dbu", "dc", "dcu", "da", "sa", "trials_run")}
        index = cand.index
    url = db.engine.url.render_as_string(hide_password=False)
    out = subprocess.run(
        [sys.executable, "-c", _FRESH_EVALUATION, job_id, url, str(index)],
        check=True,
        capture_output=True,
        text=True,
        cwd=os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))),
        timeout=300,
    )
    fresh = json.loads(out.stdout.strip().splitlines()[-1])
    for k, v in stored.items():
        assert fresh[k] == v, (k, fresh, stored)


def test_sigkill_the_whole_worker_mid_chunk(rq_setup):
    ctx = rq_setup
    w1 = start_worker(ctx["env"], f"w-a-{uuid.uuid4().hex[:4]}", ctx["logs"])
    w2 = start_worker(ctx["env"], f"w-b-{uuid.uuid4().hex[:4]}", ctx["logs"])
    ctx["procs"] += [w1, w2]
    job = _submit(ctx, n=4, samples=8, chunk_size=2, early=False)
    horse1, _ = _mid_chunk(ctx, job.id, [w1, w2])
    t_kill = time.monotonic()
    os.kill(w1.pid, signal.SIGKILL)  # the node dies: parent and horse (its own process group) together
    os.kill(horse1, signal.SIGKILL)
    w1.wait(timeout=10)
    job = enqueue.wait_for_job(ctx["db"], job.id, timeout_s=240)
    recovered_s = time.monotonic() - t_kill
    assert JobStatus(job.status) == JobStatus.succeeded, job.error
    assert_exact_rows(ctx["db"], job.id)
    assert max(_chunk_attempts(ctx["db"], job.id).values()) >= 2
    assert recovered_s < 180, f"recovery took {recovered_s:.0f} s"
    print(f"whole-worker kill: job finished {recovered_s:.1f} s after the kill")


def test_cancel_a_running_job_frees_the_workers(rq_setup):
    from rq.registry import StartedJobRegistry

    ctx = rq_setup
    w = start_worker(ctx["env"], f"w-cancel-{uuid.uuid4().hex[:4]}", ctx["logs"])
    ctx["procs"].append(w)
    job = _submit(ctx, n=12, samples=4, chunk_size=2, early=False)
    _mid_chunk(ctx, job.id, [w])
    out = enqueue.cancel(ctx["db"], ctx["ex"], job.id)
    assert JobStatus(out.status) == JobStatus.canceled
    t0 = time.monotonic()
    registry = StartedJobRegistry(queue=ctx["ex"].queue)
    wait_for(
        lambda: registry.get_job_count(cleanup=False) == 0 and ctx["ex"].queue.count == 0,
        60,
        what="the worker to go idle",
    )
    freed_s = time.monotonic() - t0
    with ctx["db"].session() as s:
        chunks = queries.chunk_status_counts(s, job.id)
        j = queries.get_job(s, job.id)
    assert JobStatus(j.status) == JobStatus.canceled
    assert j.candidates_done < j.candidates_planned
    assert chunks.get("running", 0) == 0 and chunks.get("queued", 0) == 0
    assert freed_s < 30
    print(f"cancel: worker idle {freed_s:.1f} s after the cancel")

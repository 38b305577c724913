"""Soak (issue 10, ``-m slow``): 100 small jobs on 2 real workers while work-horses are SIGKILLed at random.
Expect 0 lost, 0 duplicated, 0 hung (every job terminal in time, no horse alive past its chunk's normal duration —
the fork/lock deadlock of the old reaper thread showed up as a horse stuck for hours)."""

from __future__ import annotations

import json
import os
import random
import signal
import time
import uuid

import pytest

from db.migrate import upgrade
from db.models import JobStatus
from worker import commands as enqueue
from worker.executors import RQExecutor
from worker.runtime import get_database
from worker.settings import Settings

from .fault_helpers import row_report
from .service_data_helpers import (
    delete_queue_keys,
    horse_pids,
    job_body,
    start_worker,
    stop_workers,
    store_object,
    worker_env,
)

pytestmark = [pytest.mark.slow, pytest.mark.redis, pytest.mark.postgres]
N_JOBS = int(os.environ.get("GRASPSET_SOAK_JOBS", "100"))
HUNG_HORSE_S = 90.0  # a 1-candidate chunk with 2 samples takes ~1 s; a horse older than this is hung


def test_soak_random_horse_kills(redis_url, pg_url, box_mesh, tmp_path):
    upgrade(pg_url)
    queue = f"gs-soak-{uuid.uuid4().hex[:8]}"
    settings = Settings(database_url=pg_url, redis_url=redis_url, queue_name=queue, retry_max=10)
    db = get_database(pg_url)
    ex = RQExecutor(settings)
    oid = store_object(db, box_mesh, mass_kg=0.1, name="box")
    env = worker_env(
        redis_url,
        pg_url,
        queue,
        os.path.expanduser("~/.cache/graspset"),
        GRASPSET_RETRY_MAX="10",
        GRASPSET_CRASH_RETRY_BASE_S="0.2",
        GRASPSET_CRASH_RETRY_CAP_S="2",
    )
    workers = [start_worker(env, f"w-soak{i}-{uuid.uuid4().hex[:4]}", tmp_path) for i in range(2)]
    rng = random.Random(20261216)
    ids: list[str] = []
    kills = 0
    horse_seen: dict[int, float] = {}
    oldest_horse = 0.0
    t0 = time.monotonic()
    try:
        for i in range(N_JOBS):
            job, _ = enqueue.submit(db, ex, job_body(oid, n=2, samples=2, chunk_size=1, early=False, seed=i + 1))
            ids.append(job.id)
        deadline = t0 + 60 + 12 * N_JOBS
        next_kill = time.monotonic() + rng.uniform(1, 4)
        while time.monotonic() < deadline:
            now = time.monotonic()
            horses = [h for w in workers for h in horse_pids(w.pid)]
            for h in horses:
                horse_seen.setdefault(h, now)
                oldest_horse = max(oldest_horse, now - horse_seen[h])
            if now >= next_kill and horses:
                try:
                    os.kill(rng.choice(horses), signal.SIGKILL)
                    kills += 1
                except ProcessLookupError:
                    pass
                next_kill = now + rng.uniform(1, 4)
            with db.session() as s:
                import sqlalchemy as sa

                from db.models import Job

                open_jobs = s.scalar(
                    sa.select(sa.func.count())
                    .select_from(Job)
                    .where(Job.id.in_(ids), Job.status.in_([JobStatus.queued, JobStatus.running]))
                )
            if open_jobs == 0:
                break
            time.sleep(0.2)
        elapsed = time.monotonic() - t0
        report = row_report(db, ids)
        hung = report["lost"]  # still open at the deadline (or succeeded with holes)
        line = {
            "fault": f"soak: {N_JOBS} jobs, 2 workers, random horse SIGKILLs",
            **report,
            "horse_kills": kills,
            "hung": hung,
            "oldest_horse_s": round(oldest_horse, 1),
            "elapsed_s": round(elapsed, 1),
            "workers_survived": sum(w.poll() is None for w in workers),
        }
        print("FAULT", json.dumps(line))
        root = os.path.join(
            os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))), "test-artifacts"
        )
        os.makedirs(root, exist_ok=True)
        with open(os.path.join(root, "fault_table.jsonl"), "a") as f:
            f.write(json.dumps(line) + "\n")
        assert report["lost"] == 0 and report["duplicated"] == 0 and report["failed"] == 0, line
        assert report["succeeded"] == N_JOBS
        assert oldest_horse < HUNG_HORSE_S, line
        assert kills >= 10, "the soak must really kill horses"
        assert all(w.poll() is None for w in workers)
    finally:
        stop_workers(workers)
        delete_queue_keys(redis_url, queue, ids)
        ex.close()

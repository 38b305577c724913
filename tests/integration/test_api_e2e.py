"""REST end to end on PostgreSQL + Redis with real `graspset worker` subprocesses: upload a generated mug, submit a
small job, poll it to success, fetch the grasp set (JSON and CSV) and the planner query, and count the rows.

The default test is as small as the physics allows (a whole dynamic trial costs seconds here); the job of the issue
(30 candidates × 20 samples, 2 workers) is the `slow` variant.
"""

from __future__ import annotations

import csv
import io
import os
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest
import sqlalchemy as sa
from fastapi.testclient import TestClient

from db.models import Candidate, GraspSetMember, Job, Trial
from service.app import create_app
from worker.settings import Settings

from .service_data_helpers import stop_workers

pytestmark = [pytest.mark.redis, pytest.mark.postgres]
ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture()
def stack(postgres_url, redis_url, tmp_path):
    """The API app (RQ executor) plus a way to start worker subprocesses on a queue of our own."""
    from redis import Redis

    queue_name = f"graspset-e2e-{uuid.uuid4().hex[:8]}"
    settings = Settings(
        database_url=postgres_url, redis_url=redis_url, queue_name=queue_name, cache_dir=tmp_path / "cache"
    )
    procs: list[subprocess.Popen] = []

    def start_worker(i: int) -> subprocess.Popen:
        env = {k: v for k, v in os.environ.items() if not k.startswith("GRASPSET_")}
        env.update(GRASPSET_QUEUE_NAME=queue_name, GRASPSET_CACHE_DIR=str(tmp_path / "cache"))
        log = open(tmp_path / f"worker-{i}.log", "wb")
        # The stores on the command line: the flags must reach the work-horses too.
        p = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "service",
                "worker",
                "--name",
                f"e2e-{queue_name}-{i}",
                "--db",
                postgres_url,
                "--redis",
                redis_url,
            ],
            cwd=tmp_path,
            env=env,
            stdout=log,
            stderr=subprocess.STDOUT,
        )
        procs.append(p)
        return p

    app = create_app(settings, dashboard=False)
    with TestClient(app) as client:
        yield client, app, start_worker, tmp_path
        with app.state.db.session() as s:  # this session's fresh database: every job in it is ours
            job_ids = s.scalars(sa.select(Job.id)).all()
    stop_workers(procs)
    conn = Redis.from_url(redis_url)
    for key in conn.scan_iter(f"rq:*{queue_name}*"):
        conn.delete(key)
    for job_id in job_ids:
        for key in conn.scan_iter(f"rq:*gs-{job_id}-*"):
            conn.delete(key)
    conn.close()


def _upload_mug(client, mug_mesh) -> int:
    buf = io.BytesIO()
    mug_mesh.export(buf, file_type="stl")
    # A new object for every call (identity is mesh + physical properties) with the same geometry, so the seeded
    # candidates are the same every run: 80 g plus at most 1 µg.
    mass_kg = 0.08 + 1e-9 * (uuid.uuid4().int % 1000)
    r = client.post(
        "/v1/objects",
        files={"file": ("mug.stl", buf.getvalue())},
        data={"units": "m", "mass_kg": f"{mass_kg:.12f}", "name": "mug"},
    )
    assert r.status_code == 201, r.text
    return r.json()["id"]


def _run_job(
    client, app, start_worker, tmp_path, mug_mesh, *, n_candidates, n_samples, n_workers, chunk_size, timeout_s
):
    oid = _upload_mug(client, mug_mesh)
    for i in range(n_workers):
        start_worker(i)
    body = {
        "object_id": oid,
        "hand": "barrett",
        "sampling": {
            "n_candidates": n_candidates,
            "seed": 3,
        },  # seed 3: both of the 2-candidate job pass the pre-filter
        "uncertainty": {"n_samples": n_samples},
        "chunk_size": chunk_size,
    }
    r = client.post("/v1/jobs", json=body, headers={"Idempotency-Key": f"e2e-{uuid.uuid4().hex}"})
    assert r.status_code == 202, r.text
    location = r.headers["location"]
    deadline = time.monotonic() + timeout_s
    seen = set()
    while True:
        job = client.get(location).json()
        seen.add(job["status"])
        if job["status"] in ("succeeded", "failed", "canceled") or time.monotonic() > deadline:
            break
        time.sleep(1.0)
    logs = "\n".join(p.read_text()[-2000:] for p in tmp_path.glob("worker-*.log"))
    assert job["status"] == "succeeded", (job, logs)
    assert seen <= {"queued", "running", "succeeded"}
    return oid, job


def _check_results(client, app, oid, job, n_candidates, n_samples):
    counts = job["counts"]
    assert counts["candidates_planned"] == counts["candidates_done"] == n_candidates
    assert (
        counts["stopped_prefilter"]
        + counts["stopped_nominal"]
        + counts["stopped_stage2"]
        + counts["ran_full"]
        + counts["candidates_failed"]
    ) == n_candidates
    # a candidate the pre-filter drops runs no trial
    assert (
        n_candidates - counts["stopped_prefilter"]
        <= job["trials_done"]
        <= job["trials_planned"]
        == n_candidates * (1 + n_samples)
    )
    assert job["trials_per_s"] > 0 and job["eta_s"] == 0.0

    gs = client.get(f"/v1/grasp-sets/{job['grasp_set_id']}").json()
    assert gs["job_id"] == job["id"] and gs["hand"] == "barrett" and gs["rule"]["rule"] == "DcU|DbU>=0.9"
    assert len(gs["grasps"]) == gs["n_members"] <= 30
    for g in gs["grasps"]:  # the default rule: every member has DbU ≥ 0.9, ordered by DcU
        assert g["scores"]["dbu"] >= 0.9
    dcus = [g["scores"]["dcu"] for g in gs["grasps"]]
    assert dcus == sorted(dcus, reverse=True)
    rows = list(csv.DictReader(io.StringIO(client.get(f"/v1/grasp-sets/{gs['id']}", params={"format": "csv"}).text)))
    assert len(rows) == len(gs["grasps"])

    planner = client.get(f"/v1/objects/{oid}/grasps", params={"hand": "barrett", "order_by": "db", "limit": 50}).json()
    assert planner["count"] == len(planner["data"]) <= n_candidates
    assert all(g["job_id"] == job["id"] for g in planner["data"])

    # Count rows: one candidate per index, no duplicate trials, members point at this job's candidates.
    with app.state.db.session() as s:
        idx = s.scalars(sa.select(Candidate.index).where(Candidate.job_id == job["id"])).all()
        assert sorted(idx) == list(range(n_candidates))
        n_trials = s.scalar(
            sa.select(sa.func.count()).select_from(Trial).join(Candidate).where(Candidate.job_id == job["id"])
        )
        assert n_trials <= job["trials_done"]
        n_members = s.scalar(
            sa.select(sa.func.count()).select_from(GraspSetMember).where(GraspSetMember.grasp_set_id == gs["id"])
        )
        assert n_members == gs["n_members"]


def test_rest_end_to_end_pg_redis_small(stack, mug_mesh):
    client, app, start_worker, tmp_path = stack
    oid, job = _run_job(
        client,
        app,
        start_worker,
        tmp_path,
        mug_mesh,
        n_candidates=2,
        n_samples=2,
        n_workers=1,
        chunk_size=1,
        timeout_s=420,
    )
    _check_results(client, app, oid, job, 2, 2)


@pytest.mark.slow
def test_rest_end_to_end_pg_redis_30x20(stack, mug_mesh):
    client, app, start_worker, tmp_path = stack
    oid, job = _run_job(
        client,
        app,
        start_worker,
        tmp_path,
        mug_mesh,
        n_candidates=30,
        n_samples=20,
        n_workers=2,
        chunk_size=5,
        timeout_s=3600,
    )
    _check_results(client, app, oid, job, 30, 20)

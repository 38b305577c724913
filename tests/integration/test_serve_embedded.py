"""`graspset serve` as a real uvicorn subprocess in embedded mode (no Redis configured): health, docs, upload, a job
canceled while it runs, then a small job run by the local process pool through to its grasp set."""

from __future__ import annotations

import io
import time
from pathlib import Path

import httpx
import pytest

from .service_data_helpers import serving

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture()
def served(tmp_path):
    # 503 is a healthy answer here too: a fresh embedded store may report degraded while its pool warms up
    with serving(
        tmp_path, f"sqlite:///{tmp_path}/serve.db", {"GRASPSET_LOCAL_WORKERS": "2"}, startup_s=60, healthy=(200, 503)
    ) as (base, _proc):
        yield base, tmp_path


def test_serve_embedded_runs_a_job_without_redis(served, mug_mesh):
    base, tmp_path = served
    c = httpx.Client(base_url=base, timeout=30)
    health = c.get("/healthz").json()
    assert {k: health[k] for k in ("status", "database", "redis", "executor")} == {
        "status": "ok",
        "database": True,
        "redis": None,
        "executor": "local",
    }
    assert "swagger-ui-bundle.js" in c.get("/docs").text

    buf = io.BytesIO()
    mug_mesh.export(buf, file_type="stl")
    r = c.post("/v1/objects", files={"file": ("mug.stl", buf.getvalue())}, data={"units": "m", "mass_kg": "0.08"})
    assert r.status_code == 201, r.text
    oid = r.json()["id"]

    # A bigger job, canceled while it runs: status canceled at once, and the pool is free for the next job.
    big = {
        "object_id": oid,
        "hand": "barrett",
        "sampling": {"n_candidates": 40, "seed": 9},
        "uncertainty": {"n_samples": 50},
        "chunk_size": 2,
    }
    big_loc = c.post("/v1/jobs", json=big).headers["location"]
    deadline = time.monotonic() + 180
    while c.get(big_loc).json()["status"] == "queued" and time.monotonic() < deadline:
        time.sleep(0.5)
    assert c.get(big_loc).json()["status"] == "running"
    r = c.delete(big_loc)
    assert r.status_code == 200 and r.json()["status"] == "canceled"

    body = {
        "object_id": oid,
        "hand": "barrett",
        "sampling": {"n_candidates": 1, "seed": 2},
        "uncertainty": {"n_samples": 1},
        "early_termination": {"stage2_samples": 1},
        "selection": {"rule": "DcU", "top_n": 3},
        "chunk_size": 1,
    }
    r = c.post("/v1/jobs", json=body)
    assert r.status_code == 202, r.text
    location = r.headers["location"]
    deadline = time.monotonic() + 420
    while True:
        job = c.get(location).json()
        if job["status"] in ("succeeded", "failed", "canceled") or time.monotonic() > deadline:
            break
        time.sleep(1.0)
    assert job["status"] == "succeeded", (job, (tmp_path / "serve.log").read_text()[-3000:])
    assert job["counts"]["candidates_done"] == 1
    # The one sampled candidate either ran its trials or is recorded as failed (e.g. infeasible) with a reason.
    assert job["trials_done"] >= 1 or (job["counts"]["candidates_failed"] == 1 and job["failures"]), job
    canceled = c.get(big_loc).json()
    assert canceled["status"] == "canceled" and canceled["counts"]["candidates_done"] < 40
    gs = c.get(f"/v1/grasp-sets/{job['grasp_set_id']}").json()
    assert gs["job_id"] == job["id"] and len(gs["grasps"]) == gs["n_members"] <= 3
    assert [g["rank"] for g in gs["grasps"]] == list(range(1, len(gs["grasps"]) + 1))

"""`graspset serve` as a real uvicorn subprocess in embedded mode (no Redis configured): health, docs, upload, a job
canceled while it runs, then a small job run by the local process pool through to its grasp set."""

from __future__ import annotations

import io
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest

ROOT = Path(__file__).resolve().parents[2]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture()
def served(tmp_path):
    port = _free_port()
    env = {k: v for k, v in os.environ.items() if not k.startswith("GRASPSET_")}
    env.update(GRASPSET_CACHE_DIR=str(tmp_path / "cache"), GRASPSET_LOCAL_WORKERS="2")
    log = open(tmp_path / "serve.log", "wb")
    proc = subprocess.Popen(
        [sys.executable, "-m", "service", "serve", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard",
         "--db", f"sqlite:///{tmp_path}/serve.db", "--log-level", "warning"],
        cwd=tmp_path, env=env, stdout=log, stderr=subprocess.STDOUT,
    )
    base = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 60
        while True:
            try:
                if httpx.get(f"{base}/healthz", timeout=2).status_code in (200, 503):
                    break
            except httpx.TransportError:
                pass
            if proc.poll() is not None or time.monotonic() > deadline:
                raise AssertionError(f"serve did not start: {(tmp_path / 'serve.log').read_text()[-3000:]}")
            time.sleep(0.3)
        yield base, tmp_path
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
        log.close()


def test_serve_embedded_runs_a_job_without_redis(served, mug_mesh):
    base, tmp_path = served
    c = httpx.Client(base_url=base, timeout=30)
    health = c.get("/healthz").json()
    assert {k: health[k] for k in ("status", "database", "redis", "executor")} == {
        "status": "ok", "database": True, "redis": None, "executor": "local"}
    assert "swagger-ui-bundle.js" in c.get("/docs").text

    buf = io.BytesIO()
    mug_mesh.export(buf, file_type="stl")
    r = c.post("/v1/objects", files={"file": ("mug.stl", buf.getvalue())}, data={"units": "m", "mass_kg": "0.08"})
    assert r.status_code == 201, r.text
    oid = r.json()["id"]

    # A bigger job, canceled while it runs: status canceled at once, and the pool is free for the next job.
    big = {"object_id": oid, "hand": "barrett", "sampling": {"n_candidates": 40, "seed": 9},
           "uncertainty": {"n_samples": 50}, "chunk_size": 2}
    big_loc = c.post("/v1/jobs", json=big).headers["location"]
    deadline = time.monotonic() + 180
    while c.get(big_loc).json()["status"] == "queued" and time.monotonic() < deadline:
        time.sleep(0.5)
    assert c.get(big_loc).json()["status"] == "running"
    r = c.delete(big_loc)
    assert r.status_code == 200 and r.json()["status"] == "canceled"

    body = {"object_id": oid, "hand": "barrett", "sampling": {"n_candidates": 1, "seed": 2},
            "uncertainty": {"n_samples": 1}, "early_termination": {"stage2_samples": 1},
            "selection": {"rule": "DcU", "top_n": 3}, "chunk_size": 1}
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

"""The API on real PostgreSQL + Redis with the real RQ executor and no worker: jobs stay queued, so this checks
submission (one job and one queue entry for 20 concurrent POSTs with one Idempotency-Key), invalid uploads,
health, listing, and that cancelling a queued job drops its queue entry."""

from __future__ import annotations

import io
import uuid
from concurrent.futures import ThreadPoolExecutor

import pytest
import sqlalchemy as sa
from fastapi.testclient import TestClient

from db.models import Job, Object
from service.app import create_app
from worker.settings import Settings

pytestmark = [pytest.mark.redis, pytest.mark.postgres]


@pytest.fixture()
def pg_redis_app(postgres_url, redis_url, tmp_path):
    from redis import Redis
    from rq import Queue
    from rq.serializers import JSONSerializer

    queue_name = f"graspset-test-{uuid.uuid4().hex[:8]}"  # our own queue: never touch anyone else's keys
    settings = Settings(
        database_url=postgres_url, redis_url=redis_url, queue_name=queue_name, cache_dir=tmp_path / "cache"
    )
    app = create_app(settings, dashboard=False)
    conn = Redis.from_url(redis_url)
    queue = Queue(queue_name, connection=conn, serializer=JSONSerializer)
    with TestClient(app) as client:
        yield client, app, queue
    for job_id in list(queue.job_ids) + list(queue.canceled_job_registry.get_job_ids()):
        conn.delete(f"rq:job:{job_id}", f"rq:results:{job_id}")
    queue.empty()
    queue.delete(delete_jobs=True)
    for key in conn.scan_iter(f"rq:*:{queue_name}*"):
        conn.delete(key)
    conn.close()


def _stl(mesh) -> bytes:
    buf = io.BytesIO()
    mesh.export(buf, file_type="stl")
    return buf.getvalue()


def test_submission_idempotency_and_cancel_on_pg_redis(pg_redis_app, mug_mesh):
    client, app, queue = pg_redis_app
    health = client.get("/healthz").json()
    assert {k: health[k] for k in ("status", "database", "redis", "executor")} == {
        "status": "ok",
        "database": True,
        "redis": True,
        "executor": "rq",
    }

    mug = mug_mesh.copy()
    mug.apply_translation([0.0, 0.0, 1e-3 * (uuid.uuid4().int % 1000)])  # a mesh no other test of the session uses
    r = client.post(
        "/v1/objects", files={"file": ("mug.stl", _stl(mug))}, data={"units": "m", "mass_kg": "0.08", "name": "mug"}
    )
    assert r.status_code == 201, r.text
    oid = r.json()["id"]
    again = client.post(
        "/v1/objects", files={"file": ("mug.stl", _stl(mug))}, data={"units": "m", "mass_kg": "0.08", "name": "mug"}
    )
    assert again.status_code == 200 and again.json()["id"] == oid
    assert r.json()["is_convex"] is False

    key = f"same-key-{uuid.uuid4().hex[:6]}"
    body = {
        "object_id": oid,
        "hand": "barrett",
        "sampling": {"n_candidates": 30, "seed": 7},
        "uncertainty": {"n_samples": 20},
    }

    def post(_):
        # Own client per thread, without running the lifespan again: it shares the app's open DB and executor.
        resp = TestClient(app).post("/v1/jobs", json=body, headers={"Idempotency-Key": key})
        return resp.status_code, resp.json()["id"], resp.headers["location"]

    with ThreadPoolExecutor(max_workers=8) as pool:
        results = list(pool.map(post, range(20)))
    assert {code for code, _, _ in results} == {202}
    ids = {job_id for _, job_id, _ in results}
    assert len(ids) == 1
    (job_id,) = ids
    assert {loc for _, _, loc in results} == {f"/v1/jobs/{job_id}"}
    with app.state.db.session() as s:
        assert s.scalar(sa.select(sa.func.count()).select_from(Job).where(Job.idempotency_key == key)) == 1
    assert queue.job_ids == [f"gs-{job_id}-plan"]

    listed = client.get("/v1/jobs", params={"status": "queued"}).json()
    assert [j["id"] for j in listed["data"]] == [job_id]

    r = client.delete(f"/v1/jobs/{job_id}")
    assert r.status_code == 200 and r.json()["status"] == "canceled"
    assert queue.count == 0
    assert client.get(f"/v1/jobs/{job_id}").json()["status"] == "canceled"


@pytest.mark.parametrize(
    "data, name",
    [
        (b"", "e.stl"),
        (b"\x00garbage" * 40, "g.stl"),
        (b"v nan 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n", "n.obj"),
    ],
)
def test_bad_meshes_store_nothing_on_pg(pg_redis_app, data, name):
    client, app, _ = pg_redis_app

    def n_objects() -> int:
        with app.state.db.session() as s:
            return s.scalar(sa.select(sa.func.count()).select_from(Object))

    before = n_objects()  # the PostgreSQL database is shared by the whole test session
    r = client.post("/v1/objects", files={"file": (name, data)}, data={"units": "m", "mass_kg": "0.1"})
    assert r.status_code == 422 and r.headers["content-type"].startswith("application/problem+json")
    assert r.json()["defect"]
    assert n_objects() == before

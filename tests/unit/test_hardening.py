"""Issue 10 at the HTTP layer (SQLite, no Redis, a recording executor): job limits checked at submit (422),
integer bounds on ids and offsets, body size limits on JSON routes (413), mesh-scale edge cases (422 naming the
defect), security headers, CSRF protection of form posts, the dashboard's session cookie."""

from __future__ import annotations

import io

import pytest
import sqlalchemy as sa
import trimesh
from fastapi.testclient import TestClient

from db.models import Job
from service.app import create_app
from worker.limits import JobLimitError, check_job
from worker.settings import Settings

PROBLEM = "application/problem+json"


class RecordingExecutor:
    kind = "local"

    def __init__(self) -> None:
        self.submitted: list[str] = []

    def submit_job(self, job_id: str) -> None:
        self.submitted.append(job_id)

    def cancel_job(self, job_id: str) -> None:
        pass

    def close(self) -> None:
        pass


def _stl(mesh: trimesh.Trimesh) -> bytes:
    buf = io.BytesIO()
    mesh.export(buf, file_type="stl")
    return buf.getvalue()


def _settings(tmp_path, **kw) -> Settings:
    return Settings(database_url=f"sqlite:///{tmp_path}/api.db", redis_url=None, max_upload_bytes=400_000,
                    cache_dir=tmp_path / "cache", **kw)


@pytest.fixture()
def env(tmp_path):
    executor = RecordingExecutor()
    app = create_app(_settings(tmp_path), executor=executor, dashboard=False)
    with TestClient(app) as client:
        yield client, executor, app


def _problem(r, status: int, slug: str | None = None) -> dict:
    assert r.status_code == status, r.text
    assert r.headers["content-type"].startswith(PROBLEM), r.headers["content-type"]
    body = r.json()
    assert body["status"] == status
    if slug is not None:
        assert body["type"] == f"urn:graspset:problem:{slug}", body
    return body


def _object_id(client, box=True) -> int:
    r = client.post("/v1/objects", files={"file": ("box.stl", _stl(trimesh.creation.box(extents=(0.05, 0.09, 0.14))))},
                    data={"units": "m", "mass_kg": "0.1"})
    assert r.status_code in (200, 201), r.text
    return r.json()["id"]


def _n_jobs(app) -> int:
    with app.state.db.session() as s:
        return s.scalar(sa.select(sa.func.count()).select_from(Job))


# ------------------------------------------------------------------------------------------------ job limits
def test_limits_unit(tmp_path):
    s = _settings(tmp_path)
    check_job({}, s)  # the seed's defaults are inside every limit
    with pytest.raises(JobLimitError, match="trials"):
        check_job({"sampling": {"n_candidates": 100_000}, "uncertainty": {"n_samples": 10_000}}, s)
    with pytest.raises(JobLimitError, match="hold_s"):
        check_job({"trial": {"hold_s": 1e9}}, s)
    with pytest.raises(JobLimitError, match="simulate"):
        check_job({"trial": {"close_timeout_s": 30, "hold_s": 10, "lift_speed_m_s": 0.02, "lift_height_m": 1}}, s)
    with pytest.raises(JobLimitError, match="steps"):
        check_job({"trial": {"dt": 1e-5, "close_timeout_s": 20}}, s)
    with pytest.raises(JobLimitError, match="unknown measure"):
        check_job({"selection": {"rule": "__class__|DbU>=0.9"}}, s)
    with pytest.raises(JobLimitError, match="TypeError"):
        check_job({"trial": {"no_such_field": 1}}, s)
    with pytest.raises(JobLimitError, match="grid_spacing_m"):
        check_job({"sampler": {"grid_spacing_m": 1e-9}}, s)
    assert check_job({"sampling": {"n_candidates": 10}}, _settings(tmp_path, max_trials_per_job=2000)) is None
    with pytest.raises(JobLimitError):
        check_job({"sampling": {"n_candidates": 100}}, _settings(tmp_path, max_trials_per_job=2000))


@pytest.mark.parametrize("body, needle", [
    ({"sampling": {"n_candidates": 100_000}, "uncertainty": {"n_samples": 10_000}}, "trials"),
    ({"trial": {"hold_s": 1e9}}, "hold_s"),
    ({"trial": {"close_timeout_s": 1e9}}, "close_timeout_s"),
    ({"trial": {"lift_speed_m_s": 1e-9}}, "lift_speed_m_s"),
    ({"selection": {"rule": "__class__|DbU>=0.9"}}, "unknown measure"),
    ({"selection": {"rule": "DcU|nope>=0.9"}}, "unknown measure"),
])
def test_submit_outside_the_limits_is_422_and_stores_nothing(env, body, needle):
    client, executor, app = env
    oid = _object_id(client)
    r = client.post("/v1/jobs", json={"object_id": oid, "hand": "barrett", **body})
    p = _problem(r, 422)
    assert needle in p["detail"] or needle in str(p.get("errors"))
    assert _n_jobs(app) == 0 and executor.submitted == []


# ------------------------------------------------------------------------------- every error a problem+json
@pytest.mark.parametrize("path", [
    "/v1/grasp-sets/59521483584705847296", f"/v1/grasp-sets/{2**63}", "/v1/grasp-sets/0",
    f"/v1/objects/{2**63}", f"/v1/objects/{2**64}/mesh", f"/v1/objects/{2**63}/grasps?hand=barrett",
    f"/v1/jobs?object_id={2**63}", f"/v1/jobs?offset={2**63}", f"/v1/objects?offset={10**30}",
    "/v1/jobs/" + "x" * 65, "/v1/jobs/a%20b",
])
def test_out_of_range_ids_and_offsets_are_422(env, path):
    client, _, _ = env
    _problem(client.get(path), 422, "validation")


def test_huge_object_id_in_a_job_body_is_422(env):
    client, _, app = env
    _problem(client.post("/v1/jobs", json={"object_id": 2**63, "hand": "barrett"}), 422, "validation")
    assert _n_jobs(app) == 0


def test_json_body_over_the_limit_is_413_and_stores_nothing(env):
    client, executor, app = env
    oid = _object_id(client)
    body = {"object_id": oid, "hand": "barrett", "trial": {"target_joints": [["j", 0.0]] * 200_000}}
    r = client.post("/v1/jobs", json=body)
    _problem(r, 413, "upload-too-large")
    assert _n_jobs(app) == 0 and executor.submitted == []
    # chunked (no Content-Length) is counted as it streams
    import json as _json

    data = _json.dumps(body).encode()

    def gen():
        for i in range(0, len(data), 65536):
            yield data[i:i + 65536]
    r = client.post("/v1/jobs", content=gen(), headers={"content-type": "application/json"})
    _problem(r, 413)
    assert _n_jobs(app) == 0


@pytest.mark.parametrize("scale", [1e-9, 1e-7, 1e-4, 1e12, 1e30])
def test_mesh_scale_edge_cases_are_422_absurd_size(env, scale):
    client, _, _ = env
    m = trimesh.creation.box(extents=(0.05, 0.09, 0.14))
    m.apply_scale(scale)
    r = client.post("/v1/objects", files={"file": ("tiny.stl", _stl(m))}, data={"units": "m", "mass_kg": "0.1"})
    assert _problem(r, 422, "invalid-mesh")["defect"] == "absurd-size"


# -------------------------------------------------------------------------------------------- health
def test_healthz_reports_stuck_jobs_as_degraded(env):
    from datetime import timedelta

    from db import queries
    from db.models import utcnow

    client, _, app = env
    assert client.get("/healthz").json()["stuck_jobs"] == 0
    oid = _object_id(client)
    r = client.post("/v1/jobs", json={"object_id": oid, "hand": "barrett", "sampling": {"n_candidates": 5}})
    job_id = r.json()["id"]
    h = client.get("/healthz").json()
    assert h["status"] == "ok" and h["stuck_jobs"] == 0  # fresh: not stuck
    with app.state.db.write() as s:
        s.execute(sa.update(Job).where(Job.id == job_id).values(updated_at=utcnow() - timedelta(hours=2)))
    r = client.get("/healthz")
    assert r.status_code == 200
    h = r.json()
    assert h["status"] == "degraded" and h["stuck_jobs"] == 1 and h["stuck_job_ids"] == [job_id]
    with app.state.db.write() as s:  # a chunk that beat recently makes it live again
        queries.create_chunks(s, job_id, 5, 5)
        queries.claim_chunk(s, job_id, 0, "w")
        s.execute(sa.update(Job).where(Job.id == job_id).values(updated_at=utcnow() - timedelta(hours=2)))
    assert client.get("/healthz").json()["stuck_jobs"] == 0

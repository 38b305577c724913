"""Issue 10 at the HTTP layer (SQLite, no Redis, a recording executor): job limits checked at submit (422),
integer bounds on ids and offsets, body size limits on JSON routes (413), mesh-scale edge cases (422 naming the
defect), security headers, CSRF protection of form posts, the dashboard's session cookie."""

from __future__ import annotations

import pytest
import sqlalchemy as sa
import trimesh
from fastapi.testclient import TestClient

from db.models import Job
from service.app import create_app
from worker.limits import JobLimitError, check_job
from worker.settings import Settings

from .test_api_surface import RecordingExecutor, _stl

PROBLEM = "application/problem+json"


def _settings(tmp_path, **kw) -> Settings:
    return Settings(
        database_url=f"sqlite:///{tmp_path}/api.db",
        redis_url=None,
        max_upload_bytes=400_000,
        cache_dir=tmp_path / "cache",
        **kw,
    )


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
    r = client.post(
        "/v1/objects",
        files={"file": ("box.stl", _stl(trimesh.creation.box(extents=(0.05, 0.09, 0.14))))},
        data={"units": "m", "mass_kg": "0.1"},
    )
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
    with pytest.raises(JobLimitError, match="breakaway_hold_s"):
        check_job({"trial": {"breakaway_hold_s": 60.0}}, s)
    with pytest.raises(JobLimitError, match="torque_split must be"):
        check_job({"trial": {"torque_split": "sideways"}}, s)
    check_job({"trial": {"torque_split": "even", "breakaway_hold_s": 0.0}}, s)
    with pytest.raises(JobLimitError, match="grid_spacing_m"):
        check_job({"sampler": {"grid_spacing_m": 1e-9}}, s)
    assert check_job({"sampling": {"n_candidates": 10}}, _settings(tmp_path, max_trials_per_job=2000)) is None
    with pytest.raises(JobLimitError):
        check_job({"sampling": {"n_candidates": 100}}, _settings(tmp_path, max_trials_per_job=2000))


@pytest.mark.parametrize(
    "body, needle",
    [
        ({"sampling": {"n_candidates": 100_000}, "uncertainty": {"n_samples": 10_000}}, "trials"),
        ({"trial": {"hold_s": 1e9}}, "hold_s"),
        ({"trial": {"close_timeout_s": 1e9}}, "close_timeout_s"),
        ({"trial": {"lift_speed_m_s": 1e-9}}, "lift_speed_m_s"),
        ({"selection": {"rule": "__class__|DbU>=0.9"}}, "unknown measure"),
        ({"selection": {"rule": "DcU|nope>=0.9"}}, "unknown measure"),
    ],
)
def test_submit_outside_the_limits_is_422_and_stores_nothing(env, body, needle):
    client, executor, app = env
    oid = _object_id(client)
    r = client.post("/v1/jobs", json={"object_id": oid, "hand": "barrett", **body})
    p = _problem(r, 422)
    assert needle in p["detail"] or needle in str(p.get("errors"))
    assert _n_jobs(app) == 0 and executor.submitted == []


# ------------------------------------------------------------------------------- every error a problem+json
@pytest.mark.parametrize(
    "path",
    [
        "/v1/grasp-sets/59521483584705847296",
        f"/v1/grasp-sets/{2**63}",
        "/v1/grasp-sets/0",
        f"/v1/objects/{2**63}",
        f"/v1/objects/{2**64}/mesh",
        f"/v1/objects/{2**63}/grasps?hand=barrett",
        f"/v1/jobs?object_id={2**63}",
        f"/v1/jobs?offset={2**63}",
        f"/v1/objects?offset={10**30}",
        "/v1/jobs/" + "x" * 65,
        "/v1/jobs/a%20b",
    ],
)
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
            yield data[i : i + 65536]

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


# ------------------------------------------------------------------------------------- browser protections
def test_security_headers_on_every_response(env):
    client, _, _ = env
    for r in (
        client.get("/healthz"),
        client.get("/v1/objects/999"),
        client.get("/v1/objects/0"),
        client.post("/v1/jobs", content=b"x" * (2 << 20), headers={"content-type": "application/json"}),
        client.get("/docs"),
    ):
        assert r.headers["x-content-type-options"] == "nosniff", r.request.url
        assert r.headers["x-frame-options"] == "DENY"
        assert "frame-ancestors 'none'" in r.headers["content-security-policy"]


def test_cross_site_form_posts_are_refused(env):
    client, executor, app = env
    stl = _stl(trimesh.creation.box(extents=(0.05, 0.09, 0.14)))
    form = {"units": "m", "mass_kg": "0.1"}
    r = client.post("/v1/objects", files={"file": ("b.stl", stl)}, data=form, headers={"Origin": "http://evil.example"})
    _problem(r, 403, "cross-origin-request")
    r = client.post("/v1/objects", files={"file": ("b.stl", stl)}, data=form, headers={"Sec-Fetch-Site": "cross-site"})
    _problem(r, 403, "cross-origin-request")
    r = client.post("/v1/objects", files={"file": ("b.stl", stl)}, data=form, headers={"Origin": "null"})
    _problem(r, 403, "cross-origin-request")
    with app.state.db.session() as s:
        from db.models import Object

        assert s.scalar(sa.select(sa.func.count()).select_from(Object)) == 0
    # Same origin (the dashboard, Swagger UI) and non-browser clients (no Origin) pass.
    r = client.post(
        "/v1/objects",
        files={"file": ("b.stl", stl)},
        data=form,
        headers={"Origin": "http://testserver", "Sec-Fetch-Site": "same-origin"},
    )
    assert r.status_code == 201, r.text
    oid = r.json()["id"]
    r = client.post("/v1/jobs", json={"object_id": oid, "hand": "barrett"}, headers={"Origin": "https://evil.example"})
    _problem(r, 403, "cross-origin-request")
    r = client.post("/v1/jobs", json={"object_id": oid, "hand": "barrett"})
    assert r.status_code == 202
    _problem(client.delete(f"/v1/jobs/{r.json()['id']}", headers={"Origin": "http://evil.example"}), 403)
    assert client.get("/healthz", headers={"Origin": "http://evil.example"}).status_code == 200  # reads are fine


def test_allowed_origins_setting(tmp_path):
    app = create_app(
        _settings(tmp_path, allowed_origins=["https://ui.example"]), executor=RecordingExecutor(), dashboard=False
    )
    with TestClient(app) as client:
        r = client.post("/v1/jobs", json={"object_id": 1, "hand": "barrett"}, headers={"Origin": "https://ui.example"})
        assert r.status_code == 422  # past the CSRF check (no such object)


def _keyed_app(tmp_path, **kw):
    return create_app(
        _settings(tmp_path, api_keys_read=["read-key-1"], api_keys_submit=["submit-key-1"], **kw),
        executor=RecordingExecutor(),
    )


def test_dashboard_cookie_holds_a_session_token_not_the_key(tmp_path):
    from service.dashboard import auth

    app = _keyed_app(tmp_path)
    with TestClient(app) as client:
        r = client.post("/dashboard/login", data={"key": "submit-key-1", "next": "/dashboard"}, follow_redirects=False)
        assert r.status_code == 303
        cookie = r.cookies.get(auth.COOKIE)
        assert cookie and "submit-key-1" not in cookie
        import base64

        payload = cookie.split(".")[0]
        assert b"submit-key-1" not in base64.urlsafe_b64decode(payload + "=" * (-len(payload) % 4))
        set_cookie = r.headers["set-cookie"].lower()
        assert "httponly" in set_cookie and "samesite=strict" in set_cookie and "secure" not in set_cookie
        client.cookies.set(auth.COOKIE, cookie)
        assert client.get("/dashboard", follow_redirects=False).status_code == 200
        client.cookies.set(auth.COOKIE, cookie[:-2] + ("AA" if not cookie.endswith("AA") else "BB"))
        assert client.get("/dashboard", follow_redirects=False).status_code in (303, 401)  # tampered
        client.cookies.set(auth.COOKIE, "submit-key-1")  # the raw key is not a session
        assert client.get("/dashboard", follow_redirects=False).status_code in (303, 401)
    # Removing the key from the settings ends its sessions.
    app2 = create_app(
        _settings(tmp_path, api_keys_read=["read-key-1"], api_keys_submit=["other-key"], session_secret="s3cret"),
        executor=RecordingExecutor(),
    )
    app3 = create_app(
        _settings(tmp_path, api_keys_read=["read-key-1"], api_keys_submit=["submit-key-1"], session_secret="s3cret"),
        executor=RecordingExecutor(),
    )
    token = app3.state.sessions.issue("submit-key-1")
    assert app3.state.sessions.scope_of(token) == "submit"
    assert app2.state.sessions.scope_of(token) is None


def test_cookie_secure_behind_a_trusted_tls_proxy(tmp_path):
    from service.dashboard import auth

    with TestClient(_keyed_app(tmp_path, trusted_proxies=["testclient"])) as client:
        r = client.post(
            "/dashboard/login",
            data={"key": "read-key-1"},
            headers={"X-Forwarded-Proto": "https"},
            follow_redirects=False,
        )
        assert "secure" in r.headers["set-cookie"].lower()
    with TestClient(_keyed_app(tmp_path / "b")) as client:  # an untrusted peer's header is ignored
        r = client.post(
            "/dashboard/login",
            data={"key": "read-key-1"},
            headers={"X-Forwarded-Proto": "https"},
            follow_redirects=False,
        )
        assert r.cookies.get(auth.COOKIE) and "secure" not in r.headers["set-cookie"].lower()

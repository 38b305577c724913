"""The REST surface on a SQLite file, without Redis: uploads, problems, idempotency, validation, listing, cancel,
the read routes (grasp sets, planner query) on rows written through db.queries, API keys, offline docs.

The executor is the one interface the API hands work to; here it only records the calls (no job runs), so these
tests check the HTTP layer. Running jobs end to end is in tests/integration.
"""

from __future__ import annotations

import csv
import io
import json

import numpy as np
import pytest
import sqlalchemy as sa
import trimesh
from fastapi.testclient import TestClient

from db import queries
from db.models import CandidateStatus, Job, Object
from service.app import create_app
from sim.stats import wilson_interval
from worker.settings import Settings

PROBLEM = "application/problem+json"


class RecordingExecutor:
    """Stands in at the executor interface: remembers what was submitted/canceled and runs nothing."""

    kind = "local"

    def __init__(self) -> None:
        self.submitted: list[str] = []
        self.canceled: list[str] = []

    def submit_job(self, job_id: str) -> None:
        self.submitted.append(job_id)

    def cancel_job(self, job_id: str) -> None:
        self.canceled.append(job_id)

    def close(self) -> None:
        pass


def _stl(mesh: trimesh.Trimesh) -> bytes:
    buf = io.BytesIO()
    mesh.export(buf, file_type="stl")
    return buf.getvalue()


@pytest.fixture()
def env(tmp_path):
    settings = Settings(
        database_url=f"sqlite:///{tmp_path}/api.db",
        redis_url=None,
        max_upload_bytes=400_000,
        cache_dir=tmp_path / "cache",
    )
    executor = RecordingExecutor()
    app = create_app(settings, executor=executor, dashboard=False)
    with TestClient(app) as client:
        yield client, executor, app


def _upload(client, data: bytes, name="mug.stl", **fields):
    form = {"units": "m", "mass_kg": "0.08", **fields}
    return client.post("/v1/objects", files={"file": (name, data)}, data=form)


def _n_objects(app) -> int:
    with app.state.db.session() as s:
        return s.scalar(sa.select(sa.func.count()).select_from(Object))


def _assert_problem(r, status: int, slug: str | None = None) -> dict:
    assert r.status_code == status, r.text
    assert r.headers["content-type"].startswith(PROBLEM)
    body = r.json()
    assert body["status"] == status and body["title"]
    if slug is not None:
        assert body["type"] == f"urn:graspset:problem:{slug}"
    return body


# ------------------------------------------------------------------------------------------------------ objects
def test_upload_creates_then_returns_existing(env, box_mesh):
    client, _, app = env
    data = _stl(box_mesh)
    r = _upload(client, data, name="box.stl", mu_hand="0.6")
    assert r.status_code == 201, r.text
    body = r.json()
    assert r.headers["location"] == f"/v1/objects/{body['id']}"
    assert body["mass_kg"] == pytest.approx(0.08) and body["mu_hand"] == pytest.approx(0.6)
    assert body["extents_m"] == pytest.approx([0.05, 0.09, 0.14])
    assert body["is_convex"] is True
    # Same bytes and values → the existing object, 200 (object identity: tests/integration/test_object_identity.py).
    again = _upload(client, data, name="box.stl", mu_hand="0.6")
    assert again.status_code == 200 and again.json()["id"] == body["id"]
    cm = box_mesh.copy()
    cm.apply_scale(100.0)
    r_cm = _upload(client, _stl(cm), name="box-cm.stl", units="cm", mu_hand="0.6")
    assert r_cm.status_code == 201 and r_cm.json()["units_in"] == "cm"  # declared in other units: another object
    assert _n_objects(app) == 2
    got = client.get(f"/v1/objects/{body['id']}").json()
    assert got["sha256"] == body["sha256"]
    assert client.get("/v1/objects").json()["count"] == _n_objects(app)


def test_mesh_download_round_trips(env, box_mesh):
    client, _, _ = env
    oid = _upload(client, _stl(box_mesh), name="box.stl").json()["id"]
    for fmt in ("ply", "stl"):
        r = client.get(f"/v1/objects/{oid}/mesh", params={"format": fmt})
        assert r.status_code == 200
        mesh = trimesh.load_mesh(io.BytesIO(r.content), file_type=fmt)
        assert mesh.is_volume
        assert mesh.volume == pytest.approx(box_mesh.volume, rel=1e-6)  # the upload was a float32 STL


@pytest.mark.parametrize(
    "case, defect",
    [
        ("empty", "empty"),
        ("garbage", None),
        ("nan", "non-finite"),
        ("open", "not-a-volume"),
    ],
)
def test_invalid_meshes_are_422_problems_and_store_nothing(env, case, defect):
    client, _, app = env
    if case == "empty":
        data, name = b"", "x.stl"
    elif case == "garbage":
        data, name = b"solid nonsense\x00\x01\x02" * 50, "x.stl"
    elif case == "nan":
        box = trimesh.creation.box(extents=(0.05, 0.05, 0.05))
        lines = [f"v {x} {y} {z}" for x, y, z in box.vertices]
        lines[0] = "v nan 0.0 0.0"
        lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in box.faces]
        data, name = "\n".join(lines).encode(), "x.obj"
    else:
        box = trimesh.creation.box(extents=(0.05, 0.05, 0.05))
        open_box = trimesh.Trimesh(box.vertices, box.faces[:6], process=False)  # half the box: a big hole
        data, name = _stl(open_box), "x.stl"
    body = _assert_problem(_upload(client, data, name=name), 422, "invalid-mesh")
    assert body["defect"]
    if defect is not None:
        assert body["defect"] == defect
    assert defect is None or defect in body["defect"]
    assert _n_objects(app) == 0


def test_unknown_suffix_and_missing_fields(env, box_mesh):
    client, _, app = env
    body = _assert_problem(_upload(client, _stl(box_mesh), name="box.xyz"), 422, "invalid-mesh")
    assert body["defect"] == "unreadable"
    assert _upload(client, _stl(box_mesh), name="box", format="stl").status_code == 201
    r = client.post("/v1/objects", files={"file": ("b.stl", _stl(box_mesh))}, data={"mass_kg": "0.1"})
    body = _assert_problem(r, 422, "validation")
    assert any(e["loc"][-1] == "units" for e in body["errors"])
    r = client.post("/v1/objects", files={"file": ("b.stl", _stl(box_mesh))}, data={"units": "m", "mass_kg": "-1"})
    _assert_problem(r, 422, "validation")


def test_upload_limit_declared_and_streamed(env):
    client, _, app = env
    big = b"\x00" * 500_000  # over the 400 kB limit of the fixture
    body = _assert_problem(_upload(client, big), 413, "upload-too-large")
    assert body["limit_bytes"] == 400_000

    # No Content-Length (chunked): the count while streaming trips the limit.
    boundary = "graspsetboundary"
    head = (
        f'--{boundary}\r\nContent-Disposition: form-data; name="units"\r\n\r\nm\r\n'
        f'--{boundary}\r\nContent-Disposition: form-data; name="mass_kg"\r\n\r\n0.08\r\n'
        f'--{boundary}\r\nContent-Disposition: form-data; name="file"; filename="a.stl"\r\n'
        f"Content-Type: application/octet-stream\r\n\r\n"
    ).encode()

    def chunks():
        yield head
        for _ in range(50):
            yield b"\x00" * 20_000
        yield f"\r\n--{boundary}--\r\n".encode()

    r = client.post(
        "/v1/objects", content=chunks(), headers={"Content-Type": f"multipart/form-data; boundary={boundary}"}
    )
    _assert_problem(r, 413, "upload-too-large")
    assert _n_objects(app) == 0


# --------------------------------------------------------------------------------------------------------- jobs
def _object_id(client, mesh) -> int:
    return _upload(client, _stl(mesh), name="obj.stl").json()["id"]


def test_job_defaults_location_and_status(env, box_mesh):
    client, executor, _ = env
    oid = _object_id(client, box_mesh)
    r = client.post("/v1/jobs", json={"object_id": oid, "hand": "barrett"})
    assert r.status_code == 202, r.text
    job = r.json()
    assert r.headers["location"] == f"/v1/jobs/{job['id']}"
    assert job["status"] == "queued" and job["grasp_set_id"] is None
    s = job["settings"]
    assert s["sampling"] == {"n_candidates": 1000, "seed": 0}
    assert s["uncertainty"] == {"e_p_mm": 5.0, "e_r_deg": 5.0, "n_samples": 100, "infeasible_as_failure": False}
    assert s["profile"] == "default"
    assert s["early_termination"] == {
        "enabled": True,
        "stage2_samples": 10,
        "stage2_threshold": 0.9,
        "stopping": "sprt",
        "p_star": 0.9,
        "alpha": 0.05,
        "beta": 0.05,
        "sprt_delta": 0.05,
        "stop_on_accept": True,
        "prefilter": True,
    }
    assert s["selection"] == {"rule": "DcU|DbU>=0.9", "top_n": 30}
    assert job["counts"]["candidates_planned"] == 1000 and job["trials_planned"] == 1000 * 101
    assert executor.submitted == [job["id"]]
    got = client.get(r.headers["location"]).json()
    assert got["id"] == job["id"] and got["status"] == "queued"


def test_idempotency_key_20_posts_one_job(env, box_mesh):
    client, executor, app = env
    oid = _object_id(client, box_mesh)
    body = {"object_id": oid, "hand": "barrett", "sampling": {"n_candidates": 30, "seed": 3}}
    ids = set()
    for _ in range(20):
        r = client.post("/v1/jobs", json=body, headers={"Idempotency-Key": "abc-123"})
        assert r.status_code == 202
        ids.add(r.json()["id"])
    assert len(ids) == 1 and executor.submitted == list(ids)
    with app.state.db.session() as s:
        assert s.scalar(sa.select(sa.func.count()).select_from(Job)) == 1
    other = dict(body, sampling={"n_candidates": 31, "seed": 3})
    conflict = _assert_problem(
        client.post("/v1/jobs", json=other, headers={"Idempotency-Key": "abc-123"}), 409, "idempotency-key-reused"
    )
    assert conflict["job_id"] in ids
    # Without a key every POST is a new job.
    a = client.post("/v1/jobs", json=body).json()["id"]
    b = client.post("/v1/jobs", json=body).json()["id"]
    assert a != b


@pytest.mark.parametrize(
    "patch, slug",
    [
        ({"hand": "tentacle"}, "unknown-hand"),
        ({"object_id": 999}, "unknown-object"),
        ({"selection": {"rule": "DcU|DbU>>0.9"}}, "validation"),
        ({"uncertainty": {"e_p_mm": -1}}, "validation"),
        ({"sampling": {"n_candidates": 0}}, "validation"),
        ({"colour": "red"}, "validation"),
    ],
)
def test_job_validation_problems(env, box_mesh, patch, slug):
    client, executor, app = env
    oid = _object_id(client, box_mesh)
    body = {"object_id": oid, "hand": "barrett", **patch}
    _assert_problem(client.post("/v1/jobs", json=body), 422, slug)
    assert executor.submitted == []
    r = client.post("/v1/jobs", content=b"{not json", headers={"Content-Type": "application/json"})
    _assert_problem(r, 422, "validation")


def test_list_filter_and_cancel(env, box_mesh):
    client, executor, _ = env
    oid = _object_id(client, box_mesh)
    ids = [client.post("/v1/jobs", json={"object_id": oid, "hand": "barrett"}).json()["id"] for _ in range(3)]
    listed = client.get("/v1/jobs").json()
    assert listed["count"] == 3 and {j["id"] for j in listed["data"]} == set(ids)
    r = client.delete(f"/v1/jobs/{ids[0]}")
    assert r.status_code == 200 and r.json()["status"] == "canceled"
    assert executor.canceled == [ids[0]]
    _assert_problem(client.delete(f"/v1/jobs/{ids[0]}"), 409, "job-finished")
    canceled = client.get("/v1/jobs", params={"status": "canceled"}).json()
    assert [j["id"] for j in canceled["data"]] == [ids[0]]
    queued = client.get("/v1/jobs", params=[("status", "queued"), ("status", "running")]).json()
    assert queued["count"] == 2
    _assert_problem(client.get("/v1/jobs", params={"status": "bogus"}), 422, "validation")
    _assert_problem(client.get("/v1/jobs/0123"), 404, "not-found")
    _assert_problem(client.delete("/v1/jobs/0123"), 404, "not-found")


# ----------------------------------------------------------------------------------------- grasp sets, planner
def _finished_job(app, object_id: int, n: int = 5) -> tuple[str, int]:
    """A job whose candidates and grasp set are written through db.queries, as the workers write them."""
    db = app.state.db
    with db.write() as s:
        hand = queries.get_hand(s, "barrett")
        job, _ = queries.create_job(
            s, object_id=object_id, hand_id=hand.id, settings={"selection": {}}, seed=1, n_candidates=n, n_samples=4
        )
        rows = []
        for i in range(n):
            T = np.eye(4)
            T[:3, 3] = [0.0, 0.0, 0.1 + 0.01 * i]
            rows.append(
                {
                    "index": i,
                    "chunk_index": 0,
                    "object_id": object_id,
                    "hand_id": hand.id,
                    "px": 0.0,
                    "py": 0.0,
                    "pz": 0.1 + 0.01 * i,
                    "qw": 1.0,
                    "qx": 0.0,
                    "qy": 0.0,
                    "qz": 0.0,
                    "pose": T.tolist(),
                    "joints": {"spread": 0.0},
                }
            )
        queries.insert_candidates(s, job.id, rows)
        job_id = job.id
    with db.write() as s:
        cands = queries.list_candidates(s, job_id)
        for c in cands:
            lo, hi = wilson_interval(6 + c.index, 10)  # candidate i held 6 + i of 10 counted perturbed trials
            queries.write_candidate_result(
                s,
                c.id,
                job_id,
                status=CandidateStatus.done,
                scores={
                    "db": 1.0,
                    "dc": 0.9,
                    "dbu": 0.5 + 0.1 * c.index,
                    "dbu_se": 0.05,
                    "dcu": 0.9 - 0.1 * c.index,
                    "dcu_se": 0.02,
                    "p_success": (6 + c.index) / 10,
                    "p_success_lo": lo,
                    "p_success_hi": hi,
                },
                trials_run=5,
                stopped_early=None,
                n_infeasible=c.index,
            )
        extra = rows[0] | {"index": n, "pz": 0.3}
        queries.insert_candidates(s, job_id, [extra])
        bad = [c for c in queries.list_candidates(s, job_id) if c.index == n][0]
        queries.write_candidate_result(
            s,
            bad.id,
            job_id,
            status=CandidateStatus.failed,
            scores={},
            trials_run=1,
            stopped_early="infeasible",
            failure_reason="hand intersects the table",
        )
        ranked = sorted(cands, key=lambda c: c.index)[:3]
        gs = queries.write_grasp_set(s, job_id, {"rule": "DcU|DbU>=0.6", "top_n": 3}, [c.id for c in ranked])
        queries.mark_job_succeeded(s, job_id)
        return job_id, gs.id


def test_grasp_set_json_csv_and_planner_query(env, box_mesh):
    client, _, app = env
    oid = _object_id(client, box_mesh)
    job_id, gs_id = _finished_job(app, oid)
    job = client.get(f"/v1/jobs/{job_id}").json()
    assert job["status"] == "succeeded" and job["grasp_set_id"] == gs_id
    assert job["failures"] == [
        {"candidate_index": 5, "status": "failed", "stopped_early": "infeasible", "reason": "hand intersects the table"}
    ]
    assert job["counts"]["candidates_failed"] == 1
    assert job["counts"]["trials_infeasible"] == 0 + 1 + 2 + 3 + 4  # candidate i had i infeasible perturbed trials
    gs = client.get(f"/v1/grasp-sets/{gs_id}").json()
    assert [g["rank"] for g in gs["grasps"]] == [1, 2, 3]
    assert gs["grasps"][0]["scores"]["dcu"] == pytest.approx(0.9)
    assert gs["grasps"][0]["pose"]["position_m"] == pytest.approx([0, 0, 0.1])
    r = client.get(f"/v1/grasp-sets/{gs_id}", params={"format": "csv"})
    assert r.headers["content-type"].startswith("text/csv")
    rows = list(csv.DictReader(io.StringIO(r.text)))
    assert [int(x["rank"]) for x in rows] == [1, 2, 3] and float(rows[1]["dbu"]) == pytest.approx(0.6)
    assert json.loads(rows[0]["joints"]) == {"spread": 0.0}
    # Success probability with its Wilson 95 % interval (issue 8): JSON, CSV, the job status.
    g0 = gs["grasps"][0]
    assert g0["p_success"] == pytest.approx(0.6) and g0["n_infeasible"] == 0
    assert g0["p_success_ci95"] == pytest.approx([0.3127, 0.8318], abs=1e-4)  # Wilson 6/10
    assert float(rows[0]["p_success_lo"]) == pytest.approx(0.3127, abs=1e-4) and rows[0]["p_success"] == "0.6"
    assert [m["p_success"] for m in job["selected"]] == pytest.approx([0.6, 0.7, 0.8])
    assert job["selected"][0]["p_success_ci95"] == pytest.approx(g0["p_success_ci95"])
    _assert_problem(client.get("/v1/grasp-sets/999"), 404, "not-found")

    # Planner query: DbU ≥ 0.7 leaves candidates 2, 3, 4; ordered by DcU (descending) → 2, 3.
    q = client.get(
        f"/v1/objects/{oid}/grasps", params={"hand": "barrett", "min_dbu": 0.7, "order_by": "dcu", "limit": 2}
    ).json()
    assert [g["candidate_index"] for g in q["data"]] == [2, 3]
    q = client.get(f"/v1/objects/{oid}/grasps", params={"hand": "barrett", "order_by": "dbu", "limit": 10}).json()
    assert [g["candidate_index"] for g in q["data"]] == [4, 3, 2, 1, 0]
    # 10 of 10 held (candidate 4): p = 1 with the interval [0.722, 1], not "1 ± 0"; min_success filters on p.
    q = client.get(
        f"/v1/objects/{oid}/grasps", params={"hand": "barrett", "min_success": 0.85, "order_by": "p_success"}
    ).json()
    assert [g["candidate_index"] for g in q["data"]] == [4, 3]
    assert q["data"][0]["p_success"] == 1.0 and q["data"][0]["p_success_ci95"] == pytest.approx([0.7225, 1.0], abs=1e-4)
    q = client.get(f"/v1/objects/{oid}/grasps", params={"hand": "barrett", "min_success_lo": 0.59}).json()
    assert sorted(g["candidate_index"] for g in q["data"]) == [3, 4]  # Wilson lows 0.596, 0.722
    _assert_problem(client.get(f"/v1/objects/{oid}/grasps", params={"hand": "nope"}), 422, "unknown-hand")
    _assert_problem(client.get(f"/v1/objects/{oid}/grasps", params={"hand": "barrett", "order_by": "x"}), 422)
    _assert_problem(client.get("/v1/objects/999/grasps", params={"hand": "barrett"}), 404)


# ------------------------------------------------------------------------------------------------ misc surface
def test_generic_errors_are_problems(env):
    client, _, _ = env
    _assert_problem(client.get("/v1/nowhere"), 404)
    r = client.put("/v1/jobs")
    _assert_problem(r, 405)
    assert r.headers.get("allow")
    _assert_problem(client.get("/v1/objects/not-a-number"), 422, "validation")


def test_hands_and_health(env):
    client, _, _ = env
    hands = client.get("/v1/hands").json()
    assert {h["name"] for h in hands["data"]} >= {"barrett", "parallel_jaw"}
    h = client.get("/healthz")
    assert h.status_code == 200 and h.json() == {
        "status": "ok",
        "database": True,
        "redis": None,
        "executor": "local",
        "stuck_jobs": 0,
        "stuck_job_ids": [],
    }


def test_health_reports_unreachable_redis(tmp_path):
    settings = Settings(database_url=f"sqlite:///{tmp_path}/h.db", redis_url="redis://127.0.0.1:1/0")
    app = create_app(settings, executor=RecordingExecutor(), dashboard=False)
    with TestClient(app) as client:
        r = client.get("/healthz")
        assert r.status_code == 503 and r.json()["redis"] is False and r.json()["database"] is True


def test_docs_are_served_offline(env):
    client, _, _ = env
    for path, asset in (
        ("/docs", "/static/swagger-ui/swagger-ui-bundle.js"),
        ("/redoc", "/static/redoc/redoc.standalone.js"),
    ):
        html = client.get(path).text
        assert asset in html
        assert "cdn." not in html and "fonts.googleapis" not in html
        assert client.get(asset).status_code == 200
    assert client.get("/static/swagger-ui/swagger-ui.css").status_code == 200
    spec = client.get("/openapi.json").json()
    assert {
        "/v1/objects",
        "/v1/jobs",
        "/v1/jobs/{job_id}",
        "/v1/grasp-sets/{grasp_set_id}",
        "/v1/objects/{object_id}/grasps",
        "/v1/hands",
        "/healthz",
    } <= set(spec["paths"])
    assert "application/problem+json" in spec["paths"]["/v1/objects"]["post"]["responses"]["422"]["content"]


def test_api_keys_read_vs_submit(tmp_path, box_mesh):
    settings = Settings(
        database_url=f"sqlite:///{tmp_path}/k.db",
        redis_url=None,
        api_keys_read=["r-key"],
        api_keys_submit=["s-key"],
        cache_dir=tmp_path / "cache",
    )
    app = create_app(settings, executor=RecordingExecutor(), dashboard=False)
    with TestClient(app) as client:
        assert client.get("/healthz").status_code == 200
        body = _assert_problem(client.get("/v1/hands"), 401, "missing-api-key")
        assert body["detail"]
        _assert_problem(client.get("/v1/hands", headers={"X-API-Key": "wrong"}), 401, "invalid-api-key")
        assert client.get("/v1/hands", headers={"X-API-Key": "r-key"}).status_code == 200
        files = {"file": ("b.stl", _stl(box_mesh))}
        form = {"units": "m", "mass_kg": "0.1"}
        _assert_problem(
            client.post("/v1/objects", files=files, data=form, headers={"X-API-Key": "r-key"}), 403, "read-only-api-key"
        )
        r = client.post("/v1/objects", files=files, data=form, headers={"X-API-Key": "s-key"})
        assert r.status_code == 201
        assert client.get("/v1/hands", headers={"X-API-Key": "s-key"}).status_code == 200


@pytest.mark.parametrize("mesh_fixture", ["box_mesh", "cylinder_mesh"])
def test_ingest_mass_properties_match_prepare_object(request, mesh_fixture):
    """The upload skips the convex decomposition but must record what sim.objects.prepare_object computes."""
    from service.ingest import mass_properties
    from sim.objects import prepare_object

    mesh = request.getfixturevalue(mesh_fixture).copy()
    mesh.apply_translation([0.01, -0.02, 0.03])
    model = prepare_object(mesh, mass_kg=0.35)  # convex: no decomposition, cheap
    props = mass_properties(mesh, 0.35)
    np.testing.assert_allclose(props.com, model.com, atol=1e-12)
    np.testing.assert_allclose(props.inertia, model.inertia, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(props.T_world_obj, model.T_world_obj, atol=1e-12)

"""Dashboard HTML endpoints on a real SQLite database (and PostgreSQL when the test command started one) for empty,
queued, running, failed, canceled and succeeded jobs, with rows written directly. The live stream, the JSON polling
endpoint, artefact files and the object page are checked against the same rows."""

from __future__ import annotations

import json
import re
import uuid
from datetime import UTC, datetime, timedelta
from types import SimpleNamespace

import numpy as np
import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient

from db.migrate import upgrade
from db.models import (
    Candidate,
    CandidateStatus,
    Chunk,
    ChunkStatus,
    GraspSet,
    GraspSetMember,
    Hand,
    Job,
    JobStatus,
    Object,
)
from db.session import Database
from service.dashboard import install
from tests.conftest import make_box
from worker.artefacts import write_artefact


def _app(db: Database, data_dir) -> FastAPI:
    app = FastAPI()
    app.state.db = db
    app.state.settings = SimpleNamespace(data_dir=data_dir, redis_url=None, queue_name="graspset")
    install(app)
    return app


@pytest.fixture(params=["sqlite", "postgres"])
def database(request, tmp_path):
    """A fresh, migrated database per test (on PostgreSQL: a database of our own next to the session's one)."""
    if request.param == "sqlite":
        url, drop = f"sqlite:///{tmp_path}/dash.db", None
    else:
        import sqlalchemy as sa

        admin = sa.create_engine(
            sa.engine.make_url(request.getfixturevalue("postgres_url")).set(database="postgres"),
            isolation_level="AUTOCOMMIT",
        )
        name = f"graspset_dash_{uuid.uuid4().hex[:10]}"
        with admin.connect() as conn:
            conn.execute(sa.text(f'CREATE DATABASE "{name}"'))
        url = admin.url.set(database=name).render_as_string(hide_password=False)

        def drop() -> None:
            with admin.connect() as conn:
                conn.execute(sa.text(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)'))
            admin.dispose()

    upgrade(url)
    db = Database(url)
    yield db
    db.dispose()
    if drop:
        drop()


def _object(s, name="box") -> Object:
    mesh = make_box()
    T = np.eye(4)
    T[2, 3] = 0.07
    obj = Object(
        sha256=f"{name:0<64}"[:64],
        name=name,
        mesh_format="ply",
        mesh_bytes=mesh.export(file_type="ply"),
        n_vertices=len(mesh.vertices),
        n_faces=len(mesh.faces),
        volume_m3=float(mesh.volume),
        extents_m=mesh.extents.tolist(),
        mass_kg=0.2,
        com_m=[0.0, 0.0, 0.0],
        inertia_kgm2=np.eye(3).tolist(),
        T_world_obj=T.tolist(),
        is_convex=True,
        info={"n_collision_pieces": 1},
    )
    s.add(obj)
    s.flush()
    return obj


def _hand(s) -> Hand:
    h = s.query(Hand).filter_by(name="barrett").first()
    if h is None:
        h = Hand(name="barrett", joint_names=["spread"])
        s.add(h)
        s.flush()
    return h


def _job(s, obj, hand, status, **kw) -> Job:
    now = datetime.now(UTC)
    job = Job(
        object_id=obj.id,
        hand_id=hand.id,
        status=status,
        seed=7,
        settings={
            "uncertainty": {"n_samples": 20, "e_p_mm": 5.0},
            "early_termination": {"stage2_samples": 10},
            "selection": {"rule": "DcU|DbU>=0.9", "top_n": 3},
        },
        created_at=now - timedelta(seconds=60),
        **kw,
    )
    s.add(job)
    s.flush()
    return job


def _candidate(s, job, i, **kw) -> Candidate:
    c = Candidate(
        job_id=job.id,
        index=i,
        chunk_index=0,
        object_id=job.object_id,
        hand_id=job.hand_id,
        px=0.0,
        py=0.0,
        pz=0.1 + 0.001 * i,
        qw=1.0,
        qx=0.0,
        qy=0.0,
        qz=0.0,
        pose=np.eye(4).tolist(),
        joints={"spread": 0.0},
        **kw,
    )
    s.add(c)
    s.flush()
    return c


def test_empty_dashboard(database, tmp_path):
    with TestClient(_app(database, tmp_path)) as client:
        for path in ("/", "/dashboard"):
            r = client.get(path)
            assert r.status_code == 200
            assert "text/html" in r.headers["content-type"]
            assert "No jobs yet" in r.text
            assert 'id="jobs-body"' in r.text
        assert client.get("/dashboard/api/jobs").json()["jobs"] == []
        assert client.get("/dashboard/jobs/nope").status_code == 404
        assert client.get("/dashboard/objects/999").status_code == 404
        # The vendored three.js is served locally and the pages reference no other host.
        r = client.get("/dashboard/static/vendor/three/build/three.module.js")
        assert (
            r.status_code == 200 and "REVISION" in client.get("/dashboard/static/vendor/three/build/three.core.js").text
        )
        assert not re.search(r"(src|href)=\"https?://", client.get("/").text)


def test_jobs_in_every_state(database, tmp_path):
    now = datetime.now(UTC)
    with database.write() as s:
        obj, hand = _object(s), _hand(s)
        queued = _job(s, obj, hand, JobStatus.queued, candidates_planned=40, trials_planned=840)
        running = _job(
            s,
            obj,
            hand,
            JobStatus.running,
            candidates_planned=40,
            candidates_done=10,
            stopped_nominal=4,
            stopped_stage2=3,
            ran_full=2,
            candidates_failed=1,
            trials_planned=840,
            trials_done=95,
            started_at=now - timedelta(seconds=50),
            n_chunks=4,
            chunk_size=10,
        )
        failed = _job(
            s,
            obj,
            hand,
            JobStatus.failed,
            candidates_planned=40,
            started_at=now - timedelta(seconds=30),
            finished_at=now - timedelta(seconds=20),
            error={"title": "plan failed", "detail": "sampler found no collision-free candidate"},
        )
        s.add(
            Chunk(
                job_id=failed.id,
                index=0,
                start=0,
                stop=10,
                status=ChunkStatus.failed,
                attempts=3,
                error={"title": "SimulationDiverged", "detail": "object flung"},
            )
        )
        canceled = _job(
            s, obj, hand, JobStatus.canceled, candidates_planned=40, candidates_done=5, cancel_requested=True
        )
        ids = {k: j.id for k, j in dict(queued=queued, running=running, failed=failed, canceled=canceled).items()}

    with TestClient(_app(database, tmp_path)) as client:
        page = client.get("/dashboard").text
        for status, jid in ids.items():
            row = re.search(rf'<tr data-job-id="{jid}" data-status="(\w+)"', page)
            assert row and row.group(1) == status
        # Running job: stage split of the bar (of 40 planned) and its rate/ETA.
        jobs = {j["id"]: j for j in client.get("/dashboard/api/jobs").json()["jobs"]}
        r = jobs[ids["running"]]
        assert [s["count"] for s in r["segments"]] == [0, 4, 3, 2, 1]  # pre-filter, nominal, stage 2, full, failed
        assert r["segments"][1]["pct"] == pytest.approx(10.0)
        assert r["trials_per_s"] == pytest.approx(95 / 50, rel=0.1)
        assert r["eta_s"] == pytest.approx(50 / 10 * 30, rel=0.1)
        assert "95 / 840" in page
        assert page.count('class="cancel"') == 2  # queued and running jobs can be canceled; terminal ones not
        # Each job page renders in its state.
        q = client.get(f"/dashboard/jobs/{ids['queued']}")
        assert q.status_code == 200 and "The grasp set appears when the job finishes" in q.text
        f = client.get(f"/dashboard/jobs/{ids['failed']}")
        assert f.status_code == 200
        assert "plan failed" in f.text and "sampler found no collision-free candidate" in f.text
        assert "SimulationDiverged: object flung" in f.text and "ended as <b>failed</b>" in f.text
        c = client.get(f"/dashboard/jobs/{ids['canceled']}")
        assert c.status_code == 200 and "ended as <b>canceled</b>" in c.text
        run = client.get(f"/dashboard/jobs/{ids['running']}").text
        assert "uncertainty.n_samples" in run and "4 × 10 candidates" in run
        # Object page lists every job on it.
        o = client.get(f"/dashboard/objects/{obj.id}")
        assert o.status_code == 200 and all(jid[:8] in o.text for jid in ids.values())
        assert "No grasp sets yet" in o.text


def test_finished_job_page(database, tmp_path):
    rng = np.random.default_rng(3)
    now = datetime.now(UTC)
    with database.write() as s:
        obj, hand = _object(s, "mugx"), _hand(s)
        job = _job(
            s,
            obj,
            hand,
            JobStatus.succeeded,
            candidates_planned=12,
            candidates_done=12,
            stopped_nominal=5,
            stopped_stage2=3,
            ran_full=3,
            candidates_failed=1,
            trials_planned=12 * 21,
            trials_done=12 + 7 * 10 + 30,
            started_at=now - timedelta(seconds=40),
            finished_at=now - timedelta(seconds=10),
        )
        cands = []
        for i in range(12):
            if i < 5:
                kw = dict(stopped_early="nominal", db=0.0, dc=0.0, trials_run=1)
            elif i < 8:
                kw = dict(
                    stopped_early="stage2",
                    dbu=0.5,
                    dbu_se=0.1,
                    dcu=0.4,
                    dcu_se=0.1,
                    trials_run=11,
                    sa=0.1 + 0.01 * i,
                    sau=0.05,
                )
            elif i < 11:
                kw = dict(
                    dbu=0.95 + 0.01 * (i - 8),
                    dbu_se=0.02,
                    dcu=float(rng.uniform(0.6, 0.9)),
                    dcu_se=0.03,
                    dau=0.01,
                    sa=0.02,
                    trials_run=21,
                    p_success=1.0,
                    p_success_lo=0.8389,
                    p_success_hi=1.0,
                )
            else:
                kw = dict(stopped_early="infeasible", failure_reason="infeasible: hand intersects table", trials_run=1)
            cands.append(_candidate(s, job, i, status=CandidateStatus.done, wall_time_s=1.5, **kw))
        gs = GraspSet(
            job_id=job.id, object_id=obj.id, hand_id=hand.id, rule={"rule": "DcU|DbU>=0.9", "top_n": 3}, n_members=3
        )
        s.add(gs)
        s.flush()
        order = sorted(cands[8:11], key=lambda c: -c.dcu)
        for rank, c in enumerate(order, start=1):
            s.add(GraspSetMember(grasp_set_id=gs.id, rank=rank, candidate_id=c.id))
        job_id, gs_id, best = job.id, gs.id, order[0]
        best_index, best_dbu = best.index, best.dbu

    with TestClient(_app(database, tmp_path)) as client:
        page = client.get(f"/dashboard/jobs/{job_id}")
        assert page.status_code == 200
        html = page.text
        # Ranked table with DbU ± 1.96·SE (0.02 → 0.039) and links to the grasp-set downloads.
        assert f"{best_dbu:.3f} ± 0.039" in html
        # Beside DbU/DcU: p held with its Wilson 95 % interval (20 of 20: [0.839, 1]), never "1.000 ± 0.000".
        assert html.count("1.00 [0.84, 1.00]") == 3
        assert (
            f'href="/v1/grasp-sets/{gs_id}?format=json"' in html and f'href="/v1/grasp-sets/{gs_id}?format=csv"' in html
        )
        table = html[html.index('id="grasp-table"') :]
        assert [int(x) for x in re.findall(r'<tr data-rank="(\d+)"', table)] == [1, 2, 3]
        # Scatter: one dot per evaluated candidate, the 3 selected marked with ranks; funnel counts from the job row.
        assert len(re.findall(r'<circle class="pt[ "]', html)) == 12
        assert sorted(int(x) for x in re.findall(r'data-rank="(\d+)" cx=', html)) == [1, 2, 3]
        assert re.findall(r'class="stage" data-candidates="(\d+)"', html) == ["12", "12", "6", "3"]
        # Fig. 13's comparison: the static method's top-3 are the stage-2 drop-outs 5–7 (highest Sa), not the set.
        assert sorted(int(x) for x in re.findall(r'class="mark sa-top" data-index="(\d+)"', html)) == [5, 6, 7]
        assert sorted(int(x) for x in re.findall(r'class="mark sau-top" data-index="(\d+)"', html)) == [5, 6, 7]
        assert "early termination saved" in html
        assert "infeasible: hand intersects table" in html
        # Without artefacts the page says so instead of failing: recently finished → "rendering", else "not stored".
        assert 'id="no-3d" data-pending="1"' in html and "no picture" in html
        with database.write() as s:
            s.get(Job, job_id).finished_at = now - timedelta(hours=1)
        html = client.get(f"/dashboard/jobs/{job_id}").text
        assert 'id="no-3d">' in html and "did not store its artefacts" in html
        assert client.get(f"/dashboard/artefacts/{job_id}/1.glb").status_code == 404

        # With artefacts (as the worker writes them) the viewer and thumbnails appear and the files are served.
        write_artefact(tmp_path, job_id, 1, "glb", b"glTF-test-bytes")
        write_artefact(tmp_path, job_id, 1, "png", b"\x89PNG-test")
        html = client.get(f"/dashboard/jobs/{job_id}").text
        assert f'data-glb="/dashboard/artefacts/{job_id}/1.glb"' in html and "viewer.js" in html
        assert f'src="/dashboard/artefacts/{job_id}/1.png"' in html
        r = client.get(f"/dashboard/artefacts/{job_id}/1.glb")
        assert (
            r.status_code == 200
            and r.content == b"glTF-test-bytes"
            and r.headers["content-type"] == "model/gltf-binary"
        )
        g = client.get(f"/dashboard/jobs/{job_id}/grasps/1")
        assert g.status_code == 200 and f"candidate {best_index}" in g.text and 'id="viewer"' in g.text
        assert client.get(f"/dashboard/jobs/{job_id}/grasps/9").status_code == 404

        # All-candidates CSV: 12 rows, ranks on the selected ones.
        csv_rows = client.get(f"/dashboard/jobs/{job_id}/candidates.csv").text.strip().splitlines()
        assert len(csv_rows) == 13 and csv_rows[0].endswith(",rank")
        assert sorted(r.rsplit(",", 1)[1] for r in csv_rows[1:] if not r.endswith(",")) == ["1", "2", "3"]

        # Object page: properties and this grasp set; its mesh as GLB.
        o = client.get(f"/dashboard/objects/{obj.id}").text
        assert "0.2 kg" in o and "decomposition pieces" in o and f'/dashboard/jobs/{job_id}"' in o
        glb = client.get(f"/dashboard/objects/{obj.id}/mesh.glb")
        assert glb.status_code == 200 and glb.content[:4] == b"glTF"


def test_event_stream_sends_snapshots(database, tmp_path):
    with database.write() as s:
        obj, hand = _object(s), _hand(s)
        job = _job(
            s,
            obj,
            hand,
            JobStatus.running,
            candidates_planned=10,
            candidates_done=2,
            trials_done=5,
            started_at=datetime.now(UTC),
        )
        job_id = job.id
    with TestClient(_app(database, tmp_path)) as client:
        with client.stream("GET", "/dashboard/events?max_events=1") as r:
            assert r.status_code == 200 and r.headers["content-type"].startswith("text/event-stream")
            text = "".join(r.iter_text())
        data = json.loads(next(line[5:] for line in text.splitlines() if line.startswith("data:")))
        assert data["jobs"][0]["id"] == job_id and data["jobs"][0]["candidates_done"] == 2
        assert f'data-job-id="{job_id}"' in data["rows_html"]
        assert data["executor"]["kind"] == "none"
        # Unchanged jobs (a finished one: its rate and elapsed time no longer move): the next event is a keep-alive.
        from service.dashboard import routes

        with database.write() as s:
            j = s.get(Job, job_id)
            j.status, j.finished_at = JobStatus.succeeded, datetime.now(UTC)

        routes.SSE_PING_S, saved = 0.5, routes.SSE_PING_S
        try:
            with client.stream("GET", "/dashboard/events?max_events=2") as r:
                events = "".join(r.iter_text()).strip().split("\n\n")
        finally:
            routes.SSE_PING_S = saved
        assert len(events) == 2 and "event: ping" in events[1] and "event:" not in events[0]
        one = client.get(f"/dashboard/api/jobs?job={job_id}&html=1").json()
        assert len(one["jobs"]) == 1 and "2 / 10 candidates" in one["progress_html"]


def test_dashboard_never_imports_the_simulator():
    """The API process must run without dartpy: the dashboard modules it loads pull in neither sim.engine nor dartpy."""
    import subprocess
    import sys

    code = (
        "import sys, service.dashboard.routes, worker.status, worker.artefacts; "
        "bad = [m for m in sys.modules if m in ('dartpy', 'sim.engine', 'sim.visual', 'sim.trial')]; "
        "print(bad); sys.exit(1 if bad else 0)"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr


def test_mounted_in_the_real_app(tmp_path):
    """Through ``service.app.create_app`` (what ``graspset serve`` runs): pages, static files, the executor line, and
    the grasp-set download links of a finished job resolve on the API; the cancel button's DELETE works."""
    from service.app import create_app
    from worker.settings import Settings

    settings = Settings(
        database_url=f"sqlite:///{tmp_path}/app.db",
        data_dir=tmp_path / "data",
        cache_dir=tmp_path / "cache",
        redis_url=None,
        local_workers=1,
    )
    upgrade(settings.database_url)
    db = Database(settings.database_url)
    with db.write() as s:
        obj, hand = _object(s), _hand(s)
        job = _job(s, obj, hand, JobStatus.succeeded, candidates_planned=1, candidates_done=1, ran_full=1)
        c = _candidate(s, job, 0, status=CandidateStatus.done, dbu=1.0, dbu_se=0.0, dcu=0.8, dcu_se=0.01, trials_run=21)
        gs = GraspSet(job_id=job.id, object_id=obj.id, hand_id=hand.id, rule={"rule": "DcU", "top_n": 1}, n_members=1)
        s.add(gs)
        s.flush()
        s.add(GraspSetMember(grasp_set_id=gs.id, rank=1, candidate_id=c.id))
        queued = _job(s, obj, hand, JobStatus.queued, candidates_planned=5)
        job_id, queued_id = job.id, queued.id
    try:
        with TestClient(create_app(settings, database=db)) as client:
            home = client.get("/")
            assert home.status_code == 200 and f'data-job-id="{job_id}"' in home.text
            assert 'data-kind="local"' in home.text  # the embedded executor reports itself
            assert client.get("/dashboard/static/dashboard.css").status_code == 200
            page = client.get(f"/dashboard/jobs/{job_id}").text
            for href in re.findall(r'href="(/v1/grasp-sets/[^"]+)"', page):
                r = client.get(href.replace("&amp;", "&"))
                assert r.status_code == 200, href
            assert client.get(f"/v1/grasp-sets/{gs.id}?format=csv").text.count("\n") >= 2
            # What the cancel button does.
            assert client.delete(f"/v1/jobs/{queued_id}").status_code in (200, 202)
            row = client.get("/dashboard/api/jobs").json()["jobs"]
            assert {j["id"]: j for j in row}[queued_id]["status"] == "canceled"
    finally:
        db.dispose()


def test_funnel_without_early_termination_and_empty_chunk_errors(tmp_path):
    db_url = f"sqlite:///{tmp_path}/f.db"
    upgrade(db_url)
    db = Database(db_url)
    with db.write() as s:
        obj, hand = _object(s), _hand(s)
        job = _job(
            s,
            obj,
            hand,
            JobStatus.succeeded,
            candidates_planned=8,
            candidates_done=8,
            ran_full=8,
            trials_planned=24,
            trials_done=24,
        )
        job.settings = {"uncertainty": {"n_samples": 2}, "early_termination": {"enabled": False}}
        s.add(Chunk(job_id=job.id, index=0, start=0, stop=8, status=ChunkStatus.succeeded, attempts=1, error=None))
        job_id = job.id
    try:
        with TestClient(_app(db, tmp_path)) as client:
            html = client.get(f"/dashboard/jobs/{job_id}").text
            assert re.findall(r'class="stage" data-candidates="(\d+)"', html) == ["8", "8", "8"]
            assert "early termination off: 24 trials run" in html
            assert "Chunk errors" not in html
    finally:
        db.dispose()


@pytest.mark.redis
def test_rq_executor_status(redis_url):
    """Workers online and queue depth straight from a real Redis, on a queue of this test's own."""
    from redis import Redis
    from rq import Queue, Worker
    from rq.serializers import JSONSerializer

    from worker.status import executor_status

    name = f"dash-test-{uuid.uuid4().hex[:8]}"
    conn = Redis.from_url(redis_url)
    queue = Queue(name, connection=conn, serializer=JSONSerializer)
    worker = Worker([queue], connection=conn, name=f"{name}-w", serializer=JSONSerializer)
    try:
        settings = SimpleNamespace(redis_url=redis_url, queue_name=name)
        st = executor_status(settings)
        assert (st.kind, st.workers_online, st.queue_depth) == ("rq", 0, 0)
        for i in range(3):
            queue.enqueue("json.dumps", i, job_id=f"{name}-{i}")
        worker.register_birth()
        st = executor_status(settings)
        assert (st.workers_online, st.queue_depth) == (1, 3) and "0 running" in st.detail
        down = executor_status(SimpleNamespace(redis_url="redis://127.0.0.1:1/0", queue_name=name))
        assert down.kind == "rq" and down.workers_online is None and "unreachable" in down.detail
    finally:
        worker.register_death()
        queue.delete(delete_jobs=True)
        conn.delete(*conn.keys(f"rq:worker:{name}-w*") or [f"rq:worker:{name}-w"])
        conn.close()


def test_api_keys_guard_the_dashboard(tmp_path):
    """With API keys configured: pages redirect to the login form, data needs a key (cookie or header), a read key
    shows no cancel button, cancelling needs a submit key and the dashboard's anti-CSRF header."""
    from service.app import create_app
    from worker.settings import Settings

    settings = Settings(
        database_url=f"sqlite:///{tmp_path}/keys.db",
        data_dir=tmp_path / "data",
        cache_dir=tmp_path / "cache",
        redis_url=None,
        local_workers=1,
        api_keys_read=["read-key-1"],
        api_keys_submit=["submit-key-1"],
    )
    upgrade(settings.database_url)
    db = Database(settings.database_url)
    with db.write() as s:
        obj, hand = _object(s), _hand(s)
        job_id = _job(s, obj, hand, JobStatus.queued, candidates_planned=5).id
    html = {"accept": "text/html"}
    try:
        with TestClient(create_app(settings, database=db)) as client:
            r = client.get("/dashboard", headers=html, follow_redirects=False)
            assert r.status_code == 303 and r.headers["location"].startswith("/dashboard/login?next=")
            assert client.get("/dashboard/api/jobs").status_code == 401
            assert client.get(f"/dashboard/artefacts/{job_id}/1.png").status_code == 401
            assert client.get("/dashboard/static/dashboard.css").status_code == 200  # public assets
            assert client.get("/dashboard/api/jobs", headers={"X-API-Key": "read-key-1"}).status_code == 200
            bad = client.post("/dashboard/login", data={"key": "nope", "next": "/dashboard"}, follow_redirects=False)
            assert bad.status_code == 401 and "not known" in bad.text

            r = client.post(
                "/dashboard/login", data={"key": "read-key-1", "next": "//evil.example/"}, follow_redirects=False
            )
            assert r.status_code == 303 and r.headers["location"] == "/dashboard"
            page = client.get("/dashboard", headers=html)
            assert page.status_code == 200 and f'data-job-id="{job_id}"' in page.text
            assert 'class="cancel"' not in page.text
            hdr = {"X-Graspset-Dashboard": "1"}
            assert client.post(f"/dashboard/jobs/{job_id}/cancel", headers=hdr).status_code == 403

            client.get("/dashboard/logout")
            client.post("/dashboard/login", data={"key": "submit-key-1", "next": "/dashboard"})
            page = client.get("/dashboard", headers=html).text
            assert f'data-job-id="{job_id}" data-mode="dashboard"' in page
            assert client.post(f"/dashboard/jobs/{job_id}/cancel").status_code == 403  # no anti-CSRF header
            r = client.post(f"/dashboard/jobs/{job_id}/cancel", headers=hdr)
            assert r.status_code == 200 and r.json()["status"] == "canceled"
    finally:
        db.dispose()

"""The SQL store on both dialects (SQLite file and a fresh PostgreSQL database): migrations, idempotent writes,
counters, grasp sets and the planner query. Rows are counted, not eyeballed."""

from __future__ import annotations

import math

import pytest
import sqlalchemy as sa
from alembic.autogenerate import compare_metadata
from alembic.runtime.migration import MigrationContext

from db import queries
from db.migrate import current_revision, head_revision, upgrade
from db.models import (
    Base,
    Candidate,
    CandidateStatus,
    ChunkStatus,
    GraspSetMember,
    Job,
    JobStatus,
    Trial,
)
from db.session import Database


@pytest.fixture(params=["sqlite", "postgres"])
def database(request, tmp_path):
    if request.param == "sqlite":
        url = f"sqlite:///{tmp_path / 'store.db'}"
    else:
        url = request.getfixturevalue("pg_url")
    upgrade(url)
    db = Database(url)
    yield db
    db.dispose()


def _object(s, sha="ab" * 32):
    obj, _ = queries.get_or_create_object(
        s, sha256=sha, mesh_bytes=b"ply-bytes", mass_kg=0.08, name="mug", com_m=[0.0, 0.0, 0.04]
    )
    return obj


def _job(db, n=6, n_samples=4, key=None):
    with db.write() as s:
        obj = _object(s)
        hand = queries.get_hand(s, "barrett")
        job, created = queries.create_job(
            s,
            object_id=obj.id,
            hand_id=hand.id,
            settings={"hand": "barrett"},
            seed=7,
            idempotency_key=key,
            chunk_size=4,
            n_candidates=n,
            n_samples=n_samples,
        )
    return job, created, obj.id, hand.id


def _rows(obj_id, hand_id, n, chunk_size=4):
    return [
        {
            "index": i,
            "chunk_index": i // chunk_size,
            "object_id": obj_id,
            "hand_id": hand_id,
            "px": 0.01 * i,
            "py": 0.0,
            "pz": 0.1,
            "qw": 1.0,
            "qx": 0.0,
            "qy": 0.0,
            "qz": 0.0,
            "pose": [[1, 0, 0, 0.01 * i], [0, 1, 0, 0], [0, 0, 1, 0.1], [0, 0, 0, 1]],
            "joints": {"spread": 0.0},
        }
        for i in range(n)
    ]


def test_migrations_match_models_and_are_idempotent(database):
    url = database.url
    assert current_revision(url) == head_revision()
    assert upgrade(url) == head_revision()  # a second run is a no-op
    with database.engine.connect() as conn:
        diff = compare_metadata(MigrationContext.configure(conn), Base.metadata)
    assert diff == []
    with database.session() as s:
        assert [h.name for h in queries.list_hands(s)] == ["barrett", "parallel_jaw", "robotiq_2f85"]


def test_same_mesh_and_properties_is_one_object_other_properties_another(database):
    """Identity = mesh + mass, frictions, units, resting rule: the same values give the first object back (its other
    fields untouched), any one of them different a new object carrying the new value."""
    with database.write() as s:
        a = _object(s)
        b, created = queries.get_or_create_object(s, sha256="ab" * 32, mesh_bytes=b"other", mass_kg=0.08, name="x")
        assert a.id == b.id and not created and b.name == "mug" and b.mesh_bytes == b"ply-bytes"
        made = {}
        for field, value in (
            ("mass_kg", 0.1),
            ("mu_hand", 0.9),
            ("mu_table", 0.1),
            ("units_in", "mm"),
            ("rest", "stable"),
        ):
            kwargs = {"mass_kg": 0.08, field: value}
            obj, created = queries.get_or_create_object(s, sha256="ab" * 32, mesh_bytes=b"ply-bytes", **kwargs)
            assert created and getattr(obj, field) == value and obj.id != a.id
            made[field] = obj.id
        again, created = queries.get_or_create_object(s, sha256="ab" * 32, mesh_bytes=b"ply-bytes", mass_kg=0.1)
        assert not created and again.id == made["mass_kg"]
    with database.session() as s:
        assert s.scalar(sa.select(sa.func.count()).select_from(queries.Object)) == 6
        assert [o.id for o in queries.objects_with_mesh(s, "ab" * 32)] == sorted([a.id, *made.values()])


def test_idempotency_key_gives_one_job(database):
    ids = {_job(database, key="same-key")[0].id for _ in range(20)}
    assert len(ids) == 1
    with database.session() as s:
        assert s.scalar(sa.select(sa.func.count()).select_from(Job)) == 1
        job = queries.get_job(s, ids.pop())
    assert job.status == JobStatus.queued and job.trials_planned == 6 * 5
    assert job.created_at.tzinfo is not None


def test_retried_writes_neither_duplicate_nor_lose_rows(database):
    job, _, obj_id, hand_id = _job(database)
    for _ in range(3):  # a plan step retried three times
        with database.write() as s:
            queries.insert_candidates(s, job.id, _rows(obj_id, hand_id, 6))
            assert queries.create_chunks(s, job.id, 6, 4) == 2
    with database.session() as s:
        cands = queries.list_candidates(s, job.id)
        assert [c.index for c in cands] == list(range(6))
        assert len(queries.list_chunks(s, job.id)) == 2
    trials = [
        {"trial_index": 0, "perturbation": None, "b": 1.0, "c": 0.8},
        {"trial_index": 1, "perturbation": [0.001, 0, 0, 0, 0, 0.01], "b": 0.5, "c": 0.6},
    ]
    outcomes = []
    for _attempt in range(2):  # a chunk retried: every candidate written twice
        for c in cands:
            stopped = "nominal" if c.index == 0 else ("stage2" if c.index == 1 else None)
            with database.write() as s:
                outcomes.append(
                    queries.write_candidate_result(
                        s,
                        c.id,
                        job.id,
                        status=CandidateStatus.done,
                        trials_run=2,
                        stopped_early=stopped,
                        scores={"db": 1.0, "dbu": 0.5 + 0.05 * c.index, "dbu_se": 0.1, "dcu": 0.9 - 0.1 * c.index},
                        trials=trials,
                    )
                )
    assert outcomes == [True] * 6 + [False] * 6
    with database.session() as s:
        job = queries.get_job(s, job.id)
        assert queries.count_trials(s, job.id) == 12
        assert s.scalar(sa.select(sa.func.count()).select_from(Trial)) == 12
    counts = queries.job_counts(job)
    assert counts == {
        "candidates_planned": 6,
        "candidates_done": 6,
        "stopped_prefilter": 0,
        "stopped_nominal": 1,
        "stopped_stage2": 1,
        "ran_full": 4,
        "failed": 0,
        "trials_done": 12,
        "trials_planned": 30,
        "trials_infeasible": 0,
    }
    assert math.isclose(job.progress, 1.0)


def test_chunk_claims_and_status(database):
    job, _, obj_id, hand_id = _job(database)
    with database.write() as s:
        queries.create_chunks(s, job.id, 6, 4)
        assert queries.claim_chunk(s, job.id, 0, "w1").attempts == 1
        assert queries.claim_chunk(s, job.id, 0, "w2").attempts == 2  # a retry after a lost worker
        queries.finish_chunk(s, job.id, 0, ChunkStatus.succeeded)
        assert queries.claim_chunk(s, job.id, 0, "w3") is None  # finished chunks are never re-run
        queries.finish_chunk(s, job.id, 0, ChunkStatus.failed)  # cannot demote a succeeded chunk
    with database.session() as s:
        assert queries.chunk_status_counts(s, job.id) == {"succeeded": 1, "queued": 1}


def test_grasp_set_written_once_and_planner_query(database):
    job, _, obj_id, hand_id = _job(database, n=8)
    with database.write() as s:
        queries.insert_candidates(s, job.id, _rows(obj_id, hand_id, 8))
    with database.session() as s:
        cands = queries.list_candidates(s, job.id)
    for c in cands:
        with database.write() as s:
            queries.write_candidate_result(
                s,
                c.id,
                job.id,
                status=CandidateStatus.done,
                trials_run=5,
                stopped_early=None,
                scores={
                    "dbu": [1.0, 0.95, 0.5, 0.92, 0.99, 0.2, 0.9, 0.91][c.index],
                    "dcu": [0.5, 0.7, 0.99, 0.6, 0.3, 0.98, 0.8, None][c.index],
                },
            )
    ranked = [cands[i].id for i in (6, 1, 3, 0, 4)]
    for _ in range(2):
        with database.write() as s:
            gs = queries.write_grasp_set(s, job.id, {"rule": "DcU|DbU>=0.9", "top_n": 30}, ranked)
            queries.mark_job_succeeded(s, job.id)
    with database.session() as s:
        assert s.scalar(sa.select(sa.func.count()).select_from(GraspSetMember)) == 5
        got = queries.get_grasp_set(s, gs.id)
        assert [m.rank for m in got.members] == [1, 2, 3, 4, 5]
        assert [m.candidate.index for m in got.members] == [6, 1, 3, 0, 4]
        assert queries.get_job(s, job.id).status == JobStatus.succeeded
        top = queries.top_grasps(s, obj_id, "barrett", order_by="dcu", min_scores={"dbu": 0.9}, limit=3)
        assert [c.index for c in top] == [6, 1, 3]  # index 7 has no DcU; 2 and 5 fail DbU ≥ 0.9
        assert queries.top_grasps(s, obj_id, "parallel_jaw") == []
        with pytest.raises(ValueError):
            queries.top_grasps(s, obj_id, "barrett", order_by="dcu; drop table jobs")
        public = queries.candidate_public(top[0])
        assert public["quaternion_wxyz"] == [1.0, 0.0, 0.0, 0.0] and public["scores"]["dbu"] == 0.9


def test_planner_query_uses_the_index(database):
    _job(database)
    with database.session() as s:
        stmt = (
            sa.select(Candidate.id)
            .where(Candidate.object_id == 1, Candidate.hand_id == 1, Candidate.dbu >= 0.9, Candidate.dcu.is_not(None))
            .order_by(Candidate.dcu.desc())
            .limit(30)
        )
        sql = str(stmt.compile(s.get_bind(), compile_kwargs={"literal_binds": True}))
        if database.dialect == "sqlite":
            plan = " ".join(str(r) for r in s.execute(sa.text("EXPLAIN QUERY PLAN " + sql)))
        else:
            s.execute(sa.text("SET enable_seqscan = off"))  # a tiny table would otherwise be scanned
            plan = " ".join(str(r) for r in s.execute(sa.text("EXPLAIN " + sql)))
    assert "ix_candidates_topn_d" in plan  # either score index (the planner picks), never a full scan
    assert "SCAN candidates" not in plan and "Seq Scan" not in plan


def test_cancel_marks_job_and_queued_chunks(database):
    job, *_ = _job(database)
    with database.write() as s:
        queries.create_chunks(s, job.id, 6, 4)
        queries.claim_chunk(s, job.id, 0, "w1")
        out = queries.request_cancel(s, job.id)
    assert out.status == JobStatus.canceled and out.cancel_requested and out.finished_at is not None
    with database.session() as s:
        assert queries.chunk_status_counts(s, job.id) == {"running": 1, "canceled": 1}
        assert queries.is_cancel_requested(s, job.id)
        assert queries.list_jobs(s, status="canceled")[0].id == job.id
        assert queries.list_jobs(s, status=["queued", "running"]) == []
    with database.write() as s:  # a finished job is not re-opened
        assert not queries.mark_job_succeeded(s, job.id)


def test_sqlite_connections_use_wal_busy_timeout_and_foreign_keys(tmp_path):
    db = Database(f"sqlite:///{tmp_path / 'pragmas.db'}")
    upgrade(db.url)
    with db.engine.connect() as conn:
        assert conn.exec_driver_sql("PRAGMA journal_mode").scalar() == "wal"
        assert conn.exec_driver_sql("PRAGMA foreign_keys").scalar() == 1
        assert conn.exec_driver_sql("PRAGMA busy_timeout").scalar() >= 30_000
    with pytest.raises(sa.exc.IntegrityError):  # a job for an object that does not exist
        with db.write() as s:
            queries.create_job(s, object_id=999, hand_id=1, settings={}, seed=0, n_candidates=1, n_samples=1)
    db.dispose()


def test_migration_0002_adds_p_success_and_n_infeasible_keeping_rows(database):
    """0002 ↔ 0001 with data: downgrading drops the four columns and keeps the candidates; upgrading again gives the
    old rows NULL p_success and n_infeasible = 0; the worker's record writes p and its Wilson bounds."""
    from sim.methods import MethodScores
    from worker.jobs import candidate_record

    job, _, obj_id, hand_id = _job(database, n=2)
    with database.write() as s:
        queries.insert_candidates(s, job.id, _rows(obj_id, hand_id, 2))
    from db.migrate import downgrade

    downgrade(database.url, "0001")
    with database.engine.connect() as conn:
        cols = {c["name"] for c in sa.inspect(conn).get_columns("candidates")}
        assert not {"p_success", "p_success_lo", "p_success_hi", "n_infeasible"} & cols
        assert conn.execute(sa.text("SELECT count(*) FROM candidates")).scalar() == 2
        assert "trials_infeasible" not in {c["name"] for c in sa.inspect(conn).get_columns("jobs")}
    database.engine.dispose()
    assert upgrade(database.url) == head_revision()
    with database.session() as s:
        old = queries.list_candidates(s, job.id)
        assert [(c.p_success, c.p_success_lo, c.n_infeasible) for c in old] == [(None, None, 0)] * 2
        cid = old[0].id
    scores = MethodScores(db=1.0, dbu=1.0, dbu_se=0.0, p_success=1.0, p_success_ci95=(0.7225, 1.0), n_infeasible=3)
    with database.write() as s:
        assert queries.write_candidate_result(s, cid, job.id, status=CandidateStatus.done, **candidate_record(scores))
    with database.session() as s:
        c = queries.get_candidate(s, cid)
        assert (c.p_success, c.p_success_lo, c.p_success_hi, c.n_infeasible) == (1.0, 0.7225, 1.0, 3)
        pub = queries.candidate_public(c)
        assert pub["p_success_ci95"] == [0.7225, 1.0] and pub["n_infeasible"] == 3
        assert queries.job_counts(queries.get_job(s, job.id))["trials_infeasible"] == 3


def test_migration_0003_adds_provenance_and_prefilter_counts_keeping_rows(database):
    """0003 ↔ 0002 with data: downgrading drops candidates.provenance and jobs.stopped_prefilter and keeps the rows;
    upgrading again gives old rows NULL provenance and 0 pre-filter rejects; a pre-filter verdict lands in the
    provenance and the job's count."""
    job, _, obj_id, hand_id = _job(database, n=2)
    rows = [{**r, "provenance": {"sampler": "openrave", "face": "+z"}} for r in _rows(obj_id, hand_id, 2)]
    with database.write() as s:
        queries.insert_candidates(s, job.id, rows)
    from db.migrate import downgrade

    downgrade(database.url, "0002")
    with database.engine.connect() as conn:
        assert "provenance" not in {c["name"] for c in sa.inspect(conn).get_columns("candidates")}
        assert "stopped_prefilter" not in {c["name"] for c in sa.inspect(conn).get_columns("jobs")}
        assert conn.execute(sa.text("SELECT count(*) FROM candidates")).scalar() == 2
    database.engine.dispose()
    assert upgrade(database.url) == head_revision()
    with database.write() as s:
        old = queries.list_candidates(s, job.id)
        assert [c.provenance for c in old] == [None, None]
        assert queries.get_job(s, job.id).stopped_prefilter == 0
        assert queries.write_candidate_result(
            s,
            old[0].id,
            job.id,
            status=CandidateStatus.done,
            scores={},
            trials_run=0,
            stopped_early="prefilter",
            prefilter={"passed": False, "reason": "closes on air"},
        )
    with database.session() as s:
        c = queries.get_candidate(s, old[0].id)
        assert c.provenance == {"prefilter": {"passed": False, "reason": "closes on air"}}
        job = queries.get_job(s, job.id)
        assert job.stopped_prefilter == 1 and queries.job_counts(job)["stopped_prefilter"] == 1


def test_migration_0004_keeps_objects_jobs_and_candidates_and_lets_a_mesh_have_two_objects(database):
    """0004 ↔ 0003 with a job on the object (SQLite rebuilds ``objects`` with foreign keys off, then checks them):
    every row survives both ways; after 0004 the same mesh with another mass is a second object and a record can be
    stored; downgrading again refuses nothing while each mesh has one object."""
    from db.migrate import downgrade

    job, _, obj_id, hand_id = _job(database, n=2)
    with database.write() as s:
        queries.insert_candidates(s, job.id, _rows(obj_id, hand_id, 2))
    downgrade(database.url, "0003")
    with database.engine.connect() as conn:
        assert "record" not in {c["name"] for c in sa.inspect(conn).get_columns("candidates")}
        uniques = [u["column_names"] for u in sa.inspect(conn).get_unique_constraints("objects")]
        assert ["sha256"] in uniques
    database.engine.dispose()
    assert upgrade(database.url) == head_revision()
    with database.engine.connect() as conn:
        assert conn.execute(sa.text("SELECT count(*) FROM candidates")).scalar() == 2
        assert conn.execute(sa.text("SELECT count(*) FROM jobs WHERE object_id = :o"), {"o": obj_id}).scalar() == 1
        if database.dialect == "sqlite":
            assert conn.exec_driver_sql("PRAGMA foreign_key_check").fetchall() == []
            assert conn.exec_driver_sql("PRAGMA foreign_keys").scalar() == 1
    with database.write() as s:
        other, created = queries.get_or_create_object(s, sha256="ab" * 32, mesh_bytes=b"ply-bytes", mass_kg=0.5)
        assert created and other.id != obj_id
        cid = queries.list_candidates(s, job.id)[0].id
        assert queries.write_candidate_result(
            s,
            cid,
            job.id,
            status=CandidateStatus.done,
            scores={},
            trials_run=1,
            stopped_early="nominal",
            record={"grasp": {"position_m": [0.0, 0.0, 0.1]}},
        )
    with database.session() as s:
        assert queries.get_candidate(s, cid).record == {"grasp": {"position_m": [0.0, 0.0, 0.1]}}
        assert s.get_one(Job, job.id).object_id == obj_id


def test_migration_0006_adds_hand_packages_and_the_robotiq_row(database):
    """0006 ↔ 0003: downgrading drops hand_packages (uploaded hands' archives) and the robotiq_2f85 row and keeps the
    other hands and jobs; upgrading again brings both back, and a package row round-trips."""
    from db.migrate import downgrade
    from db.models import Hand, HandPackage

    job, _, _, _ = _job(database, n=1)
    downgrade(database.url, "0003")
    with database.engine.connect() as conn:
        assert "hand_packages" not in sa.inspect(conn).get_table_names()
        names = conn.execute(sa.text("SELECT name FROM hands ORDER BY name")).scalars().all()
        assert names == ["barrett", "parallel_jaw"]
        assert conn.execute(sa.text("SELECT count(*) FROM jobs")).scalar() == 1
    database.engine.dispose()
    assert upgrade(database.url) == head_revision()
    with database.write() as s:
        hand = Hand(name="uploaded", version="abc", joint_names=["opening"], spec={"source": "upload"})
        s.add(hand)
        s.flush()
        s.add(HandPackage(hand_id=hand.id, sha256="ab" * 32, archive=b"PK-bytes", n_files=3, size_bytes=10))
    with database.session() as s:
        assert queries.find_hand(s, "robotiq_2f85") is not None
        found = queries.find_hand(s, "sha256:" + "ab" * 8)
        assert found is not None and found.name == "uploaded"
        assert queries.hand_package(s, found.id).archive == b"PK-bytes"
        assert queries.find_hand(s, "abab") is None  # fewer than 12 hex digits: not an id

"""The planner query and the ``planner_grasps`` view on both dialects: one row per distinct grasp (its newest score),
thresholds on that score, job / profile / settings-hash scopes, offset and keyset pages with a total count,
provenance, and the partial indexes that keep a top-N an index walk."""

from __future__ import annotations

import time

import numpy as np
import pytest
import sqlalchemy as sa

from db import queries
from db.keys import grasp_key, settings_hash
from db.migrate import upgrade
from db.models import Candidate, CandidateStatus
from db.session import Database


@pytest.fixture(params=["sqlite", "postgres"])
def database(request, tmp_path):
    url = f"sqlite:///{tmp_path / 'planner.db'}" if request.param == "sqlite" else request.getfixturevalue("pg_url")
    upgrade(url)
    db = Database(url)
    yield db
    db.dispose()


def _pose(i: int) -> list[list[float]]:
    T = np.eye(4)
    T[:3, 3] = [0.01 * i, 0.0, 0.1]
    return T.tolist()


def _job_with_scores(db, scores: dict[int, tuple[float, float]], *, profile="default", seed=1, obj_id=None):
    """A job whose candidate i has grasp i (pose _pose(i)) and (dbu, dcu) = scores[i]; returns (job id, obj, hand)."""
    with db.write() as s:
        if obj_id is None:
            obj, _ = queries.get_or_create_object(s, sha256="cd" * 32, mesh_bytes=b"x", mass_kg=0.1, name="box")
            obj_id = obj.id
        hand = queries.get_hand(s, "barrett")
        stored = {"profile": profile, "uncertainty": {"n_samples": 4}}
        job, _ = queries.create_job(
            s, object_id=obj_id, hand_id=hand.id, settings=stored, seed=seed, n_candidates=len(scores), n_samples=4
        )
        job.software_versions = {"graspset": "test"}
        rows = [
            {
                "index": k,
                "chunk_index": 0,
                "object_id": obj_id,
                "hand_id": hand.id,
                "px": 0.01 * i,
                "py": 0.0,
                "pz": 0.1,
                "qw": 1.0,
                "qx": 0.0,
                "qy": 0.0,
                "qz": 0.0,
                "pose": _pose(i),
                "joints": {"spread": 0.0},
            }
            for k, i in enumerate(scores)
        ]
        queries.insert_candidates(s, job.id, rows)
        job_id, hand_id = job.id, hand.id
    with db.session() as s:
        cands = queries.list_candidates(s, job_id)
    for c, (dbu, dcu) in zip(cands, scores.values()):
        time.sleep(0.002)  # distinct evaluated_at
        with db.write() as s:
            queries.write_candidate_result(
                s,
                c.id,
                job_id,
                status=CandidateStatus.done,
                scores={"dbu": dbu, "dcu": dcu, "p_success": dbu, "p_success_lo": dbu - 0.2},
                trials_run=5,
                stopped_early=None,
            )
    return job_id, obj_id, hand_id


def _grasp_of(c: Candidate) -> int:
    return round(c.px / 0.01)


def test_newest_score_wins_and_thresholds_apply_to_it(database):
    old, oid, hid = _job_with_scores(database, {0: (1.0, 0.9), 1: (0.95, 0.8), 2: (0.5, 0.99)})
    new, *_ = _job_with_scores(database, {1: (0.2, 0.1), 3: (0.92, 0.7)}, obj_id=oid)
    with database.session() as s:
        page = queries.planner_query(s, oid, hid, order_by="dcu")
        assert [(_grasp_of(c), c.job_id) for c in page.rows] == [(2, old), (0, old), (3, new), (1, new)]
        assert page.total == 4 and set(page.jobs) == {old, new}
        # Grasp 1's newest DbU is 0.2: a threshold drops it, never falling back to its older 0.95.
        page = queries.planner_query(s, oid, hid, order_by="dcu", min_scores={"dbu": 0.9})
        assert [_grasp_of(c) for c in page.rows] == [0, 3] and page.total == 2
        # Every evaluation, or one job's scores.
        assert queries.planner_query(s, oid, hid, distinct=False).total == 5
        page = queries.planner_query(s, oid, hid, job_id=old, order_by="dbu")
        assert [_grasp_of(c) for c in page.rows] == [0, 1, 2]
        # The flags: one newest row per grasp key.
        keys = s.execute(
            sa.select(Candidate.grasp_key, sa.func.count()).where(Candidate.is_latest).group_by(Candidate.grasp_key)
        ).all()
        assert len(keys) == 4 and all(n == 1 for _, n in keys)
        assert keys and {k for k, _ in keys} == {grasp_key(_pose(i), {"spread": 0.0}) for i in range(4)}


def test_profile_and_settings_hash_scope_the_newest_score(database):
    a, oid, hid = _job_with_scores(database, {0: (0.95, 0.9), 1: (0.93, 0.6)}, profile="paper")
    b, *_ = _job_with_scores(database, {0: (0.1, 0.1)}, obj_id=oid)
    with database.session() as s:
        # Over all jobs grasp 0's newest (default-profile) score is 0.1; within the paper profile it is 0.9.
        assert [(_grasp_of(c), c.job_id) for c in queries.planner_query(s, oid, hid).rows] == [(1, a), (0, b)]
        page = queries.planner_query(s, oid, hid, profile="paper")
        assert [(_grasp_of(c), c.job_id) for c in page.rows] == [(0, a), (1, a)] and page.total == 2
        h = settings_hash({"profile": "paper", "uncertainty": {"n_samples": 4}})
        assert queries.get_job(s, a).settings_hash == h and queries.get_job(s, b).settings_hash != h
        assert [c.job_id for c in queries.planner_query(s, oid, hid, settings_hash=h).rows] == [a, a]
        assert queries.planner_query(s, oid, hid, profile="paper", min_scores={"dbu": 0.94}).total == 1


def test_pages_by_offset_and_cursor_cover_every_row_once(database):
    scores = {i: (0.9, round(0.5 + 0.01 * (i % 7), 2)) for i in range(23)}  # many ties on dcu
    _, oid, hid = _job_with_scores(database, scores)
    with database.session() as s:
        full = [c.id for c in queries.planner_query(s, oid, hid, limit=100).rows]
        assert len(full) == 23
        by_offset = [
            c.id for off in range(0, 23, 5) for c in queries.planner_query(s, oid, hid, limit=5, offset=off).rows
        ]
        assert by_offset == full
        got, after = [], None
        while True:
            page = queries.planner_query(s, oid, hid, limit=5, after=after)
            got += [c.id for c in page.rows]
            assert page.total == 23
            if len(page.rows) < 5:
                break
            last = page.rows[-1]
            after = (last.dcu, last.id)
        assert got == full


def test_view_lists_the_newest_scores_with_provenance_and_top_n_uses_the_partial_index(database):
    old, oid, hid = _job_with_scores(database, {0: (1.0, 0.9), 1: (0.95, 0.8)})
    new, *_ = _job_with_scores(database, {1: (0.9, 0.3)}, obj_id=oid, seed=5)
    sql = (
        "SELECT candidate_id, job_id, seed, settings_hash, profile, hand, dcu FROM planner_grasps "
        f"WHERE object_id = {oid} AND hand = 'barrett' AND dbu >= 0.5 ORDER BY dcu DESC LIMIT 30"
    )
    with database.session() as s:
        rows = s.execute(sa.text(sql)).all()
        assert [(r.job_id, r.seed, r.dcu) for r in rows] == [(old, 1, 0.9), (new, 5, 0.3)]
        assert all(r.settings_hash and r.profile == "default" and r.hand == "barrett" for r in rows)
        stmt = (
            sa.select(Candidate.id)
            .where(Candidate.object_id == oid, Candidate.hand_id == hid, Candidate.is_latest == sa.true())
            .where(Candidate.dbu >= 0.9, Candidate.dcu.is_not(None))
            .order_by(Candidate.dcu.desc(), Candidate.id.desc())
            .limit(30)
        )
        compiled = str(stmt.compile(s.get_bind(), compile_kwargs={"literal_binds": True}))
        if database.engine.dialect.name == "sqlite":
            plans = [" ".join(map(str, s.execute(sa.text("EXPLAIN QUERY PLAN " + q)))) for q in (compiled, sql)]
        else:
            s.execute(sa.text("SET enable_seqscan = off"))  # a tiny table would otherwise be scanned
            plans = [" ".join(map(str, s.execute(sa.text("EXPLAIN " + q)))) for q in (compiled, sql)]
    for plan in plans:  # a newest-score partial index (which one: the planner picks by cost), never a table scan
        assert "ix_candidates_latest_" in plan, plan
        assert "SCAN candidates" not in plan and "Seq Scan on candidates" not in plan, plan


def test_the_rest_planner_query_pages_with_cursors_and_carries_provenance(tmp_path, box_mesh):
    from fastapi.testclient import TestClient

    from service.app import create_app
    from tests.unit.test_api_surface import RecordingExecutor, _finished_job, _object_id
    from worker.settings import Settings

    settings = Settings(database_url=f"sqlite:///{tmp_path}/api.db", redis_url=None, cache_dir=tmp_path / "cache")
    app = create_app(settings, executor=RecordingExecutor(), dashboard=False)
    with TestClient(app) as client:
        oid = _object_id(client, box_mesh)
        job_id, _ = _finished_job(app, oid)
        url = f"/v1/objects/{oid}/grasps"
        first = client.get(url, params={"hand": "barrett", "order_by": "dbu", "limit": 2}).json()
        assert first["count"] == 5 and [g["candidate_index"] for g in first["data"]] == [4, 3]
        row = first["data"][0]
        assert row["job_id"] == job_id and row["seed"] == 1 and row["hand"] == "barrett" and row["object_id"] == oid
        assert len(row["settings_hash"]) == 64 and row["profile"] == "default" and row["grasp_key"]
        assert row["evaluated_at"] and "software_versions" in row
        pages, cursor = [first], first["next_cursor"]
        while cursor:
            page = client.get(url, params={"hand": "barrett", "order_by": "dbu", "limit": 2, "cursor": cursor}).json()
            pages.append(page)
            cursor = page["next_cursor"]
        assert [g["candidate_index"] for p in pages for g in p["data"]] == [4, 3, 2, 1, 0]
        off = client.get(url, params={"hand": "barrett", "order_by": "dbu", "limit": 2, "offset": 2}).json()
        assert [g["candidate_index"] for g in off["data"]] == [2, 1]
        for params in (
            {"cursor": "not-a-cursor"},
            {"cursor": first["next_cursor"], "order_by": "dcu"},  # a cursor of another query
            {"cursor": first["next_cursor"], "offset": 2},
        ):
            r = client.get(url, params={"hand": "barrett", "order_by": "dbu", "limit": 2, **params})
            assert r.status_code == 422 and r.json()["type"] == "urn:graspset:problem:bad-cursor", r.text
        assert client.get(url, params={"hand": "barrett", "job_id": "f" * 32}).json()["count"] == 0
        assert client.get(url, params={"hand": "barrett", "profile": "paper"}).json()["count"] == 0
        assert client.get(url, params={"hand": "barrett", "settings_hash": "x"}).status_code == 422


def test_migration_0005_backfills_keys_flags_and_hashes_of_existing_rows(database):
    from db.migrate import downgrade, head_revision

    old, oid, hid = _job_with_scores(database, {0: (1.0, 0.9), 1: (0.95, 0.8)})
    new, *_ = _job_with_scores(database, {1: (0.2, 0.1)}, obj_id=oid)
    downgrade(database.url, "0003")
    with database.engine.connect() as conn:
        assert "grasp_key" not in {c["name"] for c in sa.inspect(conn).get_columns("candidates")}
        assert "planner_grasps" not in sa.inspect(conn).get_view_names()
    database.engine.dispose()
    assert upgrade(database.url) == head_revision()
    with database.session() as s:
        rows = s.execute(
            sa.select(Candidate.job_id, Candidate.grasp_key, Candidate.is_latest).order_by(Candidate.id)
        ).all()
        keys = [grasp_key(_pose(i), {"spread": 0.0}) for i in (0, 1, 1)]
        assert [(r.job_id, r.grasp_key, r.is_latest) for r in rows] == [
            (old, keys[0], True),
            (old, keys[1], False),
            (new, keys[2], True),
        ]
        stored = {"profile": "default", "uncertainty": {"n_samples": 4}}
        assert queries.get_job(s, old).settings_hash == settings_hash(stored)
        assert queries.get_job(s, old).profile == "default"
        view = s.execute(sa.text(f"SELECT job_id, dcu FROM planner_grasps WHERE object_id = {oid} ORDER BY dcu")).all()
        assert [(r.job_id, r.dcu) for r in view] == [(new, 0.1), (old, 0.9)]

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


def test_count_limit_caps_the_total_and_says_when_more_match(database):
    a, oid, hid = _job_with_scores(database, {i: (0.95, 0.5 + 0.01 * i) for i in range(12)}, profile="paper")
    with database.session() as s:
        for kw in ({}, {"profile": "paper"}, {"job_id": a}, {"distinct": False}):
            exact = queries.planner_query(s, oid, hid, **kw)
            assert (exact.total, exact.total_is_lower_bound) == (12, False), kw
            for cap, want in ((5, (5, True)), (11, (11, True)), (12, (12, False)), (100, (12, False)), (0, (0, True))):
                page = queries.planner_query(s, oid, hid, count_limit=cap, **kw)
                assert (page.total, page.total_is_lower_bound) == want, (kw, cap)
                assert [c.id for c in page.rows] == [c.id for c in exact.rows]  # the page itself is not capped
        for cap, want in ((3, (2, False)), (2, (2, False)), (1, (1, True))):  # thresholds apply before the cap
            page = queries.planner_query(s, oid, hid, min_scores={"dcu": 0.595}, count_limit=cap)
            assert (page.total, page.total_is_lower_bound) == want, cap
        page = queries.planner_query(s, oid, hid, min_scores={"dbu": 0.99}, count_limit=3)
        assert (page.total, page.total_is_lower_bound, page.rows) == (0, False, [])


def _count_sql(database, **kw) -> list[tuple[str, object]]:
    """The count statements (SQL, parameters) that ``planner_query`` sends."""
    seen: list[tuple[str, object]] = []

    def grab(conn, cursor, statement, parameters, context, executemany):
        if "count(" in statement.lower():
            seen.append((statement, parameters))

    sa.event.listen(database.engine, "before_cursor_execute", grab)
    try:
        with database.session() as s:
            queries.planner_query(s, kw.pop("oid"), kw.pop("hid"), **kw)
    finally:
        sa.event.remove(database.engine, "before_cursor_execute", grab)
    return seen


def test_the_count_of_a_newest_score_query_reads_only_an_index(database):
    """The total of the default query shape (order by one planner score, thresholds on others) is counted from a
    newest-score index that holds the other scores (migration 0007), never from the table rows."""
    _, oid, hid = _job_with_scores(database, {i: (0.5 + 0.04 * i, 0.3 + 0.05 * i) for i in range(12)})
    pg = database.engine.dialect.name == "postgresql"
    if pg:  # index-only scans need the visibility map that (auto)vacuum sets
        with database.engine.connect().execution_options(isolation_level="AUTOCOMMIT") as conn:
            conn.execute(sa.text("VACUUM ANALYZE candidates"))
    shapes = [
        {"order_by": "dcu", "min_scores": {"dbu": 0.9}},
        {"order_by": "dcu", "min_scores": {"dbu": 0.6, "p_success_lo": 0.3}},
        {"order_by": "p_success_lo", "min_scores": {"p_success_lo": 0.5}},
        {"order_by": "dbu", "min_scores": {"dcu": 0.5, "p_success": 0.6}, "count_limit": 1000},
    ]
    for shape in shapes:
        ((sql, params),) = _count_sql(database, oid=oid, hid=hid, **shape)
        with database.engine.connect() as conn:
            if pg:
                conn.exec_driver_sql("SET enable_seqscan = off")
                conn.exec_driver_sql("SET enable_bitmapscan = off")
                plan = " ".join(str(r[0]) for r in conn.exec_driver_sql("EXPLAIN " + sql, params))
                assert "Index Only Scan using ix_candidates_latest_" in plan, (shape, plan)
            else:
                plan = " ".join(str(r[-1]) for r in conn.exec_driver_sql("EXPLAIN QUERY PLAN " + sql, params))
                assert "USING INDEX ix_candidates_latest_" in plan, (shape, plan)
                # SQLite's plan says "INDEX", not "COVERING INDEX", for a partial index whose predicate column is not
                # in the index; the bytecode tells: no column is read from the table's cursor (its seek, deferred
                # until a table column is read, never happens).
                table = conn.exec_driver_sql("SELECT rootpage FROM sqlite_master WHERE name = 'candidates'").scalar()
                ops = list(conn.exec_driver_sql("EXPLAIN " + sql, params))  # addr, opcode, p1, p2, …
                on_table = {op[2] for op in ops if op[1] == "OpenRead" and op[3] == table}
                reads = [op for op in ops if op[1] == "Column" and op[2] in on_table]
                assert on_table and not reads, (shape, reads)


def test_the_view_by_hand_id_from_a_subquery_walks_the_index_without_sorting(database):
    """The README's view query: ``hand_id = (SELECT id FROM hands WHERE name = …)`` is a constant to PostgreSQL's
    planner, so a top-N walks ix_candidates_latest_dcu in order (a filter on the joined hand *name* sorts every
    match instead: 2 s on 10^6 rows, benchmarks/results/planner_query.json)."""
    _, oid, _ = _job_with_scores(database, {i: (0.95, 0.5 + 0.01 * i) for i in range(12)})
    sql = (
        "SELECT candidate_id, dcu FROM planner_grasps WHERE object_id = :o AND hand_id = (SELECT id FROM hands "
        "WHERE name = 'barrett') AND dbu >= 0.9 ORDER BY dcu DESC LIMIT 5"
    )
    with database.session() as s:
        rows = s.execute(sa.text(sql), {"o": oid}).all()
        assert [round(r.dcu, 6) for r in rows] == [0.61, 0.6, 0.59, 0.58, 0.57]
        literal = sql.replace(":o", str(oid))
        if database.engine.dialect.name == "sqlite":
            plan = " ".join(str(r[-1]) for r in s.execute(sa.text("EXPLAIN QUERY PLAN " + literal)))
            assert "ix_candidates_latest_dcu" in plan and "TEMP B-TREE" not in plan, plan
        else:
            s.execute(sa.text("SET enable_seqscan = off"))
            s.execute(sa.text("SET enable_bitmapscan = off"))
            plan = " ".join(str(r[0]) for r in s.execute(sa.text("EXPLAIN " + literal)))
            assert "Index Scan Backward using ix_candidates_latest_dcu" in plan and "Sort" not in plan, plan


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
        assert first["count_is_lower_bound"] is False
        capped = client.get(url, params={"hand": "barrett", "order_by": "dbu", "limit": 2, "count_limit": 3}).json()
        assert (capped["count"], capped["count_is_lower_bound"]) == (3, True) and len(capped["data"]) == 2
        for bad in (-1, 1_000_001):
            r = client.get(url, params={"hand": "barrett", "count_limit": bad})
            assert r.status_code == 422, r.text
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


def test_migration_0007_widens_the_newest_score_indexes_and_downgrades_back(database):
    """0007 ↔ 0006: each ix_candidates_latest_<col> gains the other three planner scores, keeps its partial
    predicate, and gets its old four columns back on downgrade; the rows and the query answers are unchanged."""
    from db.migrate import downgrade, head_revision

    _, oid, hid = _job_with_scores(database, {i: (0.9 + 0.001 * i, 0.5 + 0.01 * i) for i in range(6)})

    def latest_indexes() -> dict[str, list[str]]:
        with database.engine.connect() as conn:
            found = sa.inspect(conn).get_indexes("candidates")
        return {ix["name"]: list(ix["column_names"]) for ix in found if ix["name"].startswith("ix_candidates_latest_")}

    scores = ("dcu", "dbu", "p_success", "p_success_lo")
    widened = {f"ix_candidates_latest_{c}": ["object_id", "hand_id", c, "id", *(x for x in scores if x != c)]
               for c in scores}  # fmt: skip
    assert latest_indexes() == widened
    database.engine.dispose()
    downgrade(database.url, "0006")
    assert latest_indexes() == {f"ix_candidates_latest_{c}": ["object_id", "hand_id", c, "id"] for c in scores}
    with database.session() as s:
        assert queries.planner_query(s, oid, hid, min_scores={"dbu": 0.903}).total == 3
    database.engine.dispose()
    assert upgrade(database.url) == head_revision()
    assert latest_indexes() == widened
    with database.session() as s:
        page = queries.planner_query(s, oid, hid, min_scores={"dbu": 0.903})
        assert page.total == 3 and [_grasp_of(c) for c in page.rows] == [5, 4, 3]

"""The planner query on 10^6 candidate rows, SQLite and PostgreSQL: p50/p99 latency of each query shape.

Builds a throwaway database per dialect (a SQLite file in a temporary directory; a new PostgreSQL database on the
server of ``--pg-admin-url``, default ``GRASPSET_TEST_PG_URL`` or ``postgresql+psycopg://postgres@127.0.0.1:5432/
postgres``, dropped at the end), creates the schema with the real migrations (indexes and the ``planner_grasps``
view included), bulk-inserts synthetic jobs and candidates and ANALYZEs. Nothing else is touched.

Layout (defaults): ``--rows`` candidates in jobs of 1000 over ``--objects`` objects × 2 hands; half of all rows
belong to one "hot" object/hand (the worst case for one planner query: 5·10^5 rows), the rest spread evenly.
Every job re-scores ``--rescored`` of its candidates from earlier jobs of the same object/hand (same grasp key), so
the distinct-grasp rule has work to do; one job in four uses the ``paper`` profile. The ``is_latest`` flags are set
as the workers set them (newest evaluation per grasp key). Scores are uniform in [0, 1].

Each query shape runs ``--repeats`` times with varied thresholds, through :func:`db.queries.planner_query` (what
``GET /v1/objects/{id}/grasps`` calls; ``*_with_total`` counts exactly, ``*_with_total_capped`` up to the API's
default ``count_limit``) or, for ``view_top30*``, plain SQL on the view (by hand name; by hand id from a subquery).
PostgreSQL gets ``VACUUM ANALYZE`` after the bulk load (what autovacuum does to an insert-only table).

    .venv/bin/python benchmarks/planner_query.py --json                      # 10^6 rows, both dialects
    .venv/bin/python benchmarks/planner_query.py --rows 100000 --dialects sqlite
"""

from __future__ import annotations

import argparse
import json
import os
import random
import statistics
import sys
import tempfile
import time
import uuid
from datetime import UTC, datetime, timedelta

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)

JOB_SIZE = 1000
#: The API's default planner count limit (service.api.objects.PLANNER_COUNT_LIMIT; the benchmark does not import
#: the service): the ``*_capped`` shapes count as ``GET /v1/objects/{id}/grasps`` does by default.
API_COUNT_LIMIT = 1000


def _layout(rows: int, objects: int, rescored: float, seed: int):
    """Yield ``(job, candidate tuples)`` in time order; candidate ids are dense from 1. A candidate tuple is
    ``(id, index, grasp key, px, py, pz, pose JSON, joints JSON, dbu, dcu, p, p_lo, p_hi, evaluated_at)``. Grasp
    keys are synthetic (a counter in hex: only their identity matters to the query)."""
    rng = random.Random(seed)
    n_jobs = max(1, rows // JOB_SIZE)
    pairs = [(o, h) for o in range(1, objects + 1) for h in (1, 2)]
    hot = pairs[0]
    pools: dict[tuple[int, int], list[tuple]] = {p: [] for p in pairs}
    t0 = datetime(2026, 1, 1, tzinfo=UTC)
    cid = n_keys = 0
    for j in range(n_jobs):
        pair = hot if j % 2 == 0 else pairs[1 + (j // 2) % (len(pairs) - 1)]
        job = {
            "id": uuid.UUID(int=rng.getrandbits(128)).hex,
            "object_id": pair[0],
            "hand_id": pair[1],
            "seed": j,
            "profile": "paper" if (j // 2) % 4 == 1 else "default",
            "created_at": t0 + timedelta(minutes=j),
        }
        pool = pools[pair]
        cands = []
        for i in range(JOB_SIZE):
            cid += 1
            if pool and rng.random() < rescored:
                grasp = pool[rng.randrange(len(pool))]
            else:
                n_keys += 1
                x, y, z = rng.uniform(-0.1, 0.1), rng.uniform(-0.1, 0.1), rng.uniform(0.05, 0.2)
                pose = f"[[1.0,0.0,0.0,{x!r}],[0.0,1.0,0.0,{y!r}],[0.0,0.0,1.0,{z!r}],[0.0,0.0,0.0,1.0]]"
                grasp = (f"{n_keys:032x}", x, y, z, pose, f'{{"spread":{rng.uniform(0, 3)!r}}}')
                pool.append(grasp)
            p = rng.random()
            cands.append(
                (cid, i, *grasp, rng.random(), rng.random(), p, max(0.0, p - 0.2), min(1.0, p + 0.2),
                 job["created_at"] + timedelta(seconds=i))
            )  # fmt: skip
        yield job, cands


def _build(url: str, dialect: str, args) -> dict:
    import sqlalchemy as sa

    from db.keys import settings_hash
    from db.migrate import upgrade

    upgrade(url)
    engine = sa.create_engine(url)
    t_insert = time.perf_counter()
    latest: dict[tuple[int, int, str], int] = {}
    with engine.begin() as conn:
        for o in range(1, args.objects + 1):
            conn.execute(
                sa.text(
                    "INSERT INTO objects (id, sha256, name, units_in, mesh_format, mesh_bytes, n_vertices, n_faces, "
                    "mass_kg, mu_hand, mu_table, rest, created_at) VALUES (:id, :sha, :name, 'm', 'ply', :b, 0, 0, "
                    "0.1, 0.5, 0.3, 'as-is', :t)"
                ),
                {"id": o, "sha": f"{o:064x}", "name": f"obj{o}", "b": b"x", "t": datetime.now(UTC)},
            )
    # The candidates' secondary indexes are dropped for the bulk insert and created again after it (the same DDL).
    with engine.begin() as conn:
        if dialect == "sqlite":
            ddl = conn.execute(sa.text("SELECT name, sql FROM sqlite_master WHERE type = 'index' AND "
                                       "tbl_name = 'candidates' AND name LIKE 'ix_candidates_%'")).all()  # fmt: skip
        else:
            ddl = conn.execute(sa.text("SELECT indexname, indexdef FROM pg_indexes WHERE tablename = 'candidates' "
                                       "AND indexname LIKE 'ix_candidates_%'")).all()  # fmt: skip
        for name, _ in ddl:
            conn.execute(sa.text(f"DROP INDEX {name}"))
    raw = engine.raw_connection()
    try:
        cur = raw.cursor()
        if dialect == "sqlite":  # a throwaway file: no journal, no fsync
            cur.execute("PRAGMA journal_mode = OFF")
            cur.execute("PRAGMA synchronous = OFF")
        job_rows, cand_rows = [], []
        for job, cands in _layout(args.rows, args.objects, args.rescored, args.seed):
            stored = {"profile": job["profile"], "uncertainty": {"n_samples": 100}}
            job_rows.append(
                (job["id"], job["object_id"], job["hand_id"], json.dumps(stored), "succeeded", job["seed"],
                 settings_hash(stored), job["profile"], json.dumps({"graspset": "bench"}), job["created_at"])
            )  # fmt: skip
            for c in cands:
                latest[(job["object_id"], job["hand_id"], c[2])] = c[0]
                # id, job, index, chunk, object, hand, status, px..qz, pose, joints, dbu, dcu, p, lo, hi,
                # trials_run, n_diverged, n_infeasible, evaluated_at, grasp_key
                cand_rows.append(
                    (c[0], job["id"], c[1], c[1] // 10, job["object_id"], job["hand_id"], "done",
                     c[3], c[4], c[5], 1.0, 0.0, 0.0, 0.0, c[6], c[7], c[8], c[9], c[10], c[11], c[12],
                     11, 0, 0, c[13], c[2])
                )  # fmt: skip
        latest_ids = set(latest.values())
        job_cols = (
            "id, object_id, hand_id, settings, status, seed, settings_hash, profile, software_versions, created_at"
        )
        cand_cols = (
            'id, job_id, "index", chunk_index, object_id, hand_id, status, px, py, pz, qw, qx, qy, qz, pose, joints, '
            "dbu, dcu, p_success, p_success_lo, p_success_hi, trials_run, n_diverged, n_infeasible, evaluated_at, "
            "grasp_key, is_latest"
        )
        extra_job = (", chunk_size, n_chunks, candidates_planned, candidates_done, stopped_prefilter, stopped_nominal, "
                     "stopped_stage2, ran_full, candidates_failed, trials_planned, trials_done, trials_infeasible, "
                     "progress, cancel_requested, updated_at")  # fmt: skip
        if dialect == "sqlite":
            cur.executemany(
                f"INSERT INTO jobs ({job_cols}{extra_job}) VALUES ({', '.join('?' * 10)}, 10, 100, 1000, 1000, 0, 0, "
                "0, 0, 0, 101000, 11000, 0, 1.0, 0, ?)",
                [
                    (*r[:9], r[9].replace(tzinfo=None).isoformat(" "), r[9].replace(tzinfo=None).isoformat(" "))
                    for r in job_rows
                ],
            )
            for k in range(0, len(cand_rows), 50_000):
                cur.executemany(
                    f"INSERT INTO candidates ({cand_cols}) VALUES ({', '.join('?' * 27)})",
                    [(*r[:24], r[24].replace(tzinfo=None).isoformat(" "), r[25], int(r[0] in latest_ids))
                     for r in cand_rows[k : k + 50_000]],
                )  # fmt: skip
            raw.commit()
            t_index = time.perf_counter()
            for _, sql in ddl:
                cur.execute(sql)
            raw.commit()
            index_s = time.perf_counter() - t_index
            cur.execute("ANALYZE")
            raw.commit()
        else:
            with cur.copy(f"COPY jobs ({job_cols}, chunk_size, n_chunks, candidates_planned, candidates_done, "
                          "stopped_prefilter, stopped_nominal, stopped_stage2, ran_full, candidates_failed, "
                          "trials_planned, trials_done, trials_infeasible, progress, cancel_requested, updated_at) "
                          "FROM STDIN") as cp:  # fmt: skip
                for r in job_rows:
                    cp.write_row((*r, 10, 100, 1000, 1000, 0, 0, 0, 0, 0, 101000, 11000, 0, 1.0, False, r[9]))
            with cur.copy(f"COPY candidates ({cand_cols}) FROM STDIN") as cp:
                for r in cand_rows:
                    cp.write_row((*r, r[0] in latest_ids))
            raw.commit()
            t_index = time.perf_counter()
            for _, sql in ddl:
                cur.execute(sql)
            raw.commit()
            index_s = time.perf_counter() - t_index
            # VACUUM as autovacuum would after a bulk insert (PostgreSQL >= 13 vacuums insert-only tables): it sets
            # the visibility map that index-only scans (the planner count) need; ANALYZE alone leaves it empty.
            pg = raw.driver_connection
            pg.autocommit = True
            pg.execute("VACUUM ANALYZE")
            pg.autocommit = False
    finally:
        raw.close()
    built = {
        "insert_s": round(time.perf_counter() - t_insert, 1),
        "index_build_s": round(index_s, 1),
        "indexes": sorted(name for name, _ in ddl),
        "distinct_grasps": len(latest),
    }
    engine.dispose()
    return built


def _time(fn, repeats: int, budget_s: float) -> dict:
    """``repeats`` timed runs of ``fn(r)`` (after one warm-up), fewer (at least 5) once ``budget_s`` is spent."""
    out, n = [], None
    fn(0)  # warm the caches once
    start = time.perf_counter()
    for r in range(repeats):
        t = time.perf_counter()
        n = fn(r)
        out.append((time.perf_counter() - t) * 1000.0)
        if r >= 4 and time.perf_counter() - start > budget_s:
            break
    out.sort()
    return {
        "p50_ms": round(statistics.median(out), 3),
        "p99_ms": round(out[min(len(out) - 1, int(round(0.99 * (len(out) - 1))))], 3),
        "mean_ms": round(statistics.fmean(out), 3),
        "runs": len(out),
        "rows": n,
    }


def _queries(url: str, dialect: str, args) -> dict:
    import sqlalchemy as sa

    from db import queries
    from db.session import Database

    db = Database(url)
    hot, cold = (1, 1), (2, 2)
    rng = random.Random(1)
    thresholds = [round(0.5 + 0.45 * rng.random(), 3) for _ in range(args.repeats + 1)]
    with db.session() as s:
        job_ids = [j for (j,) in s.execute(sa.text("SELECT id FROM jobs WHERE object_id = 1 AND hand_id = 1"))]

        def pq(pair, with_total=False, count_limit=None, **kw):
            def run(r):
                given = {k: (v(r) if callable(v) else v) for k, v in kw.items()}
                page = queries.planner_query(
                    s, pair[0], pair[1], with_total=with_total, count_limit=count_limit, **given
                )
                return len(page.rows)

            return run

        cursor_page = queries.planner_query(s, 1, 1, limit=300, min_scores={"dbu": 0.9}, with_total=False).rows[-1]
        view_text = (
            "SELECT * FROM planner_grasps WHERE object_id = {o} AND hand = 'barrett' AND dbu >= {t} "
            "ORDER BY dcu DESC LIMIT 30"
        )
        view_sql = sa.text(view_text.format(o=":o", t=":t"))
        # The same by hand id from a scalar subquery: a constant to PostgreSQL's planner (an InitPlan), so it walks
        # ix_candidates_latest_dcu in order and stops after 30 rows instead of sorting every match.
        view_id_sql = sa.text(view_text.replace("hand = 'barrett'", "hand_id = (SELECT id FROM hands WHERE name = "
                                                "'barrett')").format(o=":o", t=":t"))  # fmt: skip
        shapes = {
            "top30_dcu_min_dbu_hot": pq(hot, min_scores=lambda r: {"dbu": thresholds[r]}),
            "top30_dcu_min_dbu_hot_with_total": pq(hot, True, min_scores=lambda r: {"dbu": thresholds[r]}),
            "top30_dcu_min_dbu_hot_with_total_capped": pq(
                hot, True, API_COUNT_LIMIT, min_scores=lambda r: {"dbu": thresholds[r]}
            ),
            "top30_dcu_min_dbu_cold_with_total": pq(cold, True, min_scores=lambda r: {"dbu": thresholds[r]}),
            "top30_p_lo_min_p_lo_hot": pq(
                hot, order_by="p_success_lo", min_scores=lambda r: {"p_success_lo": thresholds[r] - 0.2}
            ),
            "page_after_cursor_hot": pq(hot, min_scores={"dbu": 0.9}, after=(cursor_page.dcu, cursor_page.id)),
            "page_offset_300_hot": pq(hot, min_scores={"dbu": 0.9}, offset=300),
            "top30_profile_paper_hot": pq(hot, profile="paper", min_scores=lambda r: {"dbu": thresholds[r]}),
            "top30_profile_paper_hot_with_total": pq(
                hot, True, profile="paper", min_scores=lambda r: {"dbu": thresholds[r]}
            ),
            "top30_profile_paper_hot_with_total_capped": pq(
                hot, True, API_COUNT_LIMIT, profile="paper", min_scores=lambda r: {"dbu": thresholds[r]}
            ),
            "top30_one_job_with_total": pq(hot, True, job_id=lambda r: job_ids[r % len(job_ids)]),
            "view_top30_hot": lambda r: len(s.execute(view_sql, {"o": 1, "t": thresholds[r]}).all()),
            "view_top30_hot_hand_subquery": lambda r: len(s.execute(view_id_sql, {"o": 1, "t": thresholds[r]}).all()),
        }
        results = {name: _time(fn, args.repeats, args.budget_s) for name, fn in shapes.items()}
        explain = "EXPLAIN QUERY PLAN " if dialect == "sqlite" else "EXPLAIN "
        stmt = (
            "SELECT id FROM candidates WHERE object_id = 1 AND hand_id = 1 AND "
            + ("is_latest = 1" if dialect == "sqlite" else "is_latest = true")
            + " AND dbu >= 0.9 AND dcu IS NOT NULL ORDER BY dcu DESC, id DESC LIMIT 30"
        )
        plan = [" ".join(str(x) for x in row) for row in s.execute(sa.text(explain + stmt))]
        view_id_plan = [
            " ".join(str(x) for x in row)
            for row in s.execute(sa.text(explain + str(view_id_sql).replace(":o", "1").replace(":t", "0.9")))
        ]
        view_plan = [
            " ".join(str(x) for x in row) for row in s.execute(sa.text(explain + view_text.format(o=1, t=0.9)))
        ]
        counts = list(
            s.execute(
                sa.text(
                    "SELECT (SELECT count(*) FROM candidates), (SELECT count(*) FROM candidates WHERE is_latest = "
                    + ("1" if dialect == "sqlite" else "true")
                    + "), (SELECT count(*) FROM candidates "
                    "WHERE object_id = 1 AND hand_id = 1)"
                )
            ).one()
        )
    db.dispose()
    return {
        "queries": results,
        "plan_top30": plan,
        "plan_view_top30": view_plan,
        "plan_view_top30_hand_subquery": view_id_plan,
        "counts": dict(zip(("rows", "latest_rows", "hot_rows"), counts)),
    }


def run_sqlite(args) -> dict:
    with tempfile.TemporaryDirectory(prefix="graspset-bench-") as tmp:
        url = f"sqlite:///{tmp}/bench.db"
        built = _build(url, "sqlite", args)
        out = _queries(url, "sqlite", args)
        out["build"] = built
        out["db_bytes"] = os.path.getsize(f"{tmp}/bench.db")
        return out


def run_postgres(args) -> dict:
    import sqlalchemy as sa

    admin = sa.create_engine(args.pg_admin_url, isolation_level="AUTOCOMMIT")
    name = f"graspset_bench_{uuid.uuid4().hex[:10]}"
    with admin.connect() as conn:
        conn.execute(sa.text(f'CREATE DATABASE "{name}"'))
    url = admin.url.set(database=name).render_as_string(hide_password=False)
    try:
        built = _build(url, "postgresql", args)
        out = _queries(url, "postgresql", args)
        out["build"] = built
        with sa.create_engine(url).connect() as conn:
            out["db_bytes"] = conn.execute(sa.text("SELECT pg_database_size(current_database())")).scalar()
            out["server_version"] = conn.execute(sa.text("SHOW server_version")).scalar()
        return out
    finally:
        with admin.connect() as conn:
            conn.execute(sa.text(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)'))
        admin.dispose()


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--rows", type=int, default=1_000_000, help="candidate rows (default 10^6)")
    p.add_argument("--objects", type=int, default=20)
    p.add_argument("--rescored", type=float, default=0.3, help="share of a job's candidates re-scoring a grasp")
    p.add_argument("--repeats", type=int, default=200, help="timed runs per query shape")
    p.add_argument("--budget-s", type=float, default=20.0, help="a shape stops after this many seconds (≥ 5 runs)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--dialects", default="sqlite,postgresql")
    p.add_argument(
        "--pg-admin-url",
        default=os.environ.get("GRASPSET_TEST_PG_URL") or "postgresql+psycopg://postgres@127.0.0.1:5432/postgres",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object (default: the same, indented)")
    args = p.parse_args(argv)
    import sqlite3

    out: dict = {
        "rows": args.rows,
        "objects": args.objects,
        "hands": 2,
        "rescored": args.rescored,
        "repeats": args.repeats,
        "budget_s": args.budget_s,
        "sqlite_version": sqlite3.sqlite_version,
        "load_avg": list(os.getloadavg()),
        "cpus": os.cpu_count(),
    }
    for d in args.dialects.split(","):
        out[d] = run_sqlite(args) if d == "sqlite" else run_postgres(args)
    print(json.dumps(out) if args.json else json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

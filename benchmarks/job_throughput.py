"""Job throughput: one grasp-set job (mug, Barrett, 200 candidates × 20 samples by default) through the real
service path — SQL store + queue + worker processes — with 1 and 2 workers, against the same trials in a bare
in-process loop in the same run.

    .venv/bin/python benchmarks/job_throughput.py --json                    # RQ if GRASPSET_REDIS_URL is set
    .venv/bin/python benchmarks/job_throughput.py --json --executor local   # embedded process pool, no Redis

Reported: wall time and trials/s per worker count, the queue + DB overhead per trial relative to the bare loop
(``(wall_1 − bare) / trials``; target ≤ 5 %), and the 2-worker speed-up (target ≥ 1.4×). The bare loop samples
the same candidates and evaluates each with ``candidate_rng(seed, i)``, so it runs exactly the trials the job runs
(checked). Timings are wall-clock on a shared machine: repeat with ``--repeats`` and read the medians.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
import uuid
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def make_mug():
    """The test suite's generated mug (seed Table I: plastic mug, 80 g): tests/conftest.make_mug."""
    from tests.conftest import make_mug as _make_mug

    return _make_mug()


def bare_loop(obj, hand, body: dict) -> dict:
    """Sample and evaluate the job's candidates in this process (no queue, no DB)."""
    import numpy as np

    from sim.evaluation import candidate_rng
    from sim.methods import evaluate_candidate
    from sim.sampler import SamplerSettings, sample_candidates
    from worker.sim_inputs import evaluation_policy as _policy
    from worker.sim_inputs import trial_settings as _trial_settings

    t0 = time.perf_counter()
    seed = body["sampling"]["seed"]
    grasps = sample_candidates(
        obj,
        hand,
        body["sampling"]["n_candidates"],
        np.random.default_rng(seed),
        SamplerSettings(**body.get("sampler", {})),
    )
    policy = _policy(body, keep_trials=True)
    trial_settings = _trial_settings(body)
    trials = 0
    for i, g in enumerate(grasps):
        scores = evaluate_candidate(obj, hand, g, settings=trial_settings, policy=policy, rng=candidate_rng(seed, i))
        trials += int(scores.to_json()["trials_run"])
    return {"wall_s": time.perf_counter() - t0, "trials": trials, "candidates": len(grasps)}


def _wait_workers(redis_url: str, queue: str, n: int, timeout_s: float = 120) -> None:
    from redis import Redis
    from rq import Queue, Worker
    from rq.serializers import JSONSerializer

    conn = Redis.from_url(redis_url)
    q = Queue(queue, connection=conn, serializer=JSONSerializer)
    deadline = time.monotonic() + timeout_s
    while Worker.count(queue=q) < n:
        if time.monotonic() > deadline:
            raise TimeoutError("workers did not register")
        time.sleep(0.2)
    conn.close()


def start_rq_workers(
    redis_url: str,
    database_url: str,
    queue: str,
    cache_dir: str,
    n: int,
    *,
    command: tuple[str, ...] | None = None,
    extra_env: dict[str, str] | None = None,
) -> list[subprocess.Popen]:
    """``n`` RQ worker processes on ``queue`` (``python -m worker.rq_worker`` unless ``command`` says otherwise, e.g.
    ``("-m", "service", "worker")`` = ``graspset worker``), registered before this returns."""
    env = {
        **os.environ,
        "GRASPSET_REDIS_URL": redis_url,
        "GRASPSET_DATABASE_URL": database_url,
        "GRASPSET_QUEUE_NAME": queue,
        "GRASPSET_CACHE_DIR": cache_dir,
        "PYTHONPATH": str(ROOT),
        **(extra_env or {}),
    }
    procs = [
        subprocess.Popen(
            [sys.executable, *(command or ("-m", "worker.rq_worker")), "--name", f"{queue}-{k}"],
            env=env,
            cwd=ROOT,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        for k in range(n)
    ]
    _wait_workers(redis_url, queue, n)
    return procs


def stop_rq_workers(
    procs: list[subprocess.Popen], redis_url: str | None, queue: str, job_ids: list[str] | tuple[str, ...] = ()
) -> None:
    """Stop the workers (warm shutdown, then kill) and delete only this queue's Redis keys and those of ``job_ids``'
    entries (``rq:job:gs-<job>-…``)."""
    for p in procs:
        p.terminate()
    for p in procs:
        try:
            p.wait(timeout=30)
        except subprocess.TimeoutExpired:
            p.kill()
    if redis_url:
        from redis import Redis

        r = Redis.from_url(redis_url)
        for pattern in [f"rq:*{queue}*", *(f"rq:*gs-{j}-*" for j in job_ids)]:
            for key in r.scan_iter(match=pattern):
                r.delete(key)
        r.close()


def accounting(wall: float, n_workers: int, trials_done: int, chunks, cands) -> dict:
    """Where the workers' time went: candidate evaluations against the chunks and the job's wall time."""
    chunk_s = sum((c.finished_at - c.started_at).total_seconds() for c in chunks if c.finished_at and c.started_at)
    eval_s = sum(c.wall_time_s or 0.0 for c in cands)
    return {
        "sum_candidate_eval_s": round(eval_s, 2),
        "sum_chunk_s": round(chunk_s, 2),
        # Job wall time not covered by candidate evaluations, per worker: sampling, queue hops, DB, forks.
        "non_eval_share_pct": round(100 * (wall - eval_s / n_workers) / wall, 2),
        # Inside the work-horses: chunk time not spent evaluating candidates (fork, object rebuild, DB writes).
        "in_chunk_overhead_s": round(chunk_s - eval_s, 2),
        "in_chunk_overhead_per_trial_ms": round(1000 * (chunk_s - eval_s) / max(trials_done, 1), 2),
    }


def service_run(
    db,
    database_url: str,
    object_id: int,
    body: dict,
    n_workers: int,
    executor: str,
    redis_url: str | None,
    cache_dir: str,
) -> dict:
    """Submit the job and time it from submission to ``succeeded`` with ``n_workers`` workers."""
    from db import queries
    from worker import commands as enqueue
    from worker.executors import LocalExecutor, RQExecutor
    from worker.settings import Settings

    queue = f"gs-bench-{uuid.uuid4().hex[:8]}"
    settings = Settings(
        database_url=database_url,
        redis_url=redis_url if executor == "rq" else None,
        queue_name=queue,
        local_workers=n_workers,
        cache_dir=Path(cache_dir),
    )
    procs: list[subprocess.Popen] = []
    try:
        if executor == "rq":
            assert redis_url
            procs = start_rq_workers(redis_url, database_url, queue, cache_dir, n_workers)
            ex = RQExecutor(settings)
        else:
            os.environ["GRASPSET_CACHE_DIR"] = cache_dir
            ex = LocalExecutor(settings, database_url=database_url, n_workers=n_workers)
        t0 = time.perf_counter()
        job, _ = enqueue.submit(db, ex, {**body, "object_id": object_id})
        job = enqueue.wait_for_job(db, job.id, timeout_s=24 * 3600, poll_s=0.2)
        wall = time.perf_counter() - t0
        ex.close()
        with db.session() as s:
            job = queries.get_job(s, job.id)
            chunks = queries.list_chunks(s, job.id)
            cands = queries.list_candidates(s, job.id)
        return {
            "wall_s": wall,
            "status": job.status.value,
            "trials": job.trials_done,
            "candidates": job.candidates_done,
            "counts": queries.job_counts(job),
            "job_id": job.id,
            "accounting": accounting(wall, n_workers, job.trials_done, chunks, cands),
        }
    finally:
        stop_rq_workers(procs, redis_url if executor == "rq" else None, queue)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--candidates", type=int, default=200)
    ap.add_argument("--samples", type=int, default=20)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--chunk-size", type=int, default=10)
    ap.add_argument("--workers", default="1,2", help="comma-separated worker counts")
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument(
        "--executor",
        choices=("rq", "local"),
        default=None,
        help="default: rq when GRASPSET_REDIS_URL is set, else local",
    )
    ap.add_argument("--db", default=None, help="database URL (default: a temporary SQLite file)")
    ap.add_argument("--cache-dir", default=os.path.expanduser("~/.cache/graspset"))
    ap.add_argument("--json", action="store_true", help="print one JSON document")
    args = ap.parse_args(argv)

    from db.migrate import upgrade
    from sim.hands import get_hand
    from sim.objects import mesh_sha256
    from worker.runtime import get_database

    redis_url = os.environ.get("GRASPSET_REDIS_URL")
    executor = args.executor or ("rq" if redis_url else "local")
    tmp = tempfile.mkdtemp(prefix="gs-bench-")
    database_url = args.db or f"sqlite:///{tmp}/bench.db"
    upgrade(database_url)
    db = get_database(database_url)

    mug = make_mug()
    hand = get_hand("barrett")
    from db import queries
    from worker.jobs import load_object_model
    from worker.settings import Settings

    with db.write() as s:
        row, _ = queries.get_or_create_object(
            s, sha256=mesh_sha256(mug), mesh_bytes=mug.export(file_type="ply"), mass_kg=0.08, name="mug", units_in="m"
        )
        object_id = row.id
    # The very ObjectModel the workers build (from the stored mesh bytes); warms the CoACD cache too.
    obj = load_object_model(row, Settings(cache_dir=Path(args.cache_dir)))
    body = {
        "hand": "barrett",
        "sampling": {"n_candidates": args.candidates, "seed": args.seed},
        "uncertainty": {"n_samples": args.samples},
        "chunk_size": args.chunk_size,
    }
    from worker.spec import JobSettings

    full = JobSettings.model_validate({k: v for k, v in body.items() if k != "hand"}).model_dump(mode="json")
    full["hand"] = "barrett"

    load_before = os.getloadavg()
    bare = [bare_loop(obj, hand, full) for _ in range(args.repeats)]
    bare_wall = statistics.median(b["wall_s"] for b in bare)
    trials = bare[0]["trials"]
    result = {
        "object": "mug (generated, 80 g)",
        "hand": "barrett",
        "candidates": args.candidates,
        "samples": args.samples,
        "chunk_size": args.chunk_size,
        "executor": executor,
        "database": db.dialect,
        "cpu_count": os.cpu_count(),
        "loadavg_before": [round(x, 2) for x in load_before],
        "repeats": args.repeats,
        "trials": trials,
        "bare_loop": {"wall_s": round(bare_wall, 2), "trials_per_s": round(trials / bare_wall, 2)},
        "workers": {},
    }
    for n in [int(x) for x in args.workers.split(",")]:
        runs = [
            service_run(db, database_url, object_id, full, n, executor, redis_url, args.cache_dir)
            for _ in range(args.repeats)
        ]
        wall = statistics.median(r["wall_s"] for r in runs)
        entry = {
            "wall_s": round(wall, 2),
            "trials_per_s": round(trials / wall, 2),
            "status": [r["status"] for r in runs],
            "same_trials_as_bare": all(r["trials"] == trials for r in runs),
            "counts": runs[0]["counts"],
            "accounting": runs[0]["accounting"],
        }
        if n == 1:
            entry["overhead_per_trial_ms"] = round(1000 * (wall - bare_wall) / max(trials, 1), 2)
            entry["overhead_pct"] = round(100 * (wall - bare_wall) / bare_wall, 1)
        result["workers"][str(n)] = entry
    if "1" in result["workers"]:
        for n, entry in result["workers"].items():
            if n != "1":
                entry["speedup_vs_1"] = round(result["workers"]["1"]["wall_s"] / entry["wall_s"], 2)
    result["loadavg_after"] = [round(x, 2) for x in os.getloadavg()]
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        for k, v in result.items():
            print(f"{k}: {v}")
    ok = all(s == "succeeded" for e in result["workers"].values() for s in e["status"])
    return 0 if ok and not math.isnan(bare_wall) else 1


if __name__ == "__main__":
    sys.exit(main())

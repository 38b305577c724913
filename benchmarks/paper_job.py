"""The seed's whole job end to end (Kim et al. 2013, Section VI): the generated plastic mug (80 g; Table II friction
0.47 / 0.19), Barrett hand, 1000 candidates × 100 perturbed samples (e_p 5 mm, e_R 5°), early termination on,
selection "DcU|DbU>=0.9" top 30 — on the embedded default (SQLite + 2 local worker processes) and on RQ +
PostgreSQL with 2 ``graspset worker`` processes.

    .venv/bin/python benchmarks/paper_job.py --json                          # both backends, the full job (hours)
    .venv/bin/python benchmarks/paper_job.py --json --quick --backend both   # a 1/10 job: 100 candidates × 100
    .venv/bin/python benchmarks/paper_job.py --json --backend rq --redis-url redis://… --pg-url postgresql://…

Without ``--redis-url`` / ``--pg-url`` it starts its own throwaway Redis server and PostgreSQL cluster in a temporary
directory (as ``scripts/test.sh`` does) and removes them afterwards; with them it uses its own queue name and a new
database on that server, and deletes only the keys and the database it created.

Reported per backend: wall time from submission to ``succeeded`` (the grasp set is written; the pictures follow as
their own step and are timed separately), trials run of the worst case (1000 × 101 = 101 000), the funnel (sampled,
pre-filter rejects, nominal failures, stage-2 drops, full runs), trials/s, the share of the workers' time outside
dynamic trials (``1 − Σ trial wall time / (wall × workers)``; trial times as the workers measured them) and outside
candidate evaluations, peak RSS per worker process (VmHWM from /proc, sampled every 0.5 s; an RQ worker's
work-horses separately), and the tail: the time between the first and the last worker finishing its last chunk, and
the time from the last moment all workers were busy to the job's last chunk. The convex decomposition of the mug is
computed (or read from the cache) before the timed part.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from collections.abc import Iterator, Sequence
from datetime import datetime
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.funnel import funnel_counts  # noqa: E402
from benchmarks.job_throughput import accounting, make_mug, start_rq_workers, stop_rq_workers  # noqa: E402
from worker.defaults import STOPPING_RULES  # noqa: E402

#: The seed's job (Section VI; Section III-C for N, e_p, e_R). ``--quick`` divides the candidates by 10.
FULL_CANDIDATES = 1000
QUICK_CANDIDATES = 100
SAMPLES = 100
#: Seed Table I (plastic mug, 80 g) and Table II (mug: fingertip μ 0.47, table μ 0.19, static).
MUG_MASS_KG = 0.08
MUG_MU_HAND = 0.47
MUG_MU_TABLE = 0.19


def job_body(n_candidates: int, n_samples: int, seed: int, stopping: str | None = None) -> dict:
    """The seed's job as a job body (every value spelled out, although they are the service's defaults);
    ``stopping`` None keeps the service's default rule (SPRT), ``"seed"`` is the paper's stage-2 rule."""
    early: dict = {"enabled": True}
    if stopping is not None:
        early["stopping"] = stopping
    return {
        "hand": "barrett",
        "sampling": {"n_candidates": n_candidates, "seed": seed},
        "uncertainty": {"n_samples": n_samples, "e_p_mm": 5.0, "e_r_deg": 5.0},
        "early_termination": early,
        "selection": {"rule": "DcU|DbU>=0.9", "top_n": 30},
    }


# ------------------------------------------------------------------------------------------- tail and memory
def worker_finish_spread_s(chunks: Sequence[tuple[str | None, datetime | None]]) -> float | None:
    """Seconds between the first and the last worker finishing its last chunk; ``chunks`` = (worker, finished_at)."""
    last: dict[str, datetime] = {}
    for worker, finished in chunks:
        if worker and finished is not None:
            last[worker] = max(last.get(worker, finished), finished)
    if len(last) < 2:
        return 0.0 if last else None
    return (max(last.values()) - min(last.values())).total_seconds()


def all_busy_tail_s(intervals: Sequence[tuple[datetime, datetime]], n_workers: int) -> float | None:
    """Seconds from the last moment ``n_workers`` chunks ran at once to the last chunk's end (the job's tail, with
    any worker identity: recycled processes and RQ work-horses count as the slot they fill). None without chunks;
    the whole span if the workers were never all busy."""
    if not intervals:
        return None
    end = max(b for _, b in intervals)
    events = sorted([(a, 1) for a, _ in intervals] + [(b, -1) for _, b in intervals], key=lambda e: (e[0], e[1]))
    running, last_full = 0, None
    for t, step in events:
        if step < 0 and running >= n_workers:
            last_full = t  # all were busy until this end
        running += step
    start = min(a for a, _ in intervals)
    return (end - (last_full or start)).total_seconds()


def _proc_table() -> dict[int, tuple[int, bytes]]:
    """pid → (parent pid, command line) for every process visible in /proc."""
    out: dict[int, tuple[int, bytes]] = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as f:
                ppid = int(f.read().rsplit(")", 1)[1].split()[1])
            with open(f"/proc/{entry}/cmdline", "rb") as f:
                cmd = f.read()
        except (OSError, IndexError, ValueError):
            continue
        out[int(entry)] = (ppid, cmd)
    return out


def _vm_hwm_mb(pid: int) -> float | None:
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


class RssSampler:
    """Peak RSS (VmHWM) of every descendant of this process, sampled every ``period_s`` in a thread."""

    def __init__(self, period_s: float = 0.5) -> None:
        self.period_s = period_s
        self.peak_mb: dict[int, float] = {}
        self.parent: dict[int, int] = {}
        self.cmd: dict[int, bytes] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="rss-sampler", daemon=True)

    def __enter__(self) -> RssSampler:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self.sample()
        self._stop.set()
        self._thread.join(5)

    def _loop(self) -> None:
        while not self._stop.wait(self.period_s):
            self.sample()

    def sample(self) -> None:
        table = _proc_table()
        mine = {os.getpid()}
        grew = True
        while grew:  # descendants, by walking parent links
            new = {pid for pid, (ppid, _) in table.items() if ppid in mine and pid not in mine}
            mine |= new
            grew = bool(new)
        mine.discard(os.getpid())
        for pid in mine:
            hwm = _vm_hwm_mb(pid)
            if hwm is None:
                continue
            self.peak_mb[pid] = max(self.peak_mb.get(pid, 0.0), hwm)
            self.parent.setdefault(pid, table[pid][0])
            self.cmd.setdefault(pid, table[pid][1])

    def children_of(self, pid: int) -> list[int]:
        return sorted(p for p, pp in self.parent.items() if pp == pid)


def _mb(x: float | None) -> float | None:
    return None if x is None else round(x, 1)


def local_pool_rss(sampler: RssSampler) -> dict:
    """Embedded: the pool processes are the fork server's children (each recycled process is its own entry)."""
    servers = [p for p, c in sampler.cmd.items() if b"forkserver" in c]
    pool = sorted({p for s in servers for p in sampler.children_of(s)})
    per = {str(p): _mb(sampler.peak_mb[p]) for p in pool}
    return {
        "pool_processes": per,
        "max_worker_mb": _mb(max((sampler.peak_mb[p] for p in pool), default=None)),
        "benchmark_process_mb": _mb(_self_hwm_mb()),
    }


def rq_worker_rss(sampler: RssSampler, procs: Sequence[subprocess.Popen]) -> dict:
    """RQ: per ``graspset worker`` process, its own peak and its work-horses' (forked children with its command
    line; its other children — the spawned reaper process, multiprocessing's resource tracker — apart)."""
    out = {}
    for k, proc in enumerate(procs):
        kids = sampler.children_of(proc.pid)
        horses = [p for p in kids if sampler.cmd.get(p) == sampler.cmd.get(proc.pid)]
        others = [p for p in kids if p not in horses]
        out[f"worker-{k}"] = {
            "worker_process_mb": _mb(sampler.peak_mb.get(proc.pid)),
            "work_horse_peak_mb": _mb(max((sampler.peak_mb[p] for p in horses), default=None)),
            "work_horses_seen": len(horses),
            "other_children_mb": _mb(max((sampler.peak_mb[p] for p in others), default=None)),
        }
    return out


def _self_hwm_mb() -> float | None:
    return _vm_hwm_mb(os.getpid())


# ------------------------------------------------------------------------------------------ throwaway services
def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _wait(predicate, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            raise TimeoutError(f"{what} did not come up in {timeout_s} s")
        time.sleep(0.1)


@contextlib.contextmanager
def throwaway_redis(given: str | None) -> Iterator[str]:
    """``given``, or a private ``redis-server`` on a free loopback port (no persistence), stopped afterwards."""
    if given:
        yield given
        return
    if not shutil.which("redis-server"):
        raise SystemExit("no redis-server on PATH: pass --redis-url")
    run = Path(tempfile.mkdtemp(prefix="gs-paper-redis-"))
    port = _free_port()
    subprocess.run(
        ["redis-server", "--port", str(port), "--bind", "127.0.0.1", "--save", "", "--appendonly", "no"]
        + ["--dir", str(run), "--daemonize", "yes", "--pidfile", str(run / "redis.pid")]
        + ["--logfile", str(run / "redis.log"), "--maxmemory-policy", "noeviction"],
        check=True,
    )
    url = f"redis://127.0.0.1:{port}/0"
    try:
        from redis import Redis

        def up() -> bool:
            try:
                return bool(Redis.from_url(url, socket_timeout=1).ping())
            except Exception:  # noqa: BLE001 - not up yet
                return False

        _wait(up, 10, "redis-server")
        yield url
    finally:
        with contextlib.suppress(OSError, ValueError):
            os.kill(int((run / "redis.pid").read_text()), 15)
        time.sleep(0.2)
        shutil.rmtree(run, ignore_errors=True)


def _pg_bin() -> Path | None:
    found = sorted(Path("/usr/lib/postgresql").glob("*/bin"), key=lambda p: [int(x) for x in p.parent.name.split(".")])
    return found[-1] if found and (found[-1] / "initdb").exists() else None


@contextlib.contextmanager
def _pg_server(admin_url: str | None) -> Iterator[str]:
    """An admin URL: ``admin_url``, or a private cluster (initdb, trust auth, fsync off) removed afterwards."""
    if admin_url:
        yield admin_url
        return
    pgbin = _pg_bin()
    if pgbin is None:
        raise SystemExit("no PostgreSQL binaries under /usr/lib/postgresql: pass --pg-url")
    run = Path(tempfile.mkdtemp(prefix="gs-paper-pg-"))
    (run / "pg").mkdir()
    (run / "sock").mkdir()
    as_pg: list[str] = []
    if os.getuid() == 0:  # initdb refuses root: run the cluster as the postgres user, as scripts/test.sh does
        as_pg = ["runuser", "-u", "postgres", "--"]
        shutil.chown(run, "postgres")
        shutil.chown(run / "pg", "postgres")
        shutil.chown(run / "sock", "postgres")
        os.chmod(run, 0o755)
    port = _free_port()
    quiet = {"stdout": subprocess.DEVNULL, "check": True}
    subprocess.run([*as_pg, str(pgbin / "initdb"), "-D", str(run / "pg"), "-U", "postgres", "-A", "trust"], **quiet)
    opts = f"-p {port} -k {run / 'sock'} -c listen_addresses=127.0.0.1 -c fsync=off -c max_connections=200"
    pg_ctl = [*as_pg, str(pgbin / "pg_ctl"), "-D", str(run / "pg")]
    subprocess.run([*pg_ctl, "-l", str(run / "pg.log"), "-w", "-o", opts, "start"], **quiet)
    try:
        yield f"postgresql+psycopg://postgres@127.0.0.1:{port}/postgres"
    finally:
        subprocess.run([*pg_ctl, "-m", "immediate", "stop"], stdout=subprocess.DEVNULL, check=False)
        shutil.rmtree(run, ignore_errors=True)


@contextlib.contextmanager
def throwaway_postgres(admin_url: str | None) -> Iterator[str]:
    """A new, empty database (on ``admin_url``'s server or a private cluster), dropped afterwards: its URL."""
    import sqlalchemy as sa

    with _pg_server(admin_url) as admin:
        engine = sa.create_engine(admin, isolation_level="AUTOCOMMIT")
        name = f"graspset_paper_{uuid.uuid4().hex[:10]}"
        with engine.connect() as conn:
            conn.execute(sa.text(f'CREATE DATABASE "{name}"'))
        try:
            yield engine.url.set(database=name).render_as_string(hide_password=False)
        finally:
            from worker import runtime

            runtime.reset()
            with engine.connect() as conn:
                conn.execute(sa.text(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)'))
            engine.dispose()


# ------------------------------------------------------------------------------------------------- one run
def store_mug(database_url: str, cache_dir: Path) -> tuple[int, float]:
    """Migrate, store the generated mug as the API would; build its ObjectModel once (the workers' convex
    decomposition cache). Returns (object id, seconds that took)."""
    from db import queries
    from db.migrate import upgrade
    from sim.objects import mesh_sha256
    from worker.runtime import get_database
    from worker.settings import Settings
    from worker.sim_inputs import load_object_model

    upgrade(database_url)
    mug = make_mug()
    with get_database(database_url).write() as s:
        row, _ = queries.get_or_create_object(
            s,
            sha256=mesh_sha256(mug),
            mesh_bytes=mug.export(file_type="ply"),
            mass_kg=MUG_MASS_KG,
            mu_hand=MUG_MU_HAND,
            mu_table=MUG_MU_TABLE,
            name="mug",
            units_in="m",
        )
    t0 = time.perf_counter()
    load_object_model(row, Settings(database_url=database_url, cache_dir=cache_dir))
    return int(row.id), time.perf_counter() - t0


def job_report(database_url: str, job_id: str, wall_s: float, n_workers: int) -> dict:
    """What the job did, from its rows: trials, funnel, throughput, time outside trials, chunks and the tail."""
    from db import queries
    from db.models import CandidateStatus
    from worker.runtime import get_database
    from worker.spec import EFFECTIVE_KEY

    with get_database(database_url).session() as s:
        job = queries.get_job(s, job_id)
        chunks = queries.list_chunks(s, job_id)
        cands = queries.list_candidates(s, job_id)
        gs_id = queries.grasp_set_id_for_job(s, job_id)
        members = [c for _, c in queries.grasp_set_members(s, gs_id)] if gs_id is not None else []
    assert job is not None
    done = [c for c in cands if CandidateStatus(c.status) == CandidateStatus.done]
    trial_s = sum(float((c.result or {}).get("trial_wall_s") or 0.0) for c in done)
    worker_s = wall_s * n_workers
    intervals = [(c.started_at, c.finished_at) for c in chunks if c.started_at and c.finished_at]
    planned_chunks = math.ceil(job.candidates_planned / max(job.chunk_size, 1)) if job.candidates_planned else 0
    return {
        "status": job.status.value,
        "job_id": job.id,
        "wall_s": round(wall_s, 1),
        "trials_run": int(job.trials_done),
        "trials_worst_case": int(job.trials_planned),
        "trials_per_s": round(job.trials_done / wall_s, 2) if wall_s > 0 else None,
        "funnel": {
            "requested": (job.settings.get("sampling") or {}).get("n_candidates"),
            "sampled": int(job.candidates_planned),
            **funnel_counts([c.stopped_early for c in done]),
            "evaluation_errors": len(cands) - len(done),
            "sampler": (job.settings.get(EFFECTIVE_KEY) or {}).get("sampler"),
        },
        "selected": len(members),
        "selected_mean_dbu": round(sum(m.dbu or 0.0 for m in members) / len(members), 4) if members else None,
        "time_outside_trials_share": round(1.0 - trial_s / worker_s, 4) if worker_s > 0 else None,
        "sum_trial_wall_s": round(trial_s, 1),
        "accounting": accounting(wall_s, n_workers, int(job.trials_done), chunks, cands),
        "chunks": {
            "chunk_size": int(job.chunk_size),
            "planned": planned_chunks,
            "run": len(chunks),
            "tail_splits": len(chunks) - planned_chunks,
        },
        "tail": {
            "first_to_last_worker_finish_s": _round(
                worker_finish_spread_s([(c.worker, c.finished_at) for c in chunks])
            ),
            "end_minus_last_all_busy_s": _round(all_busy_tail_s(intervals, n_workers)),
        },
    }


class ProgressLog:
    """``on_progress`` for ``wait_for_job``: every ``every_s`` seconds (and at the end) appends one JSON line to
    ``path`` — backend, seconds since submission, candidates done of planned, trials run, load average — so a run
    cut short (a session that ends, a killed benchmark) still leaves its measured course. ``path`` None: nothing."""

    def __init__(self, path: Path | None, backend: str, every_s: float = 60.0) -> None:
        self.path, self.backend, self.every_s = path, backend, every_s
        self.t0 = time.perf_counter()
        self._last = -math.inf

    def __call__(self, job) -> None:
        from db.models import JobStatus

        now = time.perf_counter() - self.t0
        status = JobStatus(job.status)
        if self.path is None or (now - self._last < self.every_s and not status.is_terminal):
            return
        self._last = now
        line = {
            "backend": self.backend,
            "elapsed_s": round(now, 1),
            "status": status.value,
            "candidates_done": int(job.candidates_done),
            "candidates_planned": int(job.candidates_planned),
            "trials_done": int(job.trials_done),
            "loadavg": [round(x, 2) for x in os.getloadavg()],
        }
        with open(self.path, "a") as fh:
            fh.write(json.dumps(line) + "\n")


def _round(x: float | None, nd: int = 1) -> float | None:
    return None if x is None else round(x, nd)


def _wait_render_record(data_dir: Path, job_id: str, timeout_s: float = 900) -> dict | None:
    from worker.artefacts import read_render_record

    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        record = read_render_record(data_dir, job_id)
        if record is not None:
            return record
        time.sleep(0.5)
    return None


def run_embedded(body: dict, n_workers: int, work: Path, cache_dir: Path, progress: Path | None = None) -> dict:
    """The job on the embedded default: a SQLite file and ``n_workers`` local pool processes."""
    from worker import commands
    from worker.artefacts import read_render_record
    from worker.executors import LocalExecutor
    from worker.runtime import get_database
    from worker.settings import Settings

    url = f"sqlite:///{work / 'embedded.db'}"
    object_id, decomposition_s = store_mug(url, cache_dir)
    settings = Settings(
        database_url=url, redis_url=None, local_workers=n_workers, cache_dir=cache_dir, data_dir=work / "data-embedded"
    )
    db = get_database(url)
    with RssSampler() as rss:
        ex = LocalExecutor(settings, database_url=url, n_workers=n_workers)
        try:
            t0 = time.perf_counter()
            job, _ = commands.submit(db, ex, {**body, "object_id": object_id}, settings=settings)
            job = commands.wait_for_job(db, job.id, poll_s=0.2, on_progress=ProgressLog(progress, "embedded"))
            wall = time.perf_counter() - t0
        finally:
            t1 = time.perf_counter()
            ex.close()  # runs the queued render step first
            pictures_s = time.perf_counter() - t1
    out = job_report(url, job.id, wall, n_workers)
    out.update(
        backend="embedded (SQLite + local processes)",
        workers=n_workers,
        object_model_s=round(decomposition_s, 1),
        pictures=read_render_record(settings.data_dir, job.id),
        pictures_after_success_s=round(pictures_s, 1),
        peak_rss=local_pool_rss(rss),
    )
    return out


def run_rq(
    body: dict,
    n_workers: int,
    work: Path,
    cache_dir: Path,
    redis_url: str,
    database_url: str,
    progress: Path | None = None,
) -> dict:
    """The job on RQ + PostgreSQL with ``n_workers`` ``graspset worker`` processes."""
    from worker import commands
    from worker.executors import RQExecutor
    from worker.runtime import get_database
    from worker.settings import Settings

    object_id, decomposition_s = store_mug(database_url, cache_dir)
    queue = f"gs-paper-{uuid.uuid4().hex[:8]}"
    data_dir = work / "data-rq"
    settings = Settings(database_url=database_url, redis_url=redis_url, queue_name=queue, cache_dir=cache_dir)
    db = get_database(database_url)
    procs: list[subprocess.Popen] = []
    job_id = None
    try:
        with RssSampler() as rss:
            procs = start_rq_workers(
                redis_url,
                database_url,
                queue,
                str(cache_dir),
                n_workers,
                command=("-m", "service", "worker"),
                extra_env={"GRASPSET_DATA_DIR": str(data_dir)},
            )
            ex = RQExecutor(settings)
            t0 = time.perf_counter()
            job, _ = commands.submit(db, ex, {**body, "object_id": object_id}, settings=settings)
            job_id = job.id
            job = commands.wait_for_job(db, job.id, poll_s=0.2, on_progress=ProgressLog(progress, "rq"))
            wall = time.perf_counter() - t0
            t1 = time.perf_counter()
            record = _wait_render_record(data_dir, job.id)
            pictures_s = time.perf_counter() - t1
            ex.close()
        out = job_report(database_url, job.id, wall, n_workers)
        out.update(
            backend="rq + postgresql (graspset worker processes)",
            workers=n_workers,
            object_model_s=round(decomposition_s, 1),
            pictures=record,
            pictures_after_success_s=round(pictures_s, 1),
            peak_rss=rq_worker_rss(rss, procs),
        )
        return out
    finally:
        stop_rq_workers(procs, redis_url, queue, job_ids=[job_id] if job_id else [])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--json", action="store_true", help="print only the JSON result")
    ap.add_argument("--quick", action="store_true", help=f"a 1/10 job: {QUICK_CANDIDATES} candidates × {SAMPLES}")
    ap.add_argument("--backend", choices=("embedded", "rq", "both"), default="both")
    ap.add_argument("--candidates", type=int, default=None, help="override the candidate count")
    ap.add_argument("--samples", type=int, default=SAMPLES, help="perturbed trials per candidate (seed: 100)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--stopping", choices=STOPPING_RULES, default=None, help="stopping rule (default: the service's)")
    ap.add_argument("--workers", type=int, default=2, help="local processes / graspset worker processes")
    ap.add_argument("--redis-url", default=None, help="use this Redis (own queue, own keys) instead of a private one")
    ap.add_argument("--pg-url", default=None, help="PostgreSQL server admin URL: a new database is made and dropped")
    ap.add_argument("--cache-dir", type=Path, default=Path(os.path.expanduser("~/.cache/graspset")))
    ap.add_argument("--out", type=Path, default=None, help="also write the JSON here")
    ap.add_argument(
        "--progress-out", type=Path, default=None, help="append a JSON line of the job's progress here every minute"
    )
    args = ap.parse_args(argv)
    n = args.candidates or (QUICK_CANDIDATES if args.quick else FULL_CANDIDATES)
    body = job_body(n, args.samples, args.seed, args.stopping)
    result: dict = {
        "job": {
            **body,
            "object": f"generated mug (tests/conftest.make_mug), {MUG_MASS_KG * 1000:.0f} g, "
            f"mu {MUG_MU_HAND} / {MUG_MU_TABLE}",
        },
        "quick": bool(args.quick),
        "cores": os.cpu_count(),
        "loadavg_before": [round(x, 2) for x in os.getloadavg()],
        "runs": {},
    }
    work = Path(tempfile.mkdtemp(prefix="gs-paper-"))
    try:
        if args.backend in ("embedded", "both"):
            result["runs"]["embedded"] = run_embedded(body, args.workers, work, args.cache_dir, args.progress_out)
        if args.backend in ("rq", "both"):
            with throwaway_redis(args.redis_url) as redis_url, throwaway_postgres(args.pg_url) as pg:
                result["runs"]["rq"] = run_rq(
                    body, args.workers, work, args.cache_dir, redis_url, pg, args.progress_out
                )
    finally:
        shutil.rmtree(work, ignore_errors=True)
    runs = result["runs"]
    if len(runs) == 2:
        result["same_trials_on_both"] = runs["embedded"]["trials_run"] == runs["rq"]["trials_run"]
    result["loadavg_after"] = [round(x, 2) for x in os.getloadavg()]
    text = json.dumps(result, indent=2, default=str)
    if args.out:
        args.out.write_text(text + "\n")
    if not args.json:
        for name, r in runs.items():
            print(f"{name}: {r['status']} in {r['wall_s']} s, {r['trials_run']} trials, {r['trials_per_s']} trials/s")
    print(text)
    return 0 if all(r["status"] == "succeeded" for r in runs.values()) else 1


if __name__ == "__main__":
    raise SystemExit(main())

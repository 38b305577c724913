"""Helpers for the worker / kill / executor tests (service-data): store a generated object, a tiny job body,
row-count invariants, real RQ worker subprocesses and their work-horses, and Redis clean-up of our own keys."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import sqlalchemy as sa
import trimesh

from db import queries
from db.models import Candidate, CandidateStatus, GraspSet, GraspSetMember, Trial
from db.session import Database

ROOT = Path(__file__).resolve().parents[2]

#: Cheaper dynamic trials for service tests (coarser step, shorter phases); physics is tested elsewhere.
CHEAP_TRIAL = {"dt": 0.002, "close_timeout_s": 1.0, "lift_height_m": 0.05, "hold_s": 0.1}


class NoExecutor:
    """An executor that queues nothing: for API tests that store jobs but never run them."""

    kind = "local"

    def submit_job(self, job_id: str) -> None:
        pass

    def cancel_job(self, job_id: str) -> None:
        pass

    def close(self) -> None:
        pass


def store_object(db: Database, mesh: trimesh.Trimesh, *, mass_kg: float, name: str) -> int:
    """Store a generated mesh the way the API does (canonical PLY in metres, ObjectModel hash); its id."""
    from sim.objects import mesh_sha256

    with db.write() as s:
        obj, _ = queries.get_or_create_object(
            s,
            sha256=mesh_sha256(mesh),
            mesh_bytes=mesh.export(file_type="ply"),
            mesh_format="ply",
            mass_kg=mass_kg,
            name=name,
            units_in="m",
            n_vertices=len(mesh.vertices),
            n_faces=len(mesh.faces),
        )
        return obj.id


def job_body(
    object_id: int,
    *,
    n: int,
    samples: int,
    seed: int = 1,
    chunk_size: int = 2,
    hand: str = "barrett",
    early: bool = True,
    trial: dict | None = None,
) -> dict:
    return {
        "object_id": object_id,
        "hand": hand,
        "sampling": {"n_candidates": n, "seed": seed},
        "uncertainty": {"n_samples": samples},
        "early_termination": {"enabled": early, "stage2_samples": min(2, max(samples, 1)), "stage2_threshold": 0.5},
        "selection": {"rule": "DcU|DbU>=0.5", "top_n": 5},
        "chunk_size": chunk_size,
        "trial": dict(CHEAP_TRIAL if trial is None else trial),
    }


def pictured_job_body(object_id: int, **kw) -> dict:
    """:func:`job_body` for a job whose grasp set has members to draw: no pre-filter, no early termination, every
    scored candidate qualifies (rule ``DcU``, top 3)."""
    body = job_body(object_id, early=False, **kw)
    body["early_termination"]["prefilter"] = False
    body["selection"] = {"rule": "DcU", "top_n": 3}
    return body


def assert_exact_rows(db: Database, job_id: str) -> dict:
    """Every planned candidate has exactly one evaluated row; trials and grasp-set members are unique and match
    the counters. Returns the counts."""
    with db.session() as s:
        job = queries.get_job(s, job_id)
        n = job.candidates_planned
        idx = s.scalars(sa.select(Candidate.index).where(Candidate.job_id == job_id)).all()
        assert sorted(idx) == list(range(n)), "missing or duplicate candidate rows"
        statuses = s.scalars(sa.select(Candidate.status).where(Candidate.job_id == job_id)).all()
        assert all(CandidateStatus(x) != CandidateStatus.pending for x in statuses), "unevaluated candidates"
        trials_run = s.scalar(
            sa.select(sa.func.coalesce(sa.func.sum(Candidate.trials_run), 0)).where(Candidate.job_id == job_id)
        )
        n_trials = queries.count_trials(s, job_id)
        dup_trials = s.execute(
            sa.select(Trial.candidate_id, Trial.trial_index, sa.func.count())
            .join(Candidate, Trial.candidate_id == Candidate.id)
            .where(Candidate.job_id == job_id)
            .group_by(Trial.candidate_id, Trial.trial_index)
            .having(sa.func.count() > 1)
        ).all()
        assert dup_trials == []
        sets = s.scalars(sa.select(GraspSet.id).where(GraspSet.job_id == job_id)).all()
        assert len(sets) == 1, "exactly one grasp set per job"
        members = s.scalars(sa.select(GraspSetMember.rank).where(GraspSetMember.grasp_set_id == sets[0])).all()
        assert sorted(members) == list(range(1, len(members) + 1))
        assert job.candidates_done == n and job.trials_done == trials_run
        assert n_trials == trials_run, "one trial row per trial run (keep_trials)"
        return {"candidates": n, "trials": n_trials, "members": len(members), "attempts": None}


# ------------------------------------------------------------------------------------------ RQ worker processes
def worker_env(redis_url: str, database_url: str, queue: str, cache_dir: str, **extra: str) -> dict:
    env = {
        **os.environ,
        "GRASPSET_REDIS_URL": redis_url,
        "GRASPSET_DATABASE_URL": database_url,
        "GRASPSET_QUEUE_NAME": queue,
        "GRASPSET_CACHE_DIR": cache_dir,
        "GRASPSET_JOB_MONITORING_INTERVAL_S": "5",
        "GRASPSET_REAPER_INTERVAL_S": "2",
        "GRASPSET_RECONCILE_INTERVAL_S": "5",
        "GRASPSET_CANCEL_CHECK_INTERVAL_S": "0.2",
        "GRASPSET_RETRY_MAX": "3",
        "PYTHONPATH": str(ROOT),
    }
    env.update(extra)
    return env


def start_worker(env: dict, name: str, log_dir: Path) -> subprocess.Popen:
    """A real RQ worker process (``python -m worker.rq_worker``), in its own session so it can be killed whole."""
    log = open(log_dir / f"{name}.log", "wb")
    return subprocess.Popen(
        [sys.executable, "-m", "worker.rq_worker", "--name", name],
        env=env,
        cwd=ROOT,
        stdout=log,
        stderr=subprocess.STDOUT,
        start_new_session=True,
    )


def child_pids(pid: int) -> list[int]:
    """Direct children of ``pid`` (from /proc; RQ's work-horse is a forked child in its own process group)."""
    out = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            out.append(int(entry))
    return out


def _cmdline(pid: int) -> bytes:
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            return f.read()
    except OSError:
        return b""


def horse_pids(worker_pid: int) -> list[int]:
    """The work-horses of a ``graspset worker``: its forked children (same command line as the parent), not the
    spawned reaper process (a fresh ``multiprocessing`` interpreter)."""
    parent = _cmdline(worker_pid)
    return [pid for pid in child_pids(worker_pid) if parent and _cmdline(pid) == parent]


def wait_for(predicate, timeout_s: float, poll_s: float = 0.2, what: str = "condition"):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(poll_s)
    raise TimeoutError(f"timed out after {timeout_s} s waiting for {what}")


def stop_workers(procs: list[subprocess.Popen]) -> None:
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
    for p in procs:
        try:
            p.wait(timeout=15)
        except subprocess.TimeoutExpired:
            for pid in [p.pid, *child_pids(p.pid)]:
                try:
                    os.kill(pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
            p.wait(timeout=5)


@contextlib.contextmanager
def rq_context(redis_url: str, pg_url: str, log_dir: Path, mesh: trimesh.Trimesh, **env_extra: str):
    """A fresh queue on the test Redis and the (migrated) PostgreSQL database ``pg_url`` with ``mesh`` stored (0.1 kg):
    yields ``{"db", "ex" (an RQExecutor), "oid", "env" (for :func:`start_worker`), "procs", "job_ids", "logs",
    "url"}``; afterwards stops ``procs``, cancels ``job_ids`` (no open job for other tests' reconcilers) and deletes
    only this queue's and these jobs' Redis keys. Workers beat every 5 s, reap every 2 s, reconcile every 5 s."""
    import uuid

    from db.migrate import upgrade
    from worker.executors import RQExecutor
    from worker.runtime import get_database
    from worker.settings import Settings

    upgrade(pg_url)
    queue = f"gs-test-{uuid.uuid4().hex[:8]}"
    settings = Settings(
        database_url=pg_url,
        redis_url=redis_url,
        queue_name=queue,
        retry_max=3,
        job_monitoring_interval_s=5,
        reaper_interval_s=2,
        reconcile_interval_s=5,
    )
    db = get_database(pg_url)
    ex = RQExecutor(settings)
    oid = store_object(db, mesh, mass_kg=0.1, name="box")
    env = worker_env(redis_url, pg_url, queue, os.path.expanduser("~/.cache/graspset"), **env_extra)
    procs: list[subprocess.Popen] = []
    job_ids: list[str] = []
    ctx = {"db": db, "ex": ex, "oid": oid, "env": env, "procs": procs, "job_ids": job_ids, "logs": log_dir}
    try:
        yield {**ctx, "url": pg_url}
    finally:
        stop_workers(procs)
        for j in job_ids:
            with db.write() as s:
                queries.request_cancel(s, j)
        delete_queue_keys(redis_url, queue, job_ids)
        ex.close()


def delete_queue_keys(redis_url: str, queue: str, job_ids: list[str]) -> None:
    """Delete only the Redis keys of our queue and jobs (never flush: the DB number may be shared)."""
    import redis

    r = redis.Redis.from_url(redis_url)
    patterns = [f"rq:*{queue}*", f"graspset:lock:*:{queue}"] + [f"rq:*gs-{j}-*" for j in job_ids]
    for pat in patterns:
        for key in r.scan_iter(match=pat, count=500):
            r.delete(key)
    r.close()


@contextlib.contextmanager
def serving(
    tmp_path: Path, db_url: str, env_extra: dict[str, str], *, startup_s: float = 90, healthy: tuple[int, ...] = (200,)
):
    """A real ``graspset serve`` subprocess (no dashboard) on a free loopback port, its log in ``tmp_path/serve.log``;
    yields ``(base_url, proc)`` once ``/healthz`` answers one of ``healthy`` and stops it afterwards."""
    import httpx

    from .fault_helpers import free_port

    port = free_port()
    env = {k: v for k, v in os.environ.items() if not k.startswith("GRASPSET_")}
    env.update(GRASPSET_CACHE_DIR=str(tmp_path / "cache"), PYTHONPATH=str(ROOT), **env_extra)
    log = open(tmp_path / "serve.log", "wb")
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "service",
            "serve",
            "--host",
            "127.0.0.1",
            "--port",
            str(port),
            "--no-dashboard",
            "--db",
            db_url,
            "--log-level",
            "warning",
        ],
        cwd=tmp_path,
        env=env,
        stdout=log,
        stderr=subprocess.STDOUT,
    )
    base = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + startup_s
        while True:
            try:
                if httpx.get(f"{base}/healthz", timeout=2).status_code in healthy:
                    break
            except httpx.TransportError:
                pass
            if proc.poll() is not None or time.monotonic() > deadline:
                raise AssertionError(f"serve did not start: {(tmp_path / 'serve.log').read_text()[-3000:]}")
            time.sleep(0.3)
        yield base, proc
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
        log.close()

"""Recovering work that RQ alone would lose or find late (see docs: service field notes A.2).

* **Reaper** — ``StartedJobRegistry.cleanup()`` on the job queue every ``reaper_interval_s`` (10 s): an entry whose
  worker died (heartbeat TTL = ``job_monitoring_interval_s`` + 60 s expired) is retried at once (``Retry``)
  instead of waiting for RQ's own maintenance (up to ~10 min).
* **Reconciler** — every ``reconcile_interval_s`` (30 s), for each non-terminal RQ job in SQL: a plan/chunk whose
  queue entry is gone (Redis restarted, an enqueue lost between commit and enqueue) is enqueued again; one whose
  entry failed for good marks the job failed; a job whose chunks all succeeded but has no grasp set gets a
  finalize entry.

A Redis lock makes one process per period do the work, whichever of the fleet's workers (or the API) runs it.
Never imports ``sim``.
"""

from __future__ import annotations

import logging
from datetime import timedelta
from multiprocessing.process import BaseProcess
from typing import Any

from db import queries
from db.models import ChunkStatus, JobStatus, utcnow

from .errors import job_problem
from .executors import RQExecutor, rq_job_id
from .periodic import PeriodicThread
from .runtime import get_database
from .settings import Settings

log = logging.getLogger(__name__)

_LOCK_REAP = "graspset:lock:reap:{queue}"
_LOCK_RECONCILE = "graspset:lock:reconcile:{queue}"


def reap(executor: RQExecutor) -> int:
    """Run ``StartedJobRegistry.cleanup()`` on the job queue; returns how many expired entries it handled."""
    from rq.registry import StartedJobRegistry

    registry = StartedJobRegistry(queue=executor.queue)
    before = registry.get_job_count(cleanup=False)
    registry.cleanup()
    return max(before - registry.get_job_count(cleanup=False), 0)


def _entry_state(executor: RQExecutor, rq_id: str) -> tuple[str, Any]:
    """``("missing"|"live"|"failed"|"finished", job)`` for a queue entry."""
    from rq.job import JobStatus as RQStatus

    job = executor.fetch(rq_id)
    if job is None:
        return "missing", None
    status = job.get_status(refresh=True)
    if status in (RQStatus.FAILED, RQStatus.STOPPED, RQStatus.CANCELED):
        return "failed", job
    if status == RQStatus.FINISHED:
        return "finished", job
    return "live", job


def _failure_detail(job) -> str:
    result = job.latest_result()
    exc = (result.exc_string if result is not None else None) or "no error recorded (entry lost or abandoned)"
    return str(exc).strip().splitlines()[-1][:500]


def reconcile(executor: RQExecutor, database_url: str, grace_s: float = 30.0) -> dict[str, int]:
    """One reconciliation pass (see the module docstring). Returns counts of what it did."""
    done = {"requeued": 0, "failed": 0, "finalize": 0}
    db = get_database(database_url)
    cutoff = utcnow() - timedelta(seconds=grace_s)
    with db.session() as s:
        jobs = [
            j
            for j in queries.list_jobs(s, status=[JobStatus.queued, JobStatus.running], limit=10_000)
            if j.executor == "rq" and not j.cancel_requested and j.updated_at <= cutoff
        ]
        plans = {j.id: (j.n_chunks, [c for c in queries.list_chunks(s, j.id)]) for j in jobs}
    for job_id, (n_chunks, chunks) in plans.items():
        if n_chunks == 0:
            state, entry = _entry_state(executor, rq_job_id(job_id, "plan"))
            if state == "missing":
                executor.submit_job(job_id)
                done["requeued"] += 1
            elif state == "failed":
                _fail(db, job_id, f"planning failed: {_failure_detail(entry)}")
                done["failed"] += 1
            continue
        open_chunks = [c for c in chunks if ChunkStatus(c.status) not in (ChunkStatus.succeeded, ChunkStatus.canceled)]
        if not open_chunks:
            with db.session() as s:
                has_set = queries.grasp_set_id_for_job(s, job_id) is not None
            if not has_set and _entry_state(executor, rq_job_id(job_id, "final"))[0] != "live":
                executor.enqueue_finalize(job_id)
                done["finalize"] += 1
            continue
        lost: list[int] = []
        for c in open_chunks:
            state, entry = _entry_state(executor, rq_job_id(job_id, c.index))
            if state in ("missing", "finished"):
                lost.append(c.index)
            elif state == "failed":
                _fail(db, job_id, f"chunk {c.index} failed: {_failure_detail(entry)}")
                done["failed"] += 1
                lost = []
                break
        if lost:
            executor.enqueue_chunks(job_id, lost)
            done["requeued"] += len(lost)
    return done


def _fail(db, job_id: str, detail: str) -> None:
    with db.write() as s:
        queries.mark_job_failed(s, job_id, job_problem("job failed", 500, detail))


def maintain_once(
    settings: Settings, executor: RQExecutor | None = None, *, reconcile_too: bool = True, force: bool = False
) -> dict[str, int]:
    """Reap (and reconcile) once, if no other process did within the period (``force`` skips the lock)."""
    executor = executor or RQExecutor(settings)
    out: dict[str, int] = {}
    conn = executor.connection
    name = settings.queue_name
    if force or conn.set(_LOCK_REAP.format(queue=name), "1", nx=True, px=int(settings.reaper_interval_s * 900)):
        out["reaped"] = reap(executor)
    if reconcile_too and (
        force or conn.set(_LOCK_RECONCILE.format(queue=name), "1", nx=True, px=int(settings.reconcile_interval_s * 900))
    ):
        out.update(reconcile(executor, settings.database_url, grace_s=settings.reconcile_interval_s))
    return out


class Reaper:
    """A daemon thread running :func:`maintain_once` every ``reaper_interval_s`` (the API lifespan or a worker)."""

    def __init__(self, settings: Settings, connection=None) -> None:
        self.settings = settings
        self._executor = RQExecutor(settings, connection=connection)
        self._thread = PeriodicThread(
            "graspset-reaper",
            settings.reaper_interval_s,
            lambda _: maintain_once(self.settings, self._executor),
            "reaper pass",
        )

    def start(self) -> Reaper:
        self._thread.start()
        return self

    def stop(self, timeout: float = 5.0) -> None:
        self._thread.stop(timeout)


def _process_main(settings_json: str, parent_pid: int) -> None:
    """Body of the reaper process: :func:`maintain_once` every period until the parent worker is gone."""
    import os
    import time

    logging.basicConfig(level=logging.WARNING, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    settings = Settings.model_validate_json(settings_json)
    executor = None
    while os.getppid() == parent_pid:
        try:
            if executor is None:
                executor = RQExecutor(settings)
            maintain_once(settings, executor)
        except Exception:  # Redis or the DB away: try again next period
            log.warning("reaper pass failed", exc_info=True)
        time.sleep(settings.reaper_interval_s)


class ReaperProcess:
    """The reaper in its own *spawned* process (a fresh interpreter), for ``graspset worker``: the forking worker
    parent then has no thread of ours that could hold a lock (SQLAlchemy's configure mutex, a connection pool's,
    logging's) at the moment RQ forks a work-horse. It exits when its parent does."""

    def __init__(self, settings: Settings) -> None:
        self.settings = settings
        self._proc: BaseProcess | None = None

    def start(self) -> ReaperProcess:
        import multiprocessing as mp
        import os

        ctx = mp.get_context("spawn")
        self._proc = ctx.Process(
            target=_process_main,
            args=(self.settings.model_dump_json(), os.getpid()),
            name="graspset-reaper",
            daemon=True,
        )
        self._proc.start()
        return self

    def ensure_alive(self) -> None:
        if self._proc is not None and not self._proc.is_alive():
            log.warning("reaper process exited (%s); starting a new one", self._proc.exitcode)
            self.start()

    def stop(self, timeout: float = 5.0) -> None:
        if self._proc is not None and self._proc.is_alive():
            self._proc.terminate()
            self._proc.join(timeout)

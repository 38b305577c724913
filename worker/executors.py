"""Two executors behind one interface: RQ on Redis (distributed) and a local process pool (embedded, no Redis).

Both run the same job functions of :mod:`worker.jobs` (``plan_job`` → ``run_chunk`` × n; the last chunk
finalizes, and the job is ``succeeded``) and then the job's pictures as their own queued step
(``worker.visual_jobs.render_job``; a render failure is recorded and never fails the job). When a chunk finishes
and none of its job is left in the queue, the job's tail is split for the idle worker (:mod:`worker.chunking`).
This module never imports ``sim``: job functions are referenced by dotted path and imported in the process that
runs them, so the API can enqueue without dartpy.

The SQL database is the source of truth; an executor only carries work. Cancel = the DB flag (set by
``db.queries.request_cancel``) plus dropping queued entries here; running chunks see the flag between
candidates (and between trials) and stop.
"""

from __future__ import annotations

import abc
import concurrent.futures as cf
import importlib
import logging
import multiprocessing as mp
import queue as queue_mod
import threading
import time
from dataclasses import dataclass, field
from typing import Any

from .settings import Settings

log = logging.getLogger(__name__)

PLAN = "worker.jobs.plan_job"
CHUNK = "worker.jobs.run_chunk"
FINALIZE = "worker.jobs.finalize_job"
RENDER = "worker.visual_jobs.render_job"
#: How long :meth:`LocalExecutor.close` waits for the queued follow-up steps (the pictures) of finished jobs (s).
DRAIN_TIMEOUT_S = 600.0


def call_by_path(path: str, *args: Any, **kwargs: Any) -> Any:
    """Import ``module.func`` and call it (what a pool process runs; keeps the parent free of ``sim``)."""
    module, _, name = path.rpartition(".")
    return getattr(importlib.import_module(module), name)(*args, **kwargs)


class Executor(abc.ABC):
    """Runs jobs that already have a DB row (status ``queued``)."""

    kind: str

    @abc.abstractmethod
    def submit_job(self, job_id: str) -> None:
        """Queue the job's plan step; the rest (chunks, finalize) follows from it."""

    @abc.abstractmethod
    def cancel_job(self, job_id: str) -> None:
        """Drop the job's queued work (its DB row must already be flagged canceled)."""

    def close(self) -> None:  # noqa: B027 - an optional hook: nothing to release by default
        """Release resources (pool processes, connections)."""

    def __enter__(self) -> Executor:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


# ------------------------------------------------------------------------------------------------------- RQ
def rq_job_id(job_id: str, what: str | int) -> str:
    """Deterministic RQ ids: ``gs-<job>-plan``, ``gs-<job>-c00003``, ``gs-<job>-final``."""
    return f"gs-{job_id}-c{what:05d}" if isinstance(what, int) else f"gs-{job_id}-{what}"


class RQExecutor(Executor):
    """RQ on Redis with the JSON serializer, explicit timeouts/TTLs, ``Retry`` and deterministic job ids.

    Workers are ``graspset worker`` processes (:func:`worker.rq_worker.run`); the entry points they run are in
    :mod:`worker.rq_tasks`.
    """

    kind = "rq"

    def __init__(self, settings: Settings, connection=None) -> None:
        from redis import Redis
        from rq import Queue
        from rq.serializers import JSONSerializer

        if not settings.redis_url and connection is None:
            raise ValueError("RQExecutor needs settings.redis_url")
        self.settings = settings
        self.connection = connection or Redis.from_url(
            str(settings.redis_url), socket_timeout=30, health_check_interval=30
        )
        self.queue = Queue(settings.queue_name, connection=self.connection, serializer=JSONSerializer)

    def _options(self, rq_id: str, retry: bool = True) -> dict[str, Any]:
        from rq import Retry

        return {
            "job_id": rq_id,
            "job_timeout": self.settings.job_timeout_s,
            "result_ttl": self.settings.result_ttl_s,
            "failure_ttl": self.settings.failure_ttl_s,
            "retry": Retry(max=self.settings.retry_max) if retry and self.settings.retry_max > 0 else None,
            "description": rq_id,
        }

    def submit_job(self, job_id: str) -> None:
        self.queue.enqueue("worker.rq_tasks.plan", job_id, **self._options(rq_job_id(job_id, "plan")))

    def enqueue_chunks(self, job_id: str, indices: list[int]) -> None:
        from rq import Queue

        datas = []
        for i in indices:
            opts = self._options(rq_job_id(job_id, int(i)))
            opts["timeout"] = opts.pop("job_timeout")  # prepare_data's name for it
            datas.append(Queue.prepare_data("worker.rq_tasks.chunk", (job_id, int(i)), **opts))
        with self.connection.pipeline() as pipe:
            self.queue.enqueue_many(datas, pipeline=pipe)
            pipe.execute()

    def enqueue_finalize(self, job_id: str) -> None:
        self.queue.enqueue("worker.rq_tasks.finalize", job_id, **self._options(rq_job_id(job_id, "final")))

    def enqueue_render(self, job_id: str) -> None:
        """The job's pictures, after finalize; never retried (a failed render is recorded, the job stays
        succeeded)."""
        self.queue.enqueue("worker.rq_tasks.render", job_id, **self._options(rq_job_id(job_id, "render"), retry=False))

    def fetch(self, rq_id: str):
        from rq.exceptions import NoSuchJobError
        from rq.job import Job as RQJob
        from rq.serializers import JSONSerializer

        try:
            return RQJob.fetch(rq_id, connection=self.connection, serializer=JSONSerializer)
        except NoSuchJobError:
            return None

    def cancel_job(self, job_id: str, n_chunks: int | None = None) -> None:
        """Cancel the job's entries still waiting in Redis (plan, finalize and ``n_chunks`` chunks; the count is read
        from the database when not given)."""
        from rq.job import JobStatus as RQStatus

        if n_chunks is None:
            n_chunks = _db_n_chunks(self.settings.database_url, job_id)
        ids = [rq_job_id(job_id, "plan"), rq_job_id(job_id, "final")] + [rq_job_id(job_id, i) for i in range(n_chunks)]
        for rq_id in ids:
            job = self.fetch(rq_id)
            if job is None:
                continue
            status = job.get_status(refresh=True)
            if status in (RQStatus.QUEUED, RQStatus.SCHEDULED, RQStatus.DEFERRED):
                job.cancel()
            # Started entries stop by themselves at the next cancel check (DB flag).

    def ping(self) -> bool:
        try:
            return bool(self.connection.ping())
        except Exception:  # noqa: BLE001 - any connection error means "unreachable"
            return False

    def close(self) -> None:
        self.connection.close()


def _db_n_chunks(database_url: str, job_id: str) -> int:
    from db.queries import get_job

    from .runtime import get_database

    with get_database(database_url).session() as s:
        job = get_job(s, job_id)
        return job.n_chunks if job is not None else 0


# ---------------------------------------------------------------------------------------------------- local
def _use_parent_settings(settings: Settings) -> None:
    """Pool-process initializer: the executor's settings are the process settings (``get_settings()``)."""
    from .settings import use_settings

    use_settings(settings)


@dataclass
class _Task:
    job_id: str
    path: str
    args: tuple
    attempts: int = 0
    transient_failures: int = 0
    future: cf.Future | None = field(default=None, repr=False)


class LocalExecutor(Executor):
    """A local process pool (embedded mode). Pool processes are started by a fork server (safe with threads in
    the parent) and recycled after ``local_max_tasks_per_child`` tasks; a crashed process (e.g. SIGKILL) breaks
    the pool, which is rebuilt and the lost tasks resubmitted (chunks skip candidates already written).

    :meth:`close` lets the running steps end and runs the follow-up steps they queue (a finished job's pictures)
    before the pool shuts down; plans and chunks not started yet are dropped (the database keeps them for
    :func:`worker.commands.resume_jobs`)."""

    kind = "local"

    def __init__(self, settings: Settings, *, database_url: str | None = None, n_workers: int | None = None) -> None:
        self.settings = settings
        self.database_url = database_url or settings.database_url
        self.n_workers = n_workers or settings.local_workers
        self._ctx = mp.get_context("forkserver")
        # The fork server imports the job modules once; every pool process forked from it starts warm.
        self._ctx.set_forkserver_preload(["worker.jobs", "sim.methods", "sim.sampler", "sim.selection", "sim.objects"])
        self._pool = self._new_pool()
        self._inbox: queue_mod.Queue[_Task | None] = queue_mod.Queue()
        self._tasks: list[_Task] = []
        self._canceled: set[str] = set()
        self._lock = threading.Lock()
        self._closed = False
        self._closing = threading.Event()  # close() was called: run follow-ups only, then report idle
        self._idle = threading.Event()
        self._driver = threading.Thread(target=self._drive, name="graspset-local-executor", daemon=True)
        self._driver.start()

    def _new_pool(self) -> cf.ProcessPoolExecutor:
        # The fork server may have been started earlier (by another executor or the upload parser) with other
        # settings; pool processes take this executor's settings explicitly.
        return cf.ProcessPoolExecutor(
            self.n_workers,
            mp_context=self._ctx,
            max_tasks_per_child=self.settings.local_max_tasks_per_child,
            initializer=_use_parent_settings,
            initargs=(self.settings,),
        )

    # -- interface
    def submit_job(self, job_id: str) -> None:
        with self._lock:
            self._canceled.discard(job_id)
        self._inbox.put(_Task(job_id, PLAN, (job_id, self.database_url, self.n_workers)))

    def cancel_job(self, job_id: str) -> None:
        with self._lock:
            self._canceled.add(job_id)
            for t in self._tasks:
                if t.job_id == job_id and t.future is not None:
                    t.future.cancel()

    def pending(self) -> int:
        """Tasks submitted or running (for tests and the progress display)."""
        with self._lock:
            return len(self._tasks) + self._inbox.qsize()

    def close(self, wait: bool = True, drain_timeout_s: float = DRAIN_TIMEOUT_S) -> None:
        """Shut the pool down. With ``wait``, first let the running steps end and run the follow-up steps they queue
        (a finished job's render step), up to ``drain_timeout_s``; queued plans and chunks are dropped."""
        if self._closed:
            return
        self._closed = True
        if wait:
            self._closing.set()
            if not self._idle.wait(drain_timeout_s):
                log.warning(
                    "local executor: follow-up steps still running after %.0f s; shutting down", drain_timeout_s
                )
        self._inbox.put(None)
        self._driver.join(timeout=10)
        self._pool.shutdown(wait=wait, cancel_futures=True)

    # -- the driver thread: submits, collects results, fans out, retries
    def _submit(self, task: _Task) -> None:
        task.attempts += 1
        try:
            task.future = self._pool.submit(call_by_path, task.path, *task.args)
        except cf.process.BrokenProcessPool:  # a process died since the last collection
            self._rebuild_pool()
            task.future = self._pool.submit(call_by_path, task.path, *task.args)
        with self._lock:
            self._tasks.append(task)

    def _drive(self) -> None:
        while True:
            try:
                if self._step():
                    return
            except Exception:  # the driver must outlive any one bad task
                log.exception("local executor driver step failed")
                time.sleep(0.5)

    def _accept(self, task: _Task) -> bool:
        """Whether a task taken from the inbox runs: not for a canceled job, and only follow-ups once closing."""
        if task.job_id in self._canceled:
            return False
        return not self._closing.is_set() or task.path == RENDER

    def _drop_unstarted(self) -> None:
        """Closing: cancel the plan/chunk futures that have not started (follow-ups and running steps go on)."""
        with self._lock:
            for t in self._tasks:
                if t.path != RENDER and t.future is not None:
                    t.future.cancel()

    def _step(self) -> bool:
        """One round of the driver; True when the executor is closing."""
        try:
            while True:
                item = self._inbox.get_nowait()
                if item is None:
                    return True
                if self._accept(item):
                    self._submit(item)
        except queue_mod.Empty:
            pass
        if self._closing.is_set():
            self._drop_unstarted()
        with self._lock:
            futures = [t.future for t in self._tasks if t.future is not None]
        if not futures:
            if self._closing.is_set() and self._inbox.empty():
                self._idle.set()
            try:
                item = self._inbox.get(timeout=0.2)
            except queue_mod.Empty:
                return False
            if item is None:
                return True
            if self._accept(item):
                self._submit(item)
            return False
        cf.wait(futures, timeout=0.2, return_when=cf.FIRST_COMPLETED)
        with self._lock:
            done = [t for t in self._tasks if t.future is not None and t.future.done()]
            self._tasks = [t for t in self._tasks if t not in done]
        broken = False
        for task in done:
            broken |= self._collect(task)
        if broken:
            self._rebuild_pool()
        return False

    def _collect(self, task: _Task) -> bool:
        """Handle a finished task; True if the pool broke (a process died)."""
        fut = task.future
        assert fut is not None  # only submitted tasks are collected
        if fut.cancelled():
            return False
        exc = fut.exception()
        if exc is None:
            self._on_success(task, fut.result())
            return False
        broken = isinstance(exc, cf.process.BrokenProcessPool)
        if task.job_id in self._canceled:
            return broken
        if task.path == RENDER:  # pictures are optional: never retried, never fail the (succeeded) job
            log.error("render step of job %s failed: %s: %s", task.job_id, type(exc).__name__, exc)
            return broken
        from .retry import backoff_delay, is_transient

        if is_transient(exc):  # the database was away: not the task's fault, retry later without spending a try
            task.attempts -= 1
            task.transient_failures += 1
            delay = backoff_delay(
                task.transient_failures - 1,
                base_s=self.settings.retry_backoff_base_s,
                cap_s=self.settings.retry_backoff_cap_s,
            )
            log.warning(
                "local task %s%s: transient %s; retry in %.1f s", task.path, task.args[:2], type(exc).__name__, delay
            )
            timer = threading.Timer(delay, self._inbox.put, args=(task,))
            timer.daemon = True
            timer.start()
        elif task.attempts <= self.settings.retry_max:
            log.warning("local task %s%s failed (%s); retry %d", task.path, task.args[:2], exc, task.attempts)
            self._inbox.put(task)
        else:
            self._fail_job(task, exc)
        return broken

    def _on_success(self, task: _Task, result: Any) -> None:
        if task.job_id in self._canceled:
            return
        if task.path == PLAN:
            self._enqueue_chunks(task.job_id, (result or {}).get("chunks", []))
        elif task.path == CHUNK and (result or {}).get("finalized"):  # run_chunk finalized the job: pictures next
            self._inbox.put(_Task(task.job_id, RENDER, (task.job_id, self.database_url)))
        elif task.path == CHUNK and (result or {}).get("status") == "succeeded" and self._will_idle():
            self._enqueue_chunks(task.job_id, self._split_tail(task.job_id))

    def _will_idle(self) -> bool:
        """Whether a pool process will soon have nothing to do: fewer steps submitted or waiting than processes (a
        finished chunk's process may already run the next one the pool had lined up) and not closing."""
        with self._lock:
            outstanding = len(self._tasks)
        return not self._closing.is_set() and outstanding + self._inbox.qsize() < self.n_workers

    def _enqueue_chunks(self, job_id: str, indices: list[int]) -> None:
        for index in indices:
            self._inbox.put(_Task(job_id, CHUNK, (job_id, int(index), self.database_url)))

    def _split_tail(self, job_id: str) -> list[int]:
        """New chunks split off the job's tail for the worker that just finished (:mod:`worker.chunking`)."""
        from .chunking import split_tail
        from .runtime import get_database

        try:
            return split_tail(get_database(self.database_url), self.settings, job_id)
        except Exception:  # the job still finishes unsplit
            log.exception("tail split of job %s failed", job_id)
            return []

    def _fail_job(self, task: _Task, exc: BaseException) -> None:
        from db.queries import mark_job_failed

        from .errors import job_problem
        from .runtime import get_database

        error = job_problem("job step failed", 500, f"{task.path}{task.args[:2]}: {type(exc).__name__}: {exc}")
        with get_database(self.database_url).write() as s:
            mark_job_failed(s, task.job_id, error)

    def _rebuild_pool(self) -> None:
        old = self._pool
        self._pool = self._new_pool()
        with self._lock:
            survivors = list(self._tasks)
            self._tasks = []
        for t in survivors:  # tasks of the broken pool fail too; resubmit them on the new pool
            if t.future is not None and t.future.done() and not t.future.cancelled() and t.future.exception() is None:
                self._on_success(t, t.future.result())
            elif t.job_id not in self._canceled:
                t.attempts -= 1  # not this task's fault
                self._inbox.put(t)
        old.shutdown(wait=False, cancel_futures=True)
        time.sleep(0.05)

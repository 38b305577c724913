"""``graspset worker``: an RQ worker on the project's queue with the JSON serializer and a reaper thread.

Each chunk runs in a freshly forked work-horse (RQ's default ``Worker``), which opens its own DB engine after the
fork (:mod:`worker.runtime`); ``sim``/dartpy are imported once in the parent so horses start warm. The parent
re-registers (a new ``Worker``) every ``settings.worker_max_jobs`` chunks. SIGTERM/SIGINT = warm shutdown.

Fork safety: the parent forks a horse per chunk, so it must hold no lock another thread could own at the fork. The
SQLAlchemy mappers are configured before anything else (their configure mutex once deadlocked a horse), and the
reaper/reconciler runs in its *own spawned process* (:func:`worker.reaper.run_process`), not a thread of the parent.

Redis outages: RQ's ``Worker.work()`` raises ``redis.ConnectionError`` out of its loop when Redis is away for more
than about a second; :func:`run` waits for a running horse to end, backs off (full jitter) and starts a new
``Worker`` once Redis answers again. Chunks keep their DB rows; entries lost with Redis are re-queued by the
reconciler.

Run it as ``graspset worker`` or ``python -m worker.rq_worker`` (settings from ``GRASPSET_*``).
"""

from __future__ import annotations

import argparse
import logging
import os
import socket
import sys
import time
import uuid

from redis.exceptions import ConnectionError as RedisConnectionError
from redis.exceptions import TimeoutError as RedisTimeoutError
from rq.exceptions import StopRequested

from .reaper import ReaperProcess
from .retry import backoff_delay
from .settings import Settings, get_settings

log = logging.getLogger(__name__)


def run(
    settings: Settings | None = None,
    *,
    burst: bool = False,
    with_reaper: bool = True,
    name: str | None = None,
    max_jobs: int | None = None,
    once: bool = False,
) -> int:
    """Serve chunks until stopped (or, with ``burst``, until the queue is empty). Returns an exit code.

    After ``max_jobs`` (default ``settings.worker_max_jobs``) chunks the RQ worker re-registers in this process, or,
    with ``once``, returns 0 so a supervisor (``graspset worker``) can start a fresh process.
    """
    from redis import Redis
    from rq import Queue
    from rq.serializers import JSONSerializer

    settings = settings or get_settings()
    if not settings.redis_url:
        raise SystemExit("graspset worker needs a Redis URL (GRASPSET_REDIS_URL)")
    base = name or f"graspset-{socket.gethostname()}-{os.getpid()}"
    conn = Redis.from_url(settings.redis_url, health_check_interval=30)
    _announce_start(conn, base, settings)
    from . import jobs, rq_tasks  # noqa: F401

    jobs.preload()  # warm imports (sim, dartpy) before the horses fork

    if settings.auto_migrate:
        from db.migrate import upgrade

        upgrade(settings.database_url)
    import sqlalchemy.orm

    import db.models  # noqa: F401

    sqlalchemy.orm.configure_mappers()  # before any thread or fork: no horse inherits the configure mutex held
    queue = Queue(settings.queue_name, connection=conn, serializer=JSONSerializer)
    reaper = ReaperProcess(settings).start() if with_reaper else None
    outage = 0
    try:
        while True:
            if reaper is not None:
                reaper.ensure_alive()
            w = None
            try:
                w = _worker_class()(
                    [queue],
                    connection=conn,
                    serializer=JSONSerializer,
                    name=f"{base}-{uuid.uuid4().hex[:6]}",
                    job_monitoring_interval=settings.job_monitoring_interval_s,
                )  # talks to Redis
                _clear_start(conn, base)  # registers at once in work(): the marker is no longer needed
                w.work(
                    burst=burst,
                    max_jobs=max_jobs or settings.worker_max_jobs,
                    logging_level="WARNING",
                    with_scheduler=False,
                )
            except (RedisConnectionError, RedisTimeoutError) as exc:
                if w is not None and _stop_requested(w):
                    return 0
                if w is not None:
                    _wait_for_horse(w, settings.job_timeout_s)
                delay = backoff_delay(outage, base_s=1.0, cap_s=settings.redis_reconnect_cap_s)
                outage += 1
                log.warning(
                    "worker %s: Redis unreachable (%s); reconnecting in %.1f s (attempt %d)",
                    base,
                    type(exc).__name__,
                    delay,
                    outage,
                )
                try:
                    time.sleep(delay)
                except StopRequested:  # SIGTERM while waiting for Redis: RQ's handler of the last Worker
                    return 0
                continue
            outage = 0
            # RQ has no public "stopped by a signal" flag; a warm shutdown sets the request date.
            if burst or once or _stop_requested(w):
                return 0
            log.info("worker %s reached its job limit; re-registering", w.name)
    finally:
        _clear_start(conn, base)
        if reaper is not None:
            reaper.stop()


#: Redis key prefix of a worker that has started but not yet registered (imports, warm-up and migrations take ~15 s);
#: ``graspset worker --check`` counts it as up.
STARTING_KEY = "graspset:worker-starting:"
STARTING_TTL_S = 300


def _safe_url(url: str | None) -> str:
    """A connection URL with its password replaced by ``***``."""
    from urllib.parse import urlsplit, urlunsplit

    if not url:
        return "-"
    parts = urlsplit(url)
    if parts.password:
        netloc = parts.netloc.replace(f":{parts.password}@", ":***@")
        parts = parts._replace(netloc=netloc)
    return urlunsplit(parts)


def _announce_start(conn, base: str, settings: Settings) -> None:
    """One start-up line on stderr (name, queue, Redis, database, versions) and the "starting" marker in Redis."""
    from .versions import software_versions

    versions = software_versions()
    try:
        import rq

        versions["rq"] = rq.__version__
    except (ImportError, AttributeError):
        pass
    print(
        f"graspset worker {base}: queue {settings.queue_name!r}, Redis {_safe_url(settings.redis_url)}, database "
        f"{_safe_url(settings.database_url)}; " + ", ".join(f"{k} {v}" for k, v in sorted(versions.items())),
        file=sys.stderr,
        flush=True,
    )
    try:
        conn.set(STARTING_KEY + base, str(time.time()), ex=STARTING_TTL_S)
    except (RedisConnectionError, RedisTimeoutError):
        pass  # the loop below waits for Redis anyway


def _clear_start(conn, base: str) -> None:
    try:
        conn.delete(STARTING_KEY + base)
    except (RedisConnectionError, RedisTimeoutError):
        pass


def _worker_class():
    """RQ's ``Worker`` with a 1 s pub/sub poll: RQ starts its command listener with ``sleep_time=60`` and redis-py's
    ``PubSubWorkerThread.stop()`` joins it without a timeout, so every shutdown (warm or cold) waited up to 60 s for
    that thread (measured: a cold SIGTERM took 61 s to exit)."""
    from rq import Worker

    class GraspsetWorker(Worker):
        def subscribe(self):
            self.pubsub = self.connection.pubsub()
            self.pubsub.subscribe(**{self.pubsub_channel_name: self.handle_payload})
            self.pubsub_thread = self.pubsub.run_in_thread(  # type: ignore[assignment]
                sleep_time=1.0, daemon=True, exception_handler=self._pubsub_exception_handler
            )

    return GraspsetWorker


def _stop_requested(w) -> bool:
    return bool(w._stop_requested or getattr(w, "_shutdown_requested_date", None))


def _wait_for_horse(w, timeout_s: float) -> None:
    """A horse may still be evaluating when its parent lost Redis: let it finish its chunk (its writes go to SQL)
    before a new Worker forks another one (no two chunks on one worker's core)."""
    pid = getattr(w, "horse_pid", 0) or 0
    if pid <= 0:
        return
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            done, _ = os.waitpid(pid, os.WNOHANG)
        except ChildProcessError:
            return
        if done:
            return
        time.sleep(0.5)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m worker.rq_worker", description=__doc__.splitlines()[0])
    parser.add_argument("--burst", action="store_true", help="exit when the queue is empty")
    parser.add_argument("--no-reaper", action="store_true", help="do not run the reaper/reconciler thread")
    parser.add_argument("--name", default=None)
    parser.add_argument(
        "--max-jobs", type=int, default=None, help="exit 0 after this many chunks (a supervisor restarts the process)"
    )
    args = parser.parse_args(argv)
    import faulthandler
    import signal

    faulthandler.register(signal.SIGUSR1, all_threads=True)  # `kill -USR1 <pid>`: every thread's stack to stderr
    logging.basicConfig(level=logging.WARNING, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    return run(
        burst=args.burst,
        with_reaper=not args.no_reaper,
        name=args.name,
        max_jobs=args.max_jobs,
        once=args.max_jobs is not None,
    )


if __name__ == "__main__":
    sys.exit(main())

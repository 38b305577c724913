"""``graspset worker``: an RQ worker on the project's queue with the JSON serializer and a reaper thread.

Each chunk runs in a freshly forked work-horse (RQ's default ``Worker``), which opens its own DB engine after the
fork (:mod:`worker.runtime`); ``sim``/dartpy are imported once in the parent so horses start warm. The parent
re-registers (a new ``Worker``) every ``settings.worker_max_jobs`` chunks. SIGTERM/SIGINT = warm shutdown.

Run it as ``graspset worker`` or ``python -m worker.rq_worker`` (settings from ``GRASPSET_*``).
"""

from __future__ import annotations

import argparse
import logging
import os
import socket
import sys
import uuid

from .reaper import Reaper
from .settings import Settings, get_settings

log = logging.getLogger(__name__)


def run(settings: Settings | None = None, *, burst: bool = False, with_reaper: bool = True,
        name: str | None = None, max_jobs: int | None = None, once: bool = False) -> int:
    """Serve chunks until stopped (or, with ``burst``, until the queue is empty). Returns an exit code.

    After ``max_jobs`` (default ``settings.worker_max_jobs``) chunks the RQ worker re-registers in this process, or,
    with ``once``, returns 0 so a supervisor (``graspset worker``) can start a fresh process.
    """
    from redis import Redis
    from rq import Queue, Worker
    from rq.serializers import JSONSerializer

    settings = settings or get_settings()
    if not settings.redis_url:
        raise SystemExit("graspset worker needs a Redis URL (GRASPSET_REDIS_URL)")
    from . import jobs, rq_tasks  # noqa: F401

    jobs.preload()  # warm imports (sim, dartpy) before the horses fork

    if settings.auto_migrate:
        from db.migrate import upgrade

        upgrade(settings.database_url)
    conn = Redis.from_url(settings.redis_url)
    queue = Queue(settings.queue_name, connection=conn, serializer=JSONSerializer)
    reaper = Reaper(settings, connection=conn).start() if with_reaper else None
    base = name or f"graspset-{socket.gethostname()}-{os.getpid()}"
    try:
        while True:
            w = Worker([queue], connection=conn, serializer=JSONSerializer,
                       name=f"{base}-{uuid.uuid4().hex[:6]}",
                       job_monitoring_interval=settings.job_monitoring_interval_s)
            w.work(burst=burst, max_jobs=max_jobs or settings.worker_max_jobs, logging_level="WARNING",
                   with_scheduler=False)
            # RQ has no public "stopped by a signal" flag; a warm shutdown sets the request date.
            if burst or once or w._stop_requested or getattr(w, "_shutdown_requested_date", None):
                return 0
            log.info("worker %s reached its job limit; re-registering", w.name)
    finally:
        if reaper is not None:
            reaper.stop()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m worker.rq_worker", description=__doc__.splitlines()[0])
    parser.add_argument("--burst", action="store_true", help="exit when the queue is empty")
    parser.add_argument("--no-reaper", action="store_true", help="do not run the reaper/reconciler thread")
    parser.add_argument("--name", default=None)
    parser.add_argument("--max-jobs", type=int, default=None, help="exit 0 after this many chunks (a supervisor "
                                                                   "restarts the process)")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    return run(burst=args.burst, with_reaper=not args.no_reaper, name=args.name, max_jobs=args.max_jobs,
               once=args.max_jobs is not None)


if __name__ == "__main__":
    sys.exit(main())

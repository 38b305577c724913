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
        name: str | None = None) -> int:
    """Serve chunks until stopped (or, with ``burst``, until the queue is empty). Returns an exit code."""
    from redis import Redis
    from rq import Queue, Worker
    from rq.serializers import JSONSerializer

    settings = settings or get_settings()
    if not settings.redis_url:
        raise SystemExit("graspset worker needs a Redis URL (GRASPSET_REDIS_URL)")
    import worker.rq_tasks  # noqa: F401 - warm imports (sim, dartpy) before the horses fork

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
            w.work(burst=burst, max_jobs=settings.worker_max_jobs, logging_level="WARNING",
                   with_scheduler=False)
            if burst or w._stop_requested:  # noqa: SLF001 - RQ exposes no public flag for "stopped by a signal"
                return 0
            log.info("worker %s served %d jobs; re-registering", w.name, settings.worker_max_jobs)
    finally:
        if reaper is not None:
            reaper.stop()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m worker.rq_worker", description=__doc__.splitlines()[0])
    parser.add_argument("--burst", action="store_true", help="exit when the queue is empty")
    parser.add_argument("--no-reaper", action="store_true", help="do not run the reaper/reconciler thread")
    parser.add_argument("--name", default=None)
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    return run(burst=args.burst, with_reaper=not args.no_reaper, name=args.name)


if __name__ == "__main__":
    sys.exit(main())

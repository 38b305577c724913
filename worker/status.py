"""What the dashboard shows about the executor: its kind, the workers online and the queue depth.

RQ: workers registered on the job queue (``Worker.count``) and entries waiting in it (``Queue.count``), plus the
started-registry size as detail (read with ``cleanup=False`` so looking never triggers abandoned-job recovery — see
rq-dashboard PR #517). Local: the pool size and the tasks submitted or running. Imports nothing of ``sim``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any


@dataclass(frozen=True)
class ExecutorStatus:
    kind: str  # "rq" | "local" | "none"
    workers_online: int | None  # None when it cannot be known (e.g. Redis unreachable)
    queue_depth: int | None  # entries waiting (RQ) / tasks submitted or running (local)
    detail: str | None = None

    def to_json(self) -> dict[str, Any]:
        return asdict(self)


def rq_status(connection, queue_name: str) -> ExecutorStatus:
    """Workers listening on ``queue_name`` and its depth, straight from Redis."""
    from rq import Queue, Worker
    from rq.registry import StartedJobRegistry
    from rq.serializers import JSONSerializer

    try:
        queue = Queue(queue_name, connection=connection, serializer=JSONSerializer)
        workers = Worker.count(connection=connection, queue=queue)
        depth = queue.count
        running = StartedJobRegistry(queue_name, connection=connection).get_job_count(cleanup=False)
    except Exception as exc:  # noqa: BLE001 - any Redis error: show it, never break the page
        return ExecutorStatus("rq", None, None, f"Redis unreachable: {type(exc).__name__}")
    return ExecutorStatus("rq", int(workers), int(depth), f"queue '{queue_name}', {running} running")


def executor_status(settings: Any, executor: Any = None) -> ExecutorStatus:
    """The status of ``executor`` (the API's executor object) or, without one, of the RQ queue the settings name."""
    kind = getattr(executor, "kind", None)
    if kind == "local":
        pending = executor.pending() if hasattr(executor, "pending") else None
        return ExecutorStatus("local", int(getattr(executor, "n_workers", 0)) or None, pending, "embedded process pool")
    queue_name = getattr(settings, "queue_name", "graspset")
    if kind == "rq" and getattr(executor, "connection", None) is not None:
        return rq_status(executor.connection, queue_name)
    redis_url = getattr(settings, "redis_url", None)
    if redis_url:
        from redis import Redis

        conn = Redis.from_url(redis_url, socket_timeout=2, socket_connect_timeout=2)
        try:
            return rq_status(conn, queue_name)
        finally:
            conn.close()
    return ExecutorStatus("none", None, None, "no executor in this process")

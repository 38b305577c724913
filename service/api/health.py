"""``/healthz``: can this API reach its database and (when configured) Redis? 200 if so, else 503.

It also counts *stuck* jobs: queued or running, and neither the job row nor any of its chunks changed for
``settings.stuck_after_s`` (no live chunk: every worker died, or work was lost and nothing recovered it). Stuck jobs
make the status ``degraded`` with HTTP 200 (the API itself serves; an operator or alert should look), listing up to
20 of their ids; an unreachable store is ``degraded`` with 503.
"""

from __future__ import annotations

from datetime import timedelta

import sqlalchemy as sa
from fastapi import APIRouter, Request, Response

from db.models import Chunk, Job, JobStatus, utcnow
from service.api.schemas import Health

router = APIRouter(tags=["health"])


def redis_reachable(url: str, timeout_s: float = 2.0) -> bool:
    import redis

    client = redis.Redis.from_url(url, socket_timeout=timeout_s, socket_connect_timeout=timeout_s)
    try:
        return bool(client.ping())
    except redis.RedisError:
        return False
    finally:
        client.close()


@router.get("/healthz", response_model=Health, responses={503: {"model": Health, "description": "degraded"}})
def healthz(request: Request, response: Response) -> Health:
    settings = request.app.state.settings
    db_ok = request.app.state.db.ping()
    redis_ok = redis_reachable(settings.redis_url) if settings.redis_url else None
    ok = db_ok and redis_ok is not False
    if not ok:
        response.status_code = 503
    stuck = stuck_jobs(request.app.state.db, getattr(settings, "stuck_after_s", 900.0)) if db_ok else None
    return Health(
        status="ok" if ok and not stuck else "degraded",
        database=db_ok,
        redis=redis_ok,
        executor="local" if not settings.redis_url else "rq",
        stuck_jobs=None if stuck is None else len(stuck),
        stuck_job_ids=(stuck or [])[:20],
    )


def stuck_jobs(db, after_s: float) -> list[str] | None:
    """Ids of queued/running jobs with no change to the job or any of its chunks for ``after_s`` seconds."""
    cutoff = utcnow() - timedelta(seconds=after_s)
    recent_chunk = (
        sa.select(Chunk.id)
        .where(
            Chunk.job_id == Job.id,
            sa.or_(Chunk.heartbeat_at >= cutoff, Chunk.started_at >= cutoff, Chunk.finished_at >= cutoff),
        )
        .exists()
    )
    q = (
        sa.select(Job.id)
        .where(Job.status.in_([JobStatus.queued, JobStatus.running]), Job.updated_at < cutoff, ~recent_chunk)
        .order_by(Job.updated_at)
        .limit(1000)
    )
    try:
        with db.session() as s:
            return list(s.scalars(q))
    except sa.exc.SQLAlchemyError:
        return None

"""``/healthz``: can this API reach its database and (when configured) Redis? 200 if so, else 503."""

from __future__ import annotations

from fastapi import APIRouter, Request, Response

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
    return Health(status="ok" if ok else "degraded", database=db_ok, redis=redis_ok,
                  executor="local" if not settings.redis_url else "rq")

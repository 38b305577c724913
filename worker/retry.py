"""Retrying what infrastructure breaks for a while: exponential backoff with full jitter, transient errors only.

A *transient* error is one that a later attempt of the same work would not hit again: the database or Redis went
away (server restart, fail-over, a network blip) — SQLAlchemy ``OperationalError`` / ``InterfaceError`` / an
invalidated connection, redis-py ``ConnectionError`` / ``TimeoutError`` / ``BusyLoadingError``. Those are retried in
the process that hit them, with backoff, inside a time window; they never spend a queue entry's retry budget
(``settings.retry_max``, which is for crashes and bugs). Everything else is *permanent* and propagates at once.

The delays follow the "full jitter" scheme (AWS Architecture Blog, "Exponential Backoff And Jitter", 2015):
``sleep = uniform(0, min(cap, base · 2^attempt))`` — concurrent workers that lost the same database do not come back
in lock-step. Imports neither ``sim`` nor ``rq``.
"""

from __future__ import annotations

import logging
import random
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, TypeVar

if TYPE_CHECKING:
    from sqlalchemy.orm import Session

    from db.session import Database

log = logging.getLogger(__name__)
T = TypeVar("T")

#: Defaults (s): first delay at most 0.5 s, no delay above 10 s, give up on one operation after 5 minutes.
BACKOFF_BASE_S = 0.5
BACKOFF_CAP_S = 10.0
TRANSIENT_WINDOW_S = 300.0


def backoff_delay(
    attempt: int, *, base_s: float = BACKOFF_BASE_S, cap_s: float = BACKOFF_CAP_S, rng: random.Random | None = None
) -> float:
    """The full-jitter delay before retry number ``attempt`` (0 = the first retry): uniform in
    [0, min(cap, base·2^n)]."""
    ceiling = min(cap_s, base_s * (2.0 ** max(int(attempt), 0)))
    return (rng or random).uniform(0.0, ceiling)


def is_transient(exc: BaseException) -> bool:
    """True for errors that mean "the database or Redis was unreachable", not "this work is wrong"."""
    import redis.exceptions as r_exc
    import sqlalchemy.exc as sa_exc

    if isinstance(exc, sa_exc.DBAPIError) and getattr(exc, "connection_invalidated", False):
        return True
    if isinstance(exc, (sa_exc.OperationalError, sa_exc.InterfaceError, sa_exc.DisconnectionError)):
        return True
    if isinstance(exc, sa_exc.TimeoutError):  # QueuePool checkout timed out (the server hangs)
        return True
    if isinstance(exc, (r_exc.ConnectionError, r_exc.TimeoutError, r_exc.BusyLoadingError)):
        return True
    if isinstance(exc, (ConnectionError, TimeoutError)) and not _is_rq_timeout(exc):
        return True
    cause = exc.__cause__ or exc.__context__
    return cause is not None and cause is not exc and _is_driver_disconnect(cause)


def _is_driver_disconnect(exc: BaseException) -> bool:
    name = type(exc).__name__
    return name in ("OperationalError", "InterfaceError", "AdminShutdown", "ConnectionFailure")


def _is_rq_timeout(exc: BaseException) -> bool:
    try:
        from rq.timeouts import BaseTimeoutException
    except ImportError:  # pragma: no cover
        return False
    return isinstance(exc, BaseTimeoutException)


def retry_transient(
    fn: Callable[[], T],
    *,
    what: str = "operation",
    window_s: float = TRANSIENT_WINDOW_S,
    base_s: float = BACKOFF_BASE_S,
    cap_s: float = BACKOFF_CAP_S,
    sleep: Callable[[float], None] = time.sleep,
    clock: Callable[[], float] = time.monotonic,
    on_retry: Callable[[BaseException, int, float], None] | None = None,
) -> T:
    """Call ``fn()``; on a transient error wait (backoff with jitter) and call it again, until ``window_s`` seconds
    have passed since the first failure — then the last transient error propagates. Permanent errors propagate at
    once. ``fn`` must be safe to repeat (our writes are idempotent or one rolled-back transaction)."""
    attempt = 0
    first_failure: float | None = None
    while True:
        try:
            return fn()
        except Exception as exc:
            if not is_transient(exc):
                raise
            now = clock()
            if first_failure is None:
                first_failure = now
            if now - first_failure >= window_s:
                log.error("%s: still failing after %.0f s (%s); giving up", what, now - first_failure, exc)
                raise
            delay = min(backoff_delay(attempt, base_s=base_s, cap_s=cap_s), max(window_s - (now - first_failure), 0.0))
            log.warning(
                "%s: transient %s (%s); retry %d in %.2f s",
                what,
                type(exc).__name__,
                str(exc).splitlines()[0][:200] if str(exc) else "",
                attempt + 1,
                delay,
            )
            if on_retry is not None:
                on_retry(exc, attempt, delay)
            sleep(delay)
            attempt += 1


def retry_per_settings(fn: Callable[[], T], what: str, settings: Any) -> T:
    """:func:`retry_transient` with the window and backoff of ``settings`` (a :class:`worker.settings.Settings`)."""
    return retry_transient(
        fn,
        what=what,
        window_s=settings.transient_retry_window_s,
        base_s=settings.retry_backoff_base_s,
        cap_s=settings.retry_backoff_cap_s,
    )


def write_retrying(db: Database, settings: Any, what: str, fn: Callable[[Session], T]) -> T:
    """``fn(session)`` in one write transaction of ``db``, retried with backoff while the database is unreachable."""

    def attempt() -> T:
        with db.write() as s:
            return fn(s)

    return retry_per_settings(attempt, what, settings)

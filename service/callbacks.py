"""Job-completion callbacks: once a job with a ``callback_url`` is terminal (succeeded, failed or canceled), POST it
the job's final JSON (the body of ``GET /v1/jobs/{id}``), retrying with backoff until a 2xx answer.

The ``job_callbacks`` row is written with the job at submit; :func:`deliver_due` finds the rows of terminal jobs
whose next attempt is due, claims one attempt each with a guarded UPDATE (several API processes never send the
same attempt twice) and posts. Any answer but 2xx, a timeout or a connection error schedules the next attempt
``min(cap, base·2^(n-1))·U(½, 1)`` seconds later, up to ``callback_max_attempts``; then the callback is ``failed``
with the last error. Redirects are not followed. The host is checked against the allow-list again before every
attempt (a host removed from it gets nothing more). With ``callback_secret`` the body is signed:
``X-Graspset-Signature: sha256=<hex HMAC-SHA256 of the body>``.

:class:`CallbackDispatcher` runs :func:`deliver_due` every ``callback_poll_interval_s`` in a thread of the API
process (both executors: the job ends in a worker, the callback leaves from the API).
"""

from __future__ import annotations

import hashlib
import hmac
import json
import logging
import random
from datetime import timedelta
from typing import Any

import httpx

from db import queries
from db.models import CallbackState, utcnow
from db.session import Database
from service import views
from worker.errors import CallbackNotAllowed
from worker.periodic import PeriodicThread
from worker.settings import Settings
from worker.spec import check_callback_url

log = logging.getLogger(__name__)

#: Extra seconds an attempt keeps its claim beyond the HTTP timeout (a dispatcher that dies mid-attempt frees it).
LEASE_MARGIN_S = 30.0


def next_delay_s(attempt: int, base_s: float, cap_s: float, rng: random.Random | None = None) -> float:
    """Seconds before attempt ``attempt + 1`` after ``attempt`` attempts failed (1 = the first)."""
    ceiling = min(cap_s, base_s * 2.0 ** max(attempt - 1, 0))
    return ceiling * (0.5 + 0.5 * (rng or random).random())


def _headers(payload: bytes, job_id: str, attempt: int, settings: Settings) -> dict[str, str]:
    from service.app import _version

    headers = {
        "Content-Type": "application/json",
        "User-Agent": f"graspset/{_version()}",
        "X-Graspset-Job-Id": job_id,
        "X-Graspset-Delivery-Attempt": str(attempt),
    }
    secret = settings.callback_secret
    if secret is not None:
        digest = hmac.new(secret.get_secret_value().encode(), payload, hashlib.sha256).hexdigest()
        headers["X-Graspset-Signature"] = f"sha256={digest}"
    return headers


def deliver_due(db: Database, settings: Settings, client: httpx.Client | None = None) -> int:
    """One pass: attempt every callback that is due. Returns how many attempts were made."""
    with db.session() as s:
        due = [(c.job_id, c.url, c.attempts) for c in queries.due_callbacks(s, utcnow())]
    if not due:
        return 0
    own = client is None
    client = client or httpx.Client(follow_redirects=False)
    made = 0
    try:
        for job_id, url, attempts in due:
            lease = utcnow() + timedelta(seconds=settings.callback_timeout_s + LEASE_MARGIN_S)
            with db.write() as s:
                if not queries.claim_callback(s, job_id, attempts, lease):
                    continue  # another dispatcher has it
            made += 1
            _attempt(db, settings, client, job_id, url, attempts + 1)
    finally:
        if own:
            client.close()
    return made


def _attempt(db: Database, settings: Settings, client: httpx.Client, job_id: str, url: str, attempt: int) -> None:
    status: int | None = None
    error: str | None = None
    try:
        check_callback_url(url, list(settings.callback_allowed_hosts))
    except CallbackNotAllowed as exc:
        with db.write() as s:
            queries.record_callback_attempt(s, job_id, state=CallbackState.failed, status=None, error=str(exc))
        return
    with db.session() as s:
        body: dict[str, Any] = views.job_detail(s, job_id).model_dump(mode="json")
    payload = json.dumps(body).encode()
    try:
        r = client.post(
            url,
            content=payload,
            headers=_headers(payload, job_id, attempt, settings),
            timeout=settings.callback_timeout_s,
        )
        status = r.status_code
        if not 200 <= status < 300:
            error = f"HTTP {status}: {r.text[:200]}"
    except httpx.HTTPError as exc:
        error = f"{type(exc).__name__}: {exc}"[:500]
    if error is None:
        state, next_at = CallbackState.delivered, None
    elif attempt >= settings.callback_max_attempts:
        state, next_at = CallbackState.failed, None
        log.warning("callback of job %s given up after %d attempts: %s", job_id, attempt, error)
    else:
        delay = next_delay_s(attempt, settings.callback_backoff_base_s, settings.callback_backoff_cap_s)
        state, next_at = CallbackState.pending, utcnow() + timedelta(seconds=delay)
    with db.write() as s:
        queries.record_callback_attempt(s, job_id, state=state, status=status, error=error, next_attempt_at=next_at)


class CallbackDispatcher:
    """A daemon thread calling :func:`deliver_due` every ``settings.callback_poll_interval_s``."""

    def __init__(self, db: Database, settings: Settings) -> None:
        self.db, self.settings = db, settings
        self._thread = PeriodicThread(
            "graspset-callbacks",
            settings.callback_poll_interval_s,
            lambda client: deliver_due(self.db, self.settings, client),
            "callback delivery pass",
            context=lambda: httpx.Client(follow_redirects=False),
        )

    def start(self) -> CallbackDispatcher:
        self._thread.start()
        return self

    def stop(self, timeout: float = 5.0) -> None:
        self._thread.stop(timeout)

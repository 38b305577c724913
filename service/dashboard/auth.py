"""Dashboard access when the API has keys (``settings.api_keys_read`` / ``api_keys_submit``).

A browser cannot attach an ``X-API-Key`` header to page loads, so the dashboard also accepts a session cookie set by
its login form (HttpOnly, SameSite=Strict, Secure over TLS or behind a trusted TLS proxy). The cookie holds a signed
session token (:class:`service.api.web_security.SessionTokens`: scope, key fingerprint, expiry), never the key.
Read keys open the pages; cancelling needs a submit key and goes through ``POST /dashboard/jobs/{id}/cancel`` with a
custom header (not sendable cross-site without CORS) against CSRF.
With no keys configured everything is open and the cancel button calls ``DELETE /v1/jobs/{id}`` directly.
"""

from __future__ import annotations

from urllib.parse import quote

from fastapi import Request

COOKIE = "graspset_session"
CSRF_HEADER = "X-Graspset-Dashboard"


def keys_enabled(request: Request) -> bool:
    keys = getattr(request.app.state, "api_keys", None)
    return bool(keys is not None and keys.enabled)


def scope(request: Request) -> str | None:
    """``"submit"``, ``"read"`` or None for the caller; ``"submit"`` when the API has no keys."""
    keys = getattr(request.app.state, "api_keys", None)
    if keys is None or not keys.enabled:
        return "submit"
    key = request.headers.get("x-api-key")
    if key:
        return keys.scope_of(key)
    sessions = getattr(request.app.state, "sessions", None)
    return sessions.scope_of(request.cookies.get(COOKIE)) if sessions is not None else None


def login_url(request: Request) -> str:
    target = request.url.path + (f"?{request.url.query}" if request.url.query else "")
    return f"/dashboard/login?next={quote(target, safe='')}"

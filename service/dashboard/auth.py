"""Dashboard access when the API has keys (``settings.api_keys_read`` / ``api_keys_submit``).

A browser cannot attach an ``X-API-Key`` header to page loads, so the dashboard also accepts the key from a cookie
set by its login form (HttpOnly, SameSite=Strict). Read keys open the pages; cancelling needs a submit key and goes
through ``POST /dashboard/jobs/{id}/cancel`` with a custom header (not sendable cross-site without CORS) against CSRF.
With no keys configured everything is open and the cancel button calls ``DELETE /v1/jobs/{id}`` directly.
"""

from __future__ import annotations

from urllib.parse import quote

from fastapi import Request

COOKIE = "graspset_key"
CSRF_HEADER = "X-Graspset-Dashboard"


def keys_enabled(request: Request) -> bool:
    keys = getattr(request.app.state, "api_keys", None)
    return bool(keys is not None and keys.enabled)


def scope(request: Request) -> str | None:
    """``"submit"``, ``"read"`` or None for the caller; ``"submit"`` when the API has no keys."""
    keys = getattr(request.app.state, "api_keys", None)
    if keys is None or not keys.enabled:
        return "submit"
    key = request.headers.get("x-api-key") or request.cookies.get(COOKIE)
    return keys.scope_of(key) if key else None


def login_url(request: Request) -> str:
    target = request.url.path + (f"?{request.url.query}" if request.url.query else "")
    return f"/dashboard/login?next={quote(target, safe='')}"

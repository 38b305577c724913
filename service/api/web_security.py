"""Browser-facing protections of the API and dashboard (issue 10, item 5).

* :class:`SecurityHeadersMiddleware` — on every response: ``X-Content-Type-Options: nosniff``,
  ``X-Frame-Options: DENY`` and ``Content-Security-Policy: frame-ancestors 'none'`` (no framing, so no
  click-jacking of the cancel button), ``Referrer-Policy: same-origin``.
* :class:`CrossSiteRequestMiddleware` — CSRF protection for state-changing requests. A multipart or form POST is
  a "simple" request that any web page can make to a local server without CORS; browsers mark such requests with
  ``Origin`` (and ``Sec-Fetch-Site``). POST/PUT/PATCH/DELETE are refused (403 problem+json, ``cross-origin-request``)
  when ``Sec-Fetch-Site`` is ``cross-site`` or the ``Origin`` is not this server's own (its ``Host``, or the
  ``X-Forwarded-Host`` a trusted proxy sets) nor in ``settings.allowed_origins``. Non-browser clients (curl,
  httpx, planners) send neither header and are unaffected. This holds with and without API keys.
* :func:`request_is_https` — whether the client's connection is TLS: the request scheme, or ``X-Forwarded-Proto``
  when the peer is a trusted proxy (``settings.trusted_proxies``); the dashboard cookie's ``Secure`` flag follows it.
* :class:`SessionTokens` — what the dashboard cookie holds: an HMAC-signed token naming the key's scope, a key
  fingerprint and an expiry — never the key. It stops working when the key is removed from the settings.
"""

from __future__ import annotations

import base64
import hashlib
import hmac
import json
import secrets
import time
from collections.abc import Iterable
from urllib.parse import urlsplit

from starlette.types import ASGIApp, Message, Receive, Scope, Send

from service.api.problems import PROBLEM_MEDIA_TYPE, TYPE_PREFIX

SECURITY_HEADERS = (
    (b"x-content-type-options", b"nosniff"),
    (b"x-frame-options", b"DENY"),
    (b"referrer-policy", b"same-origin"),
)
FRAME_ANCESTORS = b"frame-ancestors 'none'"
UNSAFE_METHODS = ("POST", "PUT", "PATCH", "DELETE")


class SecurityHeadersMiddleware:
    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return

        async def send_with_headers(message: Message) -> None:
            if message["type"] == "http.response.start":
                headers = list(message.get("headers", []))
                present = {k.lower() for k, _ in headers}
                headers += [(k, v) for k, v in SECURITY_HEADERS if k not in present]
                if b"content-security-policy" in present:
                    headers = [
                        (
                            k,
                            v + b"; " + FRAME_ANCESTORS
                            if k.lower() == b"content-security-policy" and b"frame-ancestors" not in v
                            else v,
                        )
                        for k, v in headers
                    ]
                else:
                    headers.append((b"content-security-policy", FRAME_ANCESTORS))
                message = {**message, "headers": headers}
            await send(message)

        await self.app(scope, receive, send_with_headers)


def _header(scope: Scope, name: bytes) -> str | None:
    for k, v in scope.get("headers", []):
        if k == name:
            return v.decode("latin-1")
    return None


def _peer_is_trusted(scope: Scope, trusted: Iterable[str]) -> bool:
    client = scope.get("client")
    return client is not None and client[0] in set(trusted)


def request_is_https(scope_or_request, trusted_proxies: Iterable[str]) -> bool:
    scope = getattr(scope_or_request, "scope", scope_or_request)
    if scope.get("scheme") == "https":
        return True
    if _peer_is_trusted(scope, trusted_proxies):
        proto = (_header(scope, b"x-forwarded-proto") or "").split(",")[0].strip().lower()
        return proto == "https"
    return False


class CrossSiteRequestMiddleware:
    def __init__(
        self, app: ASGIApp, *, allowed_origins: Iterable[str] = (), trusted_proxies: Iterable[str] = ()
    ) -> None:
        self.app = app
        self.allowed = {o.rstrip("/").lower() for o in allowed_origins}
        self.trusted = tuple(trusted_proxies)

    def _own_hosts(self, scope: Scope) -> set[str]:
        hosts = set()
        host = _header(scope, b"host")
        if host:
            hosts.add(host.lower())
        if _peer_is_trusted(scope, self.trusted):
            fwd = _header(scope, b"x-forwarded-host")
            if fwd:
                hosts.add(fwd.split(",")[0].strip().lower())
        return hosts

    def _refusal(self, scope: Scope) -> str | None:
        site = (_header(scope, b"sec-fetch-site") or "").lower()
        origin = _header(scope, b"origin")
        if origin is not None:
            o = origin.rstrip("/").lower()
            if o in self.allowed:
                return None
            parts = urlsplit(o)
            if o == "null" or not parts.netloc or parts.netloc not in self._own_hosts(scope):
                return f"cross-origin {scope.get('method')} from {origin!r} refused (CSRF protection)"
            return None
        if site == "cross-site":
            return f"cross-site {scope.get('method')} refused (CSRF protection)"
        return None

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] == "http" and scope.get("method") in UNSAFE_METHODS:
            why = self._refusal(scope)
            if why is not None:
                body = json.dumps(
                    {
                        "type": TYPE_PREFIX + "cross-origin-request",
                        "title": "Forbidden",
                        "status": 403,
                        "detail": why,
                        "instance": scope.get("path"),
                    }
                ).encode()
                await send(
                    {
                        "type": "http.response.start",
                        "status": 403,
                        "headers": [
                            (b"content-type", PROBLEM_MEDIA_TYPE.encode()),
                            (b"content-length", str(len(body)).encode()),
                        ],
                    }
                )
                await send({"type": "http.response.body", "body": body})
                return
        await self.app(scope, receive, send)


def _b64(data: bytes) -> str:
    return base64.urlsafe_b64encode(data).rstrip(b"=").decode()


def key_fingerprint(key: str) -> str:
    return hashlib.sha256(("graspset-key\0" + key).encode()).hexdigest()[:24]


class SessionTokens:
    """Signed dashboard session tokens ``<payload>.<hmac>``; payload = base64 JSON ``{s: scope, k: fingerprint,
    e: expiry}``. The signing secret is ``settings.session_secret`` or, if unset, derived from the configured keys
    (so every API process with the same keys accepts the same tokens, and changing the keys ends all sessions)."""

    def __init__(self, keys, *, secret: str | None = None, ttl_s: float = 12 * 3600) -> None:
        self.keys = keys
        material = secret or "\0".join(sorted(keys.read) + ["|"] + sorted(keys.submit))
        self._secret = hashlib.sha256(("graspset-session\0" + material).encode()).digest()
        self.ttl_s = float(ttl_s)
        self._by_fingerprint = {key_fingerprint(k): k for k in (*keys.read, *keys.submit)}

    def issue(self, key: str, now: float | None = None) -> str | None:
        scope = self.keys.scope_of(key)
        if scope is None:
            return None
        payload = _b64(
            json.dumps(
                {
                    "s": scope,
                    "k": key_fingerprint(key),
                    "e": int((now or time.time()) + self.ttl_s),
                    "n": secrets.token_hex(8),
                },
                separators=(",", ":"),
            ).encode()
        )
        return payload + "." + _b64(hmac.new(self._secret, payload.encode(), hashlib.sha256).digest())

    def scope_of(self, token: str | None, now: float | None = None) -> str | None:
        """The token's scope if it is authentic, unexpired and its key is still configured; else None."""
        if not token or token.count(".") != 1:
            return None
        payload, mac = token.split(".")
        good = _b64(hmac.new(self._secret, payload.encode(), hashlib.sha256).digest())
        if not hmac.compare_digest(mac, good):
            return None
        try:
            data = json.loads(base64.urlsafe_b64decode(payload + "=" * (-len(payload) % 4)))
        except (ValueError, TypeError):
            return None
        if not isinstance(data, dict) or float(data.get("e", 0)) < (now or time.time()):
            return None
        key = self._by_fingerprint.get(str(data.get("k")))
        if key is None:
            return None
        return self.keys.scope_of(key)  # the key's scope now (not what it was at login)

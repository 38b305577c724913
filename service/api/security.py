"""Optional API keys (``X-API-Key`` header) with two scopes: *read* (GET) and *submit* (uploads, jobs, cancel).

With no keys configured the API is open. Once any key is configured, every ``/v1`` route needs one: a read key
opens the read routes, a submit key opens everything. Keys are compared in constant time.
"""

from __future__ import annotations

import secrets
from dataclasses import dataclass, field
from typing import Annotated

from fastapi import Depends, Request, Security
from fastapi.security import APIKeyHeader

from service.api.problems import ProblemError

api_key_header = APIKeyHeader(name="X-API-Key", auto_error=False, description="read-only or submit key")


@dataclass(frozen=True)
class ApiKeys:
    """The configured keys (plain strings from settings)."""

    read: tuple[str, ...] = field(default_factory=tuple)
    submit: tuple[str, ...] = field(default_factory=tuple)

    @property
    def enabled(self) -> bool:
        return bool(self.read or self.submit)

    def scope_of(self, key: str) -> str | None:
        """``"submit"``, ``"read"`` or None for an unknown key."""
        if any(secrets.compare_digest(key.encode(), k.encode()) for k in self.submit):
            return "submit"
        if any(secrets.compare_digest(key.encode(), k.encode()) for k in self.read):
            return "read"
        return None


def _check(request: Request, key: str | None, need: str) -> None:
    keys: ApiKeys = request.app.state.api_keys
    if not keys.enabled:
        return
    if not key:
        raise ProblemError(
            401, "missing-api-key", "this API needs an X-API-Key header", headers={"WWW-Authenticate": "APIKey"}
        )
    scope = keys.scope_of(key)
    if scope is None:
        raise ProblemError(401, "invalid-api-key", "the X-API-Key is not known", headers={"WWW-Authenticate": "APIKey"})
    if need == "submit" and scope != "submit":
        raise ProblemError(403, "read-only-api-key", "this key may read but not submit or cancel")


async def require_read(request: Request, key: Annotated[str | None, Security(api_key_header)] = None) -> None:
    _check(request, key, "read")


async def require_submit(request: Request, key: Annotated[str | None, Security(api_key_header)] = None) -> None:
    _check(request, key, "submit")


ReadAccess = Depends(require_read)
SubmitAccess = Depends(require_submit)

"""An ASGI middleware that caps request bodies while they stream: ``max_bytes`` on upload paths (meshes), a much
smaller ``max_other_bytes`` on every other POST/PUT/PATCH (JSON bodies, forms).

FastAPI/Starlette put no cap on multipart *file* parts, so the limit is enforced here twice: a declared
``Content-Length`` above the limit is refused before any byte is read, and a body without one (chunked) is
counted as it arrives and refused as soon as the count passes the limit. Both give 413 problem+json.
"""

from __future__ import annotations

import json

from fastapi import HTTPException
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from service.api.problems import PROBLEM_MEDIA_TYPE, TYPE_PREFIX


class UploadTooLarge(HTTPException):
    """Raised from ``receive`` once the streamed body passes the limit; FastAPI re-raises HTTP errors from there."""

    def __init__(self, limit: int) -> None:
        super().__init__(status_code=413, detail=f"request body larger than the limit of {limit} bytes")
        self.slug = "upload-too-large"
        self.extra = {"limit_bytes": limit}


class UploadLimitMiddleware:
    """Refuse bodies larger than ``max_bytes`` on POST/PUT requests whose path starts with one of ``prefixes``, and
    larger than ``max_other_bytes`` (if given) on every other POST/PUT/PATCH."""

    def __init__(
        self,
        app: ASGIApp,
        max_bytes: int,
        prefixes: tuple[str, ...] = ("/v1/objects",),
        max_other_bytes: int | None = None,
    ) -> None:
        self.app = app
        self.max_bytes = int(max_bytes)
        self.prefixes = prefixes
        self.max_other_bytes = None if max_other_bytes is None else int(max_other_bytes)

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or scope.get("method") not in ("POST", "PUT", "PATCH"):
            await self.app(scope, receive, send)
            return
        is_upload = scope.get("path", "").startswith(self.prefixes) and scope.get("method") in ("POST", "PUT")
        limit = self.max_bytes if is_upload else self.max_other_bytes
        if limit is None:
            await self.app(scope, receive, send)
            return
        declared = _content_length(scope)
        if declared is not None and declared > limit:
            await _send_413(scope, send, limit)
            return
        seen = 0

        async def counting_receive() -> Message:
            nonlocal seen
            message = await receive()
            if message["type"] == "http.request":
                seen += len(message.get("body", b""))
                if seen > limit:
                    raise UploadTooLarge(limit)
            return message

        await self.app(scope, counting_receive, send)


def _content_length(scope: Scope) -> int | None:
    for key, value in scope.get("headers", []):
        if key == b"content-length":
            try:
                return int(value)
            except ValueError:
                return None
    return None


async def _send_413(scope: Scope, send: Send, limit: int) -> None:
    body = json.dumps(
        {
            "type": TYPE_PREFIX + "upload-too-large",
            "title": "Content Too Large",
            "status": 413,
            "detail": f"request body larger than the limit of {limit} bytes",
            "instance": scope.get("path"),
            "limit_bytes": limit,
        }
    ).encode()
    await send(
        {
            "type": "http.response.start",
            "status": 413,
            "headers": [
                (b"content-type", PROBLEM_MEDIA_TYPE.encode()),
                (b"content-length", str(len(body)).encode()),
                (b"connection", b"close"),
            ],
        }
    )
    await send({"type": "http.response.body", "body": body})

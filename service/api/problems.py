"""RFC 9457 "problem details" for every error the API returns (``application/problem+json``).

The application's errors (:class:`worker.errors.AppError`: the use cases' ``UnknownHand``, ``JobLimitError``,
``JobFinished`` …, and :class:`ProblemError`, the API's own) are mapped here in one handler; other handlers turn
Starlette/FastAPI HTTP errors (404, 405, 413, …), request-validation errors and :class:`sim.errors.InvalidMesh` into
problem bodies.
Problem ``type`` URIs are URNs (``urn:graspset:problem:<slug>``): stable identifiers, not links.
"""

from __future__ import annotations

from http import HTTPStatus
from typing import Any

from fastapi import FastAPI, Request
from fastapi.encoders import jsonable_encoder
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from pydantic import BaseModel, ConfigDict
from starlette.exceptions import HTTPException as StarletteHTTPException

from sim.errors import InvalidMesh
from worker.errors import AppError

PROBLEM_MEDIA_TYPE = "application/problem+json"
TYPE_PREFIX = "urn:graspset:problem:"


class Problem(BaseModel):
    """The RFC 9457 body. Extension members (``defect``, ``errors``, …) are allowed."""

    model_config = ConfigDict(extra="allow")

    type: str = "about:blank"
    title: str
    status: int
    detail: str | None = None
    instance: str | None = None


class ProblemError(AppError):
    """An error that the API itself reports as a problem document (the use cases raise the other
    :class:`worker.errors.AppError` subclasses).

    ``slug`` names the problem type (``invalid-mesh``, ``not-found``, …); ``extra`` holds extension members.
    """

    def __init__(
        self,
        status: int,
        slug: str,
        detail: str,
        *,
        title: str | None = None,
        headers: dict[str, str] | None = None,
        **extra: Any,
    ) -> None:
        super().__init__(detail)
        self.status = status
        self.slug = slug
        self.detail = detail
        self.title = title or HTTPStatus(status).phrase
        self.headers = headers
        self.extra = extra

    def problem_detail(self) -> str:
        return self.detail

    def problem_extra(self) -> dict[str, Any]:
        return self.extra


def problem_response(
    request: Request,
    status: int,
    *,
    title: str | None = None,
    detail: str | None = None,
    type_: str = "about:blank",
    headers: dict[str, str] | None = None,
    **extra: Any,
) -> JSONResponse:
    """Build the ``application/problem+json`` response; ``instance`` is the request path."""
    body: dict[str, Any] = {
        "type": type_,
        "title": title or _phrase(status),
        "status": status,
        "detail": detail,
        "instance": request.url.path,
    }
    body.update(extra)
    return JSONResponse(jsonable_encoder(body), status_code=status, media_type=PROBLEM_MEDIA_TYPE, headers=headers)


def status_slug(status: int) -> str:
    """The problem slug of a bare HTTP error: its reason phrase in kebab case (405 → ``method-not-allowed``)."""
    return _phrase(status).lower().replace("'", "").replace(" ", "-") if status != 500 else "internal-error"


def _phrase(status: int) -> str:
    try:
        return HTTPStatus(status).phrase
    except ValueError:
        return "Error"


async def _app_error_handler(request: Request, exc: Exception) -> JSONResponse:
    """Every :class:`worker.errors.AppError` (and so :class:`ProblemError`): its status, slug, title, detail and
    extension members."""
    assert isinstance(exc, AppError)
    return problem_response(
        request,
        exc.status,
        title=exc.title,
        detail=exc.problem_detail(),
        type_=TYPE_PREFIX + exc.slug,
        headers=getattr(exc, "headers", None),
        **exc.problem_extra(),
    )


async def _http_error_handler(request: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, StarletteHTTPException)
    detail: str | None = exc.detail if isinstance(exc.detail, str) else None
    extra: dict[str, Any] = {} if isinstance(exc.detail, str) or exc.detail is None else {"errors": exc.detail}
    if detail == _phrase(exc.status_code):
        detail = None
    # HTTP errors raised below the routing layer (e.g. the upload limit) may carry a problem slug and extensions.
    slug = getattr(exc, "slug", None)
    extra.update(getattr(exc, "extra", None) or {})
    return problem_response(
        request,
        exc.status_code,
        detail=detail,
        headers=getattr(exc, "headers", None),
        type_=TYPE_PREFIX + (slug or status_slug(exc.status_code)),
        **extra,
    )


async def _validation_error_handler(request: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, RequestValidationError)
    errors = [{"loc": list(e.get("loc", ())), "msg": e.get("msg", ""), "type": e.get("type", "")} for e in exc.errors()]
    summary = "; ".join(f"{'.'.join(str(p) for p in e['loc'])}: {e['msg']}" for e in errors[:5])
    return problem_response(
        request, 422, title="Request validation failed", detail=summary, type_=TYPE_PREFIX + "validation", errors=errors
    )


async def _invalid_mesh_handler(request: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, InvalidMesh)
    status = int(getattr(exc, "http_status", 422))  # 413 when parsing it would need more memory than allowed
    return problem_response(
        request,
        status,
        title="Invalid mesh" if status == 422 else "Mesh too complex",
        detail=exc.message,
        type_=TYPE_PREFIX + "invalid-mesh",
        defect=exc.defect,
    )


async def _unexpected_error_handler(request: Request, exc: Exception) -> JSONResponse:
    """The last resort (Starlette's ServerErrorMiddleware calls it, then logs the exception): a 500 problem that
    names no internals."""
    return problem_response(
        request, 500, detail="an unexpected error occurred; it has been logged", type_=TYPE_PREFIX + "internal-error"
    )


async def _unhandled_error_handler(request: Request, exc: Exception) -> JSONResponse:
    """A bug (any other exception): a 500 problem without internals; the traceback goes to the server log."""
    return problem_response(
        request,
        500,
        detail="an internal error occurred; the server log has the details",
        type_=TYPE_PREFIX + "internal-error",
    )


def install_problem_handlers(app: FastAPI) -> None:
    """Register the handlers so no error leaves the API as anything but problem+json."""
    app.add_exception_handler(Exception, _unexpected_error_handler)
    app.add_exception_handler(AppError, _app_error_handler)
    app.add_exception_handler(Exception, _unhandled_error_handler)
    app.add_exception_handler(StarletteHTTPException, _http_error_handler)
    app.add_exception_handler(RequestValidationError, _validation_error_handler)
    app.add_exception_handler(InvalidMesh, _invalid_mesh_handler)


# For route decorators: `responses=problem_responses(404, 422)` documents the problem bodies in OpenAPI.
def problem_responses(*statuses: int) -> dict[int | str, dict[str, Any]]:
    return {
        s: {"description": _phrase(s), "content": {PROBLEM_MEDIA_TYPE: {"schema": Problem.model_json_schema()}}}
        for s in statuses
    }

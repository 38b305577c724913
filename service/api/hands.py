"""``/v1/hands``: the hands jobs may use — built-in ones and uploaded ones (URDF + hand file + meshes)."""

from __future__ import annotations

from fastapi import APIRouter, Request, Response
from starlette.concurrency import run_in_threadpool
from starlette.datastructures import UploadFile
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.formparsers import MultiPartException

from service.api.deps import DatabaseDep
from service.api.hand_upload import HandLimits, build_bounded, from_parts, from_zip
from service.api.problems import ProblemError, problem_responses
from service.api.schemas import HandPublic, HandsPublic
from service.api.security import ReadAccess, SubmitAccess
from worker.hands import hand_rows, store_package

router = APIRouter(prefix="/v1/hands", tags=["hands"])

_UPLOAD_DOC = {
    "content": {
        "application/zip": {"schema": {"type": "string", "format": "binary"}},
        "multipart/form-data": {
            "schema": {
                "type": "object",
                "properties": {"files": {"type": "array", "items": {"type": "string", "format": "binary"}}},
            }
        },
    },
    "description": "the hand package: a zip, or multipart file parts whose file names are the relative paths "
    "(one *.hand.toml, the URDF it names, the meshes the URDF names)",
}


@router.get("", response_model=HandsPublic, dependencies=[ReadAccess])
def list_hands(db: DatabaseDep) -> HandsPublic:
    """Built-in and uploaded hands with their preshape DOFs (what a grasp's ``joints`` may set)."""
    data = [HandPublic(**row) for row in hand_rows(db)]
    return HandsPublic(data=data, count=len(data))


@router.get("/{hand}", response_model=HandPublic, dependencies=[ReadAccess], responses=problem_responses(404))
def get_hand(hand: str, db: DatabaseDep) -> HandPublic:
    """One hand by name or id (``sha256:<hex>`` for uploaded hands; a unique 12-digit prefix is enough)."""
    digest = hand.removeprefix("sha256:").lower()
    for row in hand_rows(db):
        if row["name"] == hand or (
            row["source"] == "upload" and len(digest) >= 12 and row["id"].removeprefix("sha256:").startswith(digest)
        ):
            return HandPublic(**row)
    raise ProblemError(404, "not-found", f"no hand {hand!r}")


@router.post(
    "",
    status_code=201,
    response_model=HandPublic,
    dependencies=[SubmitAccess],
    openapi_extra={"requestBody": _UPLOAD_DOC},
    responses={
        200: {"description": "the same package was uploaded before: the existing hand", "model": HandPublic},
        **problem_responses(400, 401, 403, 409, 413, 415, 422),
    },
)
async def upload_hand(request: Request, response: Response, db: DatabaseDep) -> HandPublic:
    """Upload a hand: validated by building it once (URDF, hand file, meshes, a DART skeleton), stored by content
    hash. 201 + ``Location`` for a new hand, 200 for a package uploaded before, 409 when another hand has its name,
    413 past a size or file-count limit, 422 problem+json naming the file, element and defect (nothing stored)."""
    settings = request.app.state.settings
    limits = HandLimits(
        max_files=getattr(settings, "max_hand_files", 200),
        max_unpacked_bytes=getattr(settings, "max_hand_unpacked_bytes", 200 << 20),
        max_faces=getattr(settings, "max_faces", 200_000),
        memory_bytes=getattr(settings, "upload_parse_memory_bytes", 1 << 30),
        timeout_s=getattr(settings, "hand_build_timeout_s", 120.0),
    )
    ctype = request.headers.get("content-type", "").split(";")[0].strip().lower()
    if ctype in ("application/zip", "application/x-zip-compressed", "application/octet-stream"):
        files = await run_in_threadpool(from_zip, await request.body(), limits)
    elif ctype == "multipart/form-data":
        try:  # the parser stops at max_files parts while the body streams
            form = await request.form(max_files=limits.max_files, max_fields=20)
        except (MultiPartException, StarletteHTTPException) as e:
            detail = str(getattr(e, "detail", None) or getattr(e, "message", e))
            if "too many files" in detail.lower():
                raise ProblemError(413, "hand-package-too-large", detail) from None
            raise ProblemError(400, "bad-multipart", detail) from None
        parts = []
        for _, value in form.multi_items():
            if isinstance(value, UploadFile):
                parts.append((value.filename or "", await value.read()))
        await form.close()
        files = await run_in_threadpool(from_parts, parts, limits)
    else:
        raise ProblemError(415, "unsupported-media-type", f"send application/zip or multipart/form-data, not {ctype!r}")
    summary = await run_in_threadpool(build_bounded, files, limits)
    row, created = await run_in_threadpool(store_package, db, files, summary)
    response.headers["Location"] = f"/v1/hands/{row.name}"
    if not created:
        response.status_code = 200
    for item in hand_rows(db):
        if item["name"] == row.name:
            return HandPublic(**item)
    raise ProblemError(500, "internal-error", "the stored hand is not listed")  # pragma: no cover

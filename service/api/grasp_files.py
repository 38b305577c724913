"""``/v1/grasp-files``: upload a grasp file (our JSON or ACRONYM HDF5) whose grasps a refinement job scores
(``grasp_file.id`` in the job body), and read its metadata."""

from __future__ import annotations

import functools
from typing import Annotated, Literal

import sqlalchemy as sa
from fastapi import APIRouter, File, Form, Query, Request, Response, UploadFile

from db.models import GraspFile
from service.api.deps import DatabaseDep, IdPath, OffsetQuery, SessionDep
from service.api.problems import ProblemError, problem_responses
from service.api.schemas import GraspFilePublic, GraspFilesPublic, Links
from service.api.security import ReadAccess, SubmitAccess
from service.grasp_files import ingest_grasp_file
from service.grasp_parse import parse_grasp_file_bounded

router = APIRouter(prefix="/v1/grasp-files", tags=["grasp files"])


def grasp_file_public(row: GraspFile) -> GraspFilePublic:
    return GraspFilePublic(
        id=row.id,
        name=row.name,
        format=row.format,
        n_grasps=row.n_grasps,
        size_bytes=row.size_bytes,
        sha256=row.sha256,
        object_scale=row.object_scale,
        object_file=row.object_file,
        gripper_type=row.gripper_type,
        created_at=row.created_at,
        links=Links(self=f"/v1/grasp-files/{row.id}"),
    )


@router.post(
    "",
    status_code=201,
    response_model=GraspFilePublic,
    dependencies=[SubmitAccess],
    responses={
        200: {"description": "the same file was uploaded before: the stored one", "model": GraspFilePublic},
        **problem_responses(401, 403, 413, 422),
    },
)
def create_grasp_file(
    request: Request,
    response: Response,
    db: DatabaseDep,
    file: Annotated[UploadFile, File(description="our JSON grasp file or an ACRONYM-style HDF5 file")],
    format: Annotated[
        Literal["json", "acronym"] | None, Form(description="file format (default: by the HDF5 signature)")
    ] = None,
) -> GraspFilePublic:
    """Upload a grasp file → 201 + ``Location`` (200 with the stored file for the same bytes); a malformed file is a
    422 ``invalid-grasp-file`` naming the defect (nothing is stored); past the upload limit 413. The file is parsed in
    a child process with the upload parser's memory and time limits: a timeout is a 422 ``parse-timeout``, a parse
    past the memory limit (or a parser that dies) a 413 ``invalid-grasp-file`` (``parse-memory-limit``,
    ``parser-died``)."""
    settings = request.app.state.settings
    parse = functools.partial(
        parse_grasp_file_bounded,
        memory_bytes=getattr(settings, "upload_parse_memory_bytes", 1 << 30),
        timeout_s=getattr(settings, "upload_parse_timeout_s", 30.0),
    )
    row, created = ingest_grasp_file(db, file.file.read(), name=file.filename, format=format, parse=parse)
    response.headers["Location"] = f"/v1/grasp-files/{row.id}"
    if not created:
        response.status_code = 200
    return grasp_file_public(row)


@router.get("", response_model=GraspFilesPublic, dependencies=[ReadAccess])
def list_grasp_files(
    session: SessionDep, limit: Annotated[int, Query(ge=1, le=1000)] = 100, offset: OffsetQuery = 0
) -> GraspFilesPublic:
    rows = session.scalars(sa.select(GraspFile).order_by(GraspFile.id.desc()).limit(limit).offset(offset)).all()
    total = session.scalar(sa.select(sa.func.count()).select_from(GraspFile)) or 0
    return GraspFilesPublic(data=[grasp_file_public(r) for r in rows], count=total)


@router.get(
    "/{grasp_file_id}", response_model=GraspFilePublic, dependencies=[ReadAccess], responses=problem_responses(404)
)
def get_grasp_file(grasp_file_id: IdPath, session: SessionDep) -> GraspFilePublic:
    row = session.get(GraspFile, grasp_file_id)
    if row is None:
        raise ProblemError(404, "not-found", f"no grasp file {grasp_file_id}")
    return grasp_file_public(row)

"""``/v1/objects``: mesh upload (multipart), object metadata, the canonical mesh, and the planner query."""

from __future__ import annotations

import base64
import binascii
import functools
import hashlib
import io
import json
import math
from pathlib import Path
from typing import Annotated, Literal

import sqlalchemy as sa
from fastapi import APIRouter, File, Form, Query, Request, Response, UploadFile

from db import queries
from db.models import Hand, Object
from service.api.deps import MAX_DB_INT, DatabaseDep, IdPath, OffsetQuery, SessionDep
from service.api.grasp_views import grasp_public
from service.api.mesh_parse import parse_bounded
from service.api.problems import ProblemError, problem_responses
from service.api.schemas import GraspsPublic, ObjectPublic, ObjectsPublic, PlannerGraspPublic
from service.api.security import ReadAccess, SubmitAccess
from service.ingest import file_type_from_name, ingest_object
from service.views import object_public

router = APIRouter(prefix="/v1/objects", tags=["objects"])

#: Score columns the planner query may order by (descending: higher is better for every measure).
ORDERABLE = tuple(queries.ORDERABLE)


def _get_object(session, object_id: int) -> Object:
    obj = session.get(Object, object_id)
    if obj is None:
        raise ProblemError(404, "not-found", f"no object {object_id}")
    return obj


#: Default ``count_limit`` of the planner query: the count reads at most this many matches + 1. Measured on 10^6
#: rows (benchmarks/results/planner_query.json): a profile-scoped count costs ~0.05 ms per match on SQLite.
PLANNER_COUNT_LIMIT = 1000


@router.post(
    "",
    status_code=201,
    response_model=ObjectPublic,
    dependencies=[SubmitAccess],
    responses={
        200: {
            "description": "the same mesh with the same mass, frictions and units was uploaded before: that object "
            "(any of them different makes a new object, 201)",
            "model": ObjectPublic,
        },
        **problem_responses(401, 403, 413, 422),
    },
)
def create_object(
    request: Request,
    response: Response,
    db: DatabaseDep,
    file: Annotated[UploadFile, File(description="mesh file: STL, OBJ, PLY, OFF, GLB, GLTF (embedded), DAE")],
    units: Annotated[Literal["m", "cm", "mm", "in"], Form(description="unit of the file's coordinates")],
    mass_kg: Annotated[float, Form(gt=0, le=1000, description="object mass, kg")],
    mu_hand: Annotated[
        float,
        Form(
            ge=0,
            le=10,
            description="hand–object Coulomb friction (default 0.5: Kim et "
            "al. 2013, Table II, Pop-Tarts; the mug is 0.47)",
        ),
    ] = 0.5,
    mu_table: Annotated[
        float,
        Form(
            ge=0,
            le=10,
            description="object–table Coulomb friction (default 0.3: Kim "
            "et al. 2013, Table II, Pop-Tarts; the mug is 0.19)",
        ),
    ] = 0.3,
    name: Annotated[str | None, Form(max_length=200)] = None,
    format: Annotated[str | None, Form(description="file type when the file name has no suffix")] = None,
    allow_multiple_bodies: Annotated[
        bool,
        Form(
            description="accept pieces more than 0.5 mm apart as one rigid "
            "object (touching or overlapping pieces always are)"
        ),
    ] = False,
) -> ObjectPublic:
    """Upload a mesh. 201 + ``Location`` for a new object, 200 with the existing object when the same mesh was
    uploaded with the same mass, frictions and units (the same mesh with any of them different is a new object, 201),
    413 past the upload limit, 422 problem+json naming the defect for an invalid mesh (nothing is stored)."""
    file_type = file_type_from_name(file.filename, format)
    data = file.file.read()
    settings = request.app.state.settings
    parse = functools.partial(
        parse_bounded,
        max_faces=getattr(settings, "max_faces", 500_000),
        memory_bytes=getattr(settings, "upload_parse_memory_bytes", 1 << 30),
        timeout_s=getattr(settings, "upload_parse_timeout_s", 30.0),
    )
    result = ingest_object(
        db,
        data,
        file_type=file_type,
        units=units,
        mass_kg=mass_kg,
        mu_hand=mu_hand,
        mu_table=mu_table,
        name=name or Path(file.filename or "object").stem,
        parse=parse,
        allow_multiple_bodies=allow_multiple_bodies,
    )
    response.headers["Location"] = f"/v1/objects/{result.object.id}"
    if not result.created:
        response.status_code = 200
    return object_public(result.object)


@router.get("", response_model=ObjectsPublic, dependencies=[ReadAccess])
def list_objects(
    session: SessionDep, limit: Annotated[int, Query(ge=1, le=1000)] = 100, offset: OffsetQuery = 0
) -> ObjectsPublic:
    rows = session.scalars(sa.select(Object).order_by(Object.id.desc()).limit(limit).offset(offset)).all()
    total = session.scalar(sa.select(sa.func.count()).select_from(Object)) or 0
    return ObjectsPublic(data=[object_public(o) for o in rows], count=total)


@router.get("/{object_id}", response_model=ObjectPublic, dependencies=[ReadAccess], responses=problem_responses(404))
def get_object(object_id: IdPath, session: SessionDep) -> ObjectPublic:
    return object_public(_get_object(session, object_id))


@router.get(
    "/{object_id}/mesh",
    dependencies=[ReadAccess],
    response_class=Response,
    responses={200: {"content": {"application/octet-stream": {}}}, **problem_responses(404)},
)
def get_object_mesh(
    object_id: IdPath, session: SessionDep, format: Annotated[Literal["ply", "stl", "obj", "glb"], Query()] = "ply"
) -> Response:
    """The canonical mesh (metres, object mesh frame); ``format`` converts it on the way out."""
    obj = _get_object(session, object_id)
    data = obj.mesh_bytes
    if format != obj.mesh_format:
        import trimesh

        mesh = trimesh.load_mesh(io.BytesIO(data), file_type=obj.mesh_format, process=False)
        exported = mesh.export(file_type=format)
        data = exported.encode() if isinstance(exported, str) else bytes(exported)
    return Response(
        data,
        media_type="model/gltf-binary" if format == "glb" else "application/octet-stream",
        headers={"Content-Disposition": f'attachment; filename="object-{obj.id}.{format}"'},
    )


@router.get(
    "/{object_id}/grasps", response_model=GraspsPublic, dependencies=[ReadAccess], responses=problem_responses(404, 422)
)
def planner_query(
    object_id: IdPath,
    session: SessionDep,
    hand: Annotated[str, Query(description="hand name, e.g. barrett")],
    min_dbu: Annotated[float | None, Query(ge=0, le=1, description="keep grasps with DbU ≥ this")] = None,
    min_dcu: Annotated[float | None, Query(ge=0, le=1, description="keep grasps with DcU ≥ this")] = None,
    min_success: Annotated[float | None, Query(ge=0, le=1, description="keep grasps with p_success ≥ this")] = None,
    min_success_lo: Annotated[
        float | None, Query(ge=0, le=1, description="keep grasps whose p_success 95 % interval starts at or above this")
    ] = None,
    order_by: Annotated[Literal[ORDERABLE], Query(description="score to order by, best first")] = "dcu",  # type: ignore[valid-type]
    job_id: Annotated[
        str | None,
        Query(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_-]+$", description="only this job's scores"),
    ] = None,
    profile: Annotated[
        Literal["default", "paper"] | None, Query(description="only scores of jobs with this trial-settings profile")
    ] = None,
    settings_hash: Annotated[
        str | None,
        Query(pattern=r"^[0-9a-f]{64}$", description="only scores of jobs with these scoring settings (settings_hash)"),
    ] = None,
    distinct: Annotated[
        bool, Query(description="one row per distinct grasp (its newest score); false: every evaluation")
    ] = True,
    limit: Annotated[int, Query(ge=1, le=10_000)] = 30,
    offset: OffsetQuery = 0,
    cursor: Annotated[str | None, Query(max_length=500, description="next_cursor of the previous page")] = None,
    count_limit: Annotated[
        int,
        Query(
            ge=0,
            le=1_000_000,
            description="count matching rows up to this many (count_is_lower_bound says when more match); bounds "
            "the cost of the count whatever the filters",
        ),
    ] = PLANNER_COUNT_LIMIT,
) -> GraspsPublic:
    """The planner query: the best evaluated grasps of an object for a hand, best first, one row per distinct grasp
    (its newest score over all jobs, or over the jobs of ``profile`` / ``settings_hash``; ``job_id`` takes one
    job's scores), with the provenance of each score. Pages: ``offset`` + ``limit``, or ``cursor``. ``count`` is exact
    up to ``count_limit`` (then ``count_is_lower_bound``)."""
    _get_object(session, object_id)
    hand_row = session.scalars(sa.select(Hand).where(Hand.name == hand)).first()
    if hand_row is None:
        raise ProblemError(422, "unknown-hand", f"no hand named {hand!r}; see GET /v1/hands")
    mins = {
        k: v
        for k, v in (("dbu", min_dbu), ("dcu", min_dcu), ("p_success", min_success), ("p_success_lo", min_success_lo))
        if v is not None
    }
    scope = [object_id, hand, order_by, sorted(mins.items()), job_id, profile, settings_hash, distinct]
    fingerprint = hashlib.sha256(json.dumps(scope).encode()).hexdigest()[:16]
    after = _decode_cursor(cursor, fingerprint) if cursor else None
    if after is not None and offset:
        raise ProblemError(422, "bad-cursor", "give either cursor or offset, not both")
    page = queries.planner_query(
        session,
        object_id,
        hand_row.id,
        order_by=order_by,
        min_scores=mins,
        job_id=job_id,
        profile=profile,
        settings_hash=settings_hash,
        distinct=distinct,
        limit=limit,
        offset=offset,
        after=after,
        count_limit=count_limit,
    )
    data = [_planner_row(c, page.jobs[c.job_id], hand) for c in page.rows]
    next_cursor = None
    if len(page.rows) == limit:
        last = page.rows[-1]
        next_cursor = _encode_cursor(getattr(last, order_by), last.id, fingerprint)
    return GraspsPublic(
        data=data,
        count=page.total,
        count_is_lower_bound=page.total_is_lower_bound,
        limit=limit,
        offset=offset,
        next_cursor=next_cursor,
    )


def _planner_row(c, job, hand: str) -> PlannerGraspPublic:
    return PlannerGraspPublic(
        **grasp_public(c).model_dump(),
        object_id=c.object_id,
        hand=hand,
        grasp_key=c.grasp_key,
        evaluated_at=c.evaluated_at,
        seed=job.seed,
        settings_hash=job.settings_hash,
        profile=job.profile,
        software_versions=job.software_versions,
    )


def _encode_cursor(value: float, candidate_id: int, fingerprint: str) -> str:
    raw = json.dumps({"v": value, "i": candidate_id, "f": fingerprint}, separators=(",", ":")).encode()
    return base64.urlsafe_b64encode(raw).decode().rstrip("=")


def _decode_cursor(cursor: str, fingerprint: str) -> tuple[float, int]:
    """``(order value, candidate id)`` of a cursor made for the same query; 422 ``bad-cursor`` otherwise."""
    try:
        data = json.loads(base64.urlsafe_b64decode(cursor + "=" * (-len(cursor) % 4)))
        value, cid, fp = float(data["v"]), int(data["i"]), str(data["f"])
    except (ValueError, TypeError, KeyError, binascii.Error) as exc:
        raise ProblemError(422, "bad-cursor", "the cursor is not one this API returned") from exc
    if not (math.isfinite(value) and 0 < cid <= MAX_DB_INT):
        raise ProblemError(422, "bad-cursor", "the cursor is not one this API returned")
    if fp != fingerprint:
        raise ProblemError(422, "bad-cursor", "the cursor belongs to a query with other parameters")
    return value, cid

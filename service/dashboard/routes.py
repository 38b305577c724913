"""Dashboard routes: jobs page, job page, 3-D grasp view, object page, live updates and artefact files.

The database is the source of truth (``request.app.state.db``, a :class:`db.session.Database`); the executor status
comes from ``request.app.state.executor`` / settings (:mod:`worker.status`); pictures made by the worker are read from
the shared data dir (:mod:`worker.artefacts`). Nothing here imports ``sim``.
"""

from __future__ import annotations

import asyncio
import io
import json
import time
from collections.abc import AsyncIterator
from pathlib import Path
from typing import Any

from fastapi import APIRouter, Depends, Request
from fastapi.responses import HTMLResponse, JSONResponse, RedirectResponse, Response
from fastapi.sse import EventSourceResponse, ServerSentEvent
from fastapi.templating import Jinja2Templates
from starlette.concurrency import run_in_threadpool

from db.models import Job, Object
from service.api.deps import IdPath, JobIdPath, RankPath
from service.explain import explain_job
from service.views import job_rows
from worker import commands
from worker.artefacts import available_ranks, data_dir_of, read_artefact, read_render_record
from worker.errors import NotFound
from worker.status import ExecutorStatus, executor_status

from . import STATIC_URL, auth, views
from .svg import funnel_svg, scatter_svg

TEMPLATES = Jinja2Templates(directory=str(Path(__file__).resolve().parent / "templates"))
TEMPLATES.env.globals["static_url"] = STATIC_URL

#: How often the live stream re-reads the jobs (s), how long one stream lasts before the browser reconnects (s).
SSE_PERIOD_S = 1.0
SSE_MAX_AGE_S = 600.0
SSE_PING_S = 10.0  # an unchanged stream still sends a "ping" event this often
#: For this long after a job finished, a job page without pictures waits for the worker to render them (s).
ARTEFACT_WAIT_S = 300.0


class DashboardAuthRequired(Exception):
    """Raised by the guard when the API has keys and the caller sent none that is known."""

    def __init__(self, html: bool) -> None:
        self.html = html


def _guard(request: Request) -> None:
    sc = auth.scope(request)
    if sc is None:
        accept = request.headers.get("accept", "")
        raise DashboardAuthRequired(html="text/html" in accept)
    request.state.dashboard_scope = sc


def auth_required_handler(request: Request, exc: Exception) -> Response:
    assert isinstance(exc, DashboardAuthRequired)
    if exc.html:
        return RedirectResponse(auth.login_url(request), status_code=303)
    return Response(
        "an API key is needed (X-API-Key header or the dashboard login)\n",
        status_code=401,
        media_type="text/plain",
        headers={"WWW-Authenticate": "APIKey"},
    )


def _cancel_mode(request: Request) -> str:
    if not auth.keys_enabled(request):
        return "api"
    return "dashboard" if getattr(request.state, "dashboard_scope", None) == "submit" else "none"


def _render(request: Request, name: str, ctx: dict[str, Any], status_code: int = 200) -> HTMLResponse:
    ctx = {**ctx, "auth_enabled": auth.keys_enabled(request), "cancel_mode": _cancel_mode(request)}
    return TEMPLATES.TemplateResponse(request, name, ctx, status_code=status_code)


router = APIRouter(include_in_schema=False, dependencies=[Depends(_guard)])
public_router = APIRouter(include_in_schema=False)


def _db(request: Request):
    return request.app.state.db


def _settings(request: Request):
    return getattr(request.app.state, "settings", None)


def _executor_status(request: Request) -> ExecutorStatus:
    try:
        return executor_status(_settings(request), getattr(request.app.state, "executor", None))
    except Exception as exc:  # noqa: BLE001 - the status line must never break a page
        return ExecutorStatus("unknown", None, None, f"status unavailable: {type(exc).__name__}")


def _data_dir(request: Request) -> Path | None:
    try:
        return data_dir_of(_settings(request))
    except ValueError:
        return None


def _not_found(request: Request, message: str) -> HTMLResponse:
    return _render(request, "not_found.html", {"message": message}, status_code=404)


# ------------------------------------------------------------------------------------------------ jobs page
def _jobs_payload(request: Request, job_id: str | None, html: bool) -> dict[str, Any]:
    with _db(request).session() as s:
        if job_id:
            jobs = [views.job_summary(r.job, r.object_name, r.hand_name) for r in job_rows(s, job_id=job_id)]
        else:
            jobs = views.list_jobs(s)
    ex = _executor_status(request)
    payload: dict[str, Any] = {"jobs": jobs, "executor": ex.to_json(), "time": time.time()}
    if html:
        macros: Any = TEMPLATES.env.get_template("_macros.html").module  # the template's macros as attributes
        if job_id:
            if jobs:
                j = jobs[0]
                payload["progress_html"] = str(macros.progress(j)) + (
                    f'<p class="small">trials {j["trials_done"]} / {j["trials_planned"]} · {j["trials_per_s_text"]} '
                    f"trials/s · ETA {j['eta_text']}</p>"
                )
        else:
            payload["rows_html"] = str(macros.job_rows(jobs, _cancel_mode(request)))
            payload["executor_html"] = str(macros.executor_box(ex))
    return payload


@router.get("/", response_class=HTMLResponse)
@router.get("/dashboard", response_class=HTMLResponse)
def jobs_page(request: Request) -> HTMLResponse:
    with _db(request).session() as s:
        jobs = views.list_jobs(s)
    return _render(request, "jobs.html", {"jobs": jobs, "executor": _executor_status(request)})


@router.get("/dashboard/api/jobs")
def jobs_json(request: Request, job: str | None = None, html: bool = False) -> JSONResponse:
    """The jobs (or one job) as the live view sees them — the polling fallback of the event stream."""
    return JSONResponse(_jobs_payload(request, job, html))


@router.get("/dashboard/events", response_class=EventSourceResponse)
async def job_events(
    request: Request, job: str | None = None, max_events: int | None = None
) -> AsyncIterator[ServerSentEvent]:
    """Server-Sent Events: a snapshot whenever the jobs change (checked every second), server-rendered rows included;
    a ``ping`` event after ``SSE_PING_S`` without change.

    ``max_events`` ends the stream after that many events of either kind (tests); otherwise it ends after
    ``SSE_MAX_AGE_S`` and the browser's EventSource reconnects by itself.
    """
    started = time.monotonic()
    sent, last = 0, None
    seq = 0
    last_sent = started
    while time.monotonic() - started < SSE_MAX_AGE_S:
        if await request.is_disconnected():
            break
        payload = await run_in_threadpool(_jobs_payload, request, job, True)
        key = json.dumps({k: v for k, v in payload.items() if k != "time"}, sort_keys=True, default=str)
        if key != last:
            last = key
            seq += 1
            yield ServerSentEvent(data=payload, id=str(seq), retry=2000)
            sent += 1
            last_sent = time.monotonic()
            if max_events is not None and sent >= max_events:
                break
        elif time.monotonic() - last_sent > SSE_PING_S:
            # Nothing changed: a named "ping" event tells the page the stream is alive (no fallback to polling).
            yield ServerSentEvent(event="ping", data={"time": payload["time"]})
            last_sent = time.monotonic()
            sent += 1
            if max_events is not None and sent >= max_events:
                break
        await asyncio.sleep(SSE_PERIOD_S)


# ------------------------------------------------------------------------------------------------- job page
def _flatten(d: Any, prefix: str = "") -> list[tuple[str, str]]:
    if isinstance(d, dict):
        out: list[tuple[str, str]] = []
        for k in d:
            out += _flatten(d[k], f"{prefix}.{k}" if prefix else str(k))
        return out
    return [(prefix, json.dumps(d) if isinstance(d, (list, bool)) or d is None else str(d))]


@router.get("/dashboard/jobs/{job_id}", response_class=HTMLResponse)
def job_page(request: Request, job_id: JobIdPath) -> HTMLResponse:
    with _db(request).session() as s:
        rows = job_rows(s, job_id=job_id)
        if not rows:
            return _not_found(request, f"There is no job {job_id}.")
        job = rows[0].job
        summary = views.job_summary(job, rows[0].object_name, rows[0].hand_name)
        grasp_set, members = views.grasp_set_rows(s, job_id)
        points = views.scatter_points(s, job_id, {m["index"]: m["rank"] for m in members})
        stages, note = views.funnel(job)
        failure_counts, failures = views.candidate_failures(s, job_id)
        mean_wall = views.mean_candidate_wall_s(s, job_id)
        explanation = explain_job(s, job)
        chunk_errors = views.chunk_errors(s, job_id)
    data_dir = _data_dir(request)
    glb_ranks = available_ranks(data_dir, job_id, "glb") if data_dir and members else set()
    png_ranks = available_ranks(data_dir, job_id, "png") if data_dir and members else set()
    render = read_render_record(data_dir, job_id) if data_dir and members and not glb_ranks else None
    error = job.error if isinstance(job.error, dict) else ({"title": str(job.error)} if job.error else None)
    extra = {k: v for k, v in (error or {}).items() if k not in ("title", "detail", "type", "status")}
    ctx = {
        "job": summary,
        "settings_rows": _flatten(job.settings or {}),
        "seed": job.seed,
        "n_chunks": job.n_chunks,
        "chunk_size": job.chunk_size,
        "executor_name": job.executor,
        "mean_candidate_s": "–" if mean_wall is None else f"{mean_wall:.2f} s",
        "funnel_svg": funnel_svg(stages, note=note),
        "scatter_svg": scatter_svg(points),
        "n_points": len(points),
        "grasp_set": grasp_set,
        "members": members,
        "glb_ranks": glb_ranks,
        "png_ranks": png_ranks,
        "first_glb_rank": min(glb_ranks) if glb_ranks else None,
        "render_error": (render or {}).get("error") if (render or {}).get("status") == "failed" else None,
        "artefacts_pending": bool(members)
        and not glb_ranks
        and render is None
        and summary["status"] == "succeeded"
        and job.finished_at is not None
        and views.seconds_since(job.finished_at) < ARTEFACT_WAIT_S,
        "failure_counts": failure_counts,
        "failures": failures,
        "chunk_errors": chunk_errors,
        "job_error": error,
        "job_error_extra": json.dumps(extra, indent=2) if extra else None,
        "explanation": explanation,
    }
    return _render(request, "job.html", ctx)


@router.get("/dashboard/jobs/{job_id}/grasps/{rank}", response_class=HTMLResponse)
def grasp_page(request: Request, job_id: JobIdPath, rank: RankPath) -> HTMLResponse:
    with _db(request).session() as s:
        job = s.get(Job, job_id)
        if job is None:
            return _not_found(request, f"There is no job {job_id}.")
        summary = views.job_summary(job, None, None)
        _gs, members = views.grasp_set_rows(s, job_id)
    member = next((m for m in members if m["rank"] == rank), None)
    if member is None:
        return _not_found(request, f"Job {job_id} has no grasp of rank {rank}.")
    data_dir = _data_dir(request)
    has_glb = data_dir is not None and rank in available_ranks(data_dir, job_id, "glb")
    return _render(request, "grasp_view.html", {"job": summary, "member": member, "has_glb": has_glb})


@router.get("/dashboard/jobs/{job_id}/candidates.csv")
def candidates_csv(request: Request, job_id: JobIdPath) -> Response:
    """Every candidate of the job with all eight methods' scores (one row per candidate index)."""
    with _db(request).session() as s:
        if s.get(Job, job_id) is None:
            return _not_found(request, f"There is no job {job_id}.")
        text = views.candidates_csv(s, job_id)
    return Response(
        text,
        media_type="text/csv",
        headers={"Content-Disposition": f'attachment; filename="candidates-{job_id}.csv"'},
    )


@router.get("/dashboard/artefacts/{job_id}/{rank}.{kind}")
def artefact(request: Request, job_id: JobIdPath, rank: RankPath, kind: str) -> Response:
    """A grasp's GLB scene or PNG thumbnail, as the worker stored it; 404 (plain text) if it was never made."""
    data_dir = _data_dir(request)
    data = read_artefact(data_dir, job_id, rank, kind) if data_dir else None
    if data is None:
        return Response(f"no {kind} stored for job {job_id} rank {rank}\n", status_code=404, media_type="text/plain")
    media = {"glb": "model/gltf-binary", "png": "image/png"}[kind]
    return Response(data, media_type=media, headers={"Cache-Control": "max-age=3600"})


# ---------------------------------------------------------------------------------------------- object page
def _fmt_vec(v: Any, scale: float = 1.0, digits: int = 4) -> str:
    if v is None:
        return "–"
    try:
        flat = [float(x) * scale for x in (v if not isinstance(v[0], (list, tuple)) else [y for r in v for y in r])]
    except (TypeError, IndexError, ValueError):
        return str(v)
    return "[" + ", ".join(f"{x:.{digits}g}" for x in flat) + "]"


@router.get("/dashboard/objects/{object_id}", response_class=HTMLResponse)
def object_page(request: Request, object_id: IdPath) -> HTMLResponse:
    with _db(request).session() as s:
        obj = s.get(Object, object_id)
        if obj is None:
            return _not_found(request, f"There is no object {object_id}.")
        grasp_sets = views.object_grasp_sets(s, object_id)
        jobs = views.object_jobs(s, object_id)
    info = obj.info or {}
    pieces = info.get("n_collision_pieces", info.get("collision_pieces", info.get("n_pieces")))
    props = [
        ("name", obj.name),
        ("sha256", obj.sha256[:16] + "…"),
        ("uploaded units", obj.units_in),
        ("vertices / faces", f"{obj.n_vertices} / {obj.n_faces}"),
        ("mass", f"{obj.mass_kg:.4g} kg"),
        ("volume", "–" if obj.volume_m3 is None else f"{obj.volume_m3 * 1e6:.4g} cm³ ({obj.volume_m3:.4g} m³)"),
        ("extents", _fmt_vec(obj.extents_m, 1000.0) + " mm"),
        ("centre of mass (mesh frame)", _fmt_vec(obj.com_m, 1000.0) + " mm"),
        ("inertia about COM", _fmt_vec(obj.inertia_kgm2) + " kg·m²"),
        ("friction hand–object / object–table", f"{obj.mu_hand:g} / {obj.mu_table:g}"),
        ("resting pose rule", obj.rest),
        ("resting pose T_world_obj", _fmt_vec(obj.T_world_obj)),
        ("convex", "–" if obj.is_convex is None else ("yes" if obj.is_convex else "no")),
        ("decomposition pieces", "–" if pieces is None else (pieces if not isinstance(pieces, list) else len(pieces))),
    ]
    props += [
        (f"info: {k}", v)
        for k, v in info.items()
        if k not in ("n_collision_pieces", "collision_pieces", "n_pieces") and not isinstance(v, (dict, list))
    ]
    view = {"id": obj.id, "name": obj.name}
    return _render(request, "object.html", {"obj": view, "props": props, "grasp_sets": grasp_sets, "jobs": jobs})


_MESH_GLB_CACHE: dict[tuple[str, tuple | None], bytes] = {}
_MESH_GLB_CACHE_SIZE = 32


def _mesh_glb(sha256: str, mesh_format: str, mesh_bytes: bytes, T_world_obj: tuple | None) -> bytes:
    """The canonical mesh (metres) moved to its resting pose, as a one-node GLB; cached by content hash."""
    key = (sha256, T_world_obj)
    if key in _MESH_GLB_CACHE:
        return _MESH_GLB_CACHE[key]
    import numpy as np
    import trimesh

    mesh = trimesh.load_mesh(io.BytesIO(mesh_bytes), file_type=mesh_format)
    if T_world_obj is not None:
        mesh.apply_transform(np.asarray(T_world_obj, float).reshape(4, 4))
    mesh.visual = trimesh.visual.TextureVisuals(
        material=trimesh.visual.material.PBRMaterial(
            baseColorFactor=[200 / 255, 170 / 255, 120 / 255, 1.0], metallicFactor=0.1, roughnessFactor=0.8
        )
    )
    scene = trimesh.Scene()
    scene.add_geometry(mesh, node_name="object", geom_name="object")
    data = scene.export(file_type="glb")
    if len(_MESH_GLB_CACHE) >= _MESH_GLB_CACHE_SIZE:
        _MESH_GLB_CACHE.pop(next(iter(_MESH_GLB_CACHE)))
    _MESH_GLB_CACHE[key] = data
    return data


@router.get("/dashboard/objects/{object_id}/mesh.glb")
def object_mesh_glb(request: Request, object_id: IdPath) -> Response:
    """The stored canonical mesh (metres) at its resting pose, as GLB for the viewer."""
    with _db(request).session() as s:
        obj = s.get(Object, object_id)
        if obj is None:
            return Response("no such object\n", status_code=404, media_type="text/plain")
        T = tuple(v for row in obj.T_world_obj for v in row) if obj.T_world_obj else None
        data = _mesh_glb(obj.sha256, obj.mesh_format, bytes(obj.mesh_bytes), T)
    return Response(data, media_type="model/gltf-binary", headers={"Cache-Control": "max-age=3600"})


# ------------------------------------------------------------------------------------------- keys and cancel
@router.post("/dashboard/jobs/{job_id}/cancel")
def cancel_from_dashboard(request: Request, job_id: JobIdPath) -> JSONResponse:
    """Cancel for a dashboard session when the API has keys: needs a submit key and the dashboard's header."""
    if request.headers.get(auth.CSRF_HEADER) is None:
        return JSONResponse({"detail": f"missing {auth.CSRF_HEADER} header"}, status_code=403)
    if getattr(request.state, "dashboard_scope", None) != "submit":
        return JSONResponse({"detail": "this key may read but not cancel"}, status_code=403)
    try:
        job = commands.cancel(_db(request), getattr(request.app.state, "executor", None), job_id)
    except NotFound:
        return JSONResponse({"detail": f"no job {job_id}"}, status_code=404)
    return JSONResponse({"id": job_id, "status": getattr(job.status, "value", job.status)})


def _safe_next(target: str | None) -> str:
    return target if target and target.startswith("/") and not target.startswith("//") else "/dashboard"


@public_router.get("/dashboard/login", response_class=HTMLResponse)
def login_form(request: Request, next: str | None = None) -> HTMLResponse:
    return _render(request, "login.html", {"next": _safe_next(next), "error": None})


@public_router.post("/dashboard/login")
async def login(request: Request) -> Response:
    form = await request.form()
    key, target = str(form.get("key") or ""), _safe_next(str(form.get("next") or ""))
    keys = getattr(request.app.state, "api_keys", None)
    if keys is None or not keys.enabled:
        return RedirectResponse(target, status_code=303)
    if not key or keys.scope_of(key) is None:
        return _render(request, "login.html", {"next": target, "error": "That key is not known."}, status_code=401)
    from service.api.web_security import request_is_https

    settings = request.app.state.settings
    token = request.app.state.sessions.issue(key)
    secure = getattr(settings, "cookie_secure", None)
    if secure is None:
        secure = request_is_https(request, getattr(settings, "trusted_proxies", ()) or ())
    resp = RedirectResponse(target, status_code=303)
    resp.set_cookie(
        auth.COOKIE,
        token,
        httponly=True,
        samesite="strict",
        secure=bool(secure),
        path="/",
        max_age=int(request.app.state.sessions.ttl_s),
    )
    return resp


@public_router.get("/dashboard/logout")
def logout() -> Response:
    resp = RedirectResponse("/dashboard/login", status_code=303)
    resp.delete_cookie(auth.COOKIE, path="/")
    return resp

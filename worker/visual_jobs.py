"""Render the dashboard's pictures of a finished job's grasp set (runs in the worker: needs ``sim``/dartpy).

For every member (up to ``max_members``) it writes a GLB — the object at rest on the table with the hand at the
pre-grasp and at the final configuration of the nominal (unperturbed) trial — and a PNG thumbnail, under the shared
data dir (:mod:`worker.artefacts`). The final configuration comes from the candidate's stored grasp record
(:mod:`sim.grasp_record`, written at evaluation time). Only candidates evaluated before records existed are
re-simulated: the nominal trial has no random input, so ``sim.trial.run_trial`` with the job's trial settings
reproduces it. Re-simulation stops after ``resim_budget_s`` of wall time; later members then show the pre-grasp only.
The hand is drawn with its visual meshes decimated per link (:mod:`sim.visual_meshes`, cached on disk by content, so
only a host's first picture of a hand pays the ~0.2–0.3 s of decimation); physics keeps the collision geometry.
"""

from __future__ import annotations

import logging
import time
from typing import Any

import numpy as np
import sqlalchemy as sa

from db import queries
from db.models import GraspSet, Hand, Job, Object
from db.session import Database

from .artefacts import data_dir_of, write_artefact
from .hands import job_hand
from .settings import Settings
from .sim_inputs import load_object_model, trial_settings

log = logging.getLogger(__name__)


def final_configuration(obj, hand, grasp, job_settings: dict[str, Any]) -> tuple[np.ndarray, dict[str, float]] | None:
    """``(T_obj_hand, joints)`` after lift and hold in the nominal trial, or None if it was infeasible/diverged."""
    from sim.geometry import invert
    from sim.trial import run_trial

    result = run_trial(obj, hand, grasp, trial_settings(job_settings or {}))
    if result.infeasible or result.diverged:
        return None
    return invert(np.asarray(result.object_pose_in_hand_final, float)), dict(result.final_joints)


def recorded_final_configuration(
    record: dict[str, Any] | None,
) -> tuple[bool, tuple[np.ndarray, dict[str, float]] | None]:
    """``(found, final)`` from a stored grasp record: ``found`` is False when there is no record to read (re-simulate
    instead); ``final`` is ``(T_obj_hand, joints)`` of the nominal trial's end, or None when the record says it has no
    end state (infeasible, diverged, or no dynamic trial ran)."""
    if not record or "nominal" not in record:
        return False, None
    nominal = record["nominal"]
    if not nominal or nominal.get("hand_pose_final") is None:
        return True, None
    return True, (np.asarray(nominal["hand_pose_final"]["matrix"], float), dict(nominal["final_joints"] or {}))


def render_grasp_set_artefacts(
    job_id: str,
    db: Database,
    settings: Settings,
    *,
    max_members: int = 30,
    resimulate: bool = True,
    resim_budget_s: float = 120.0,
    thumbnail_px: int = 200,
) -> int:
    """Write GLB + PNG for the grasp set of ``job_id``; returns how many members were rendered (0 if no set)."""
    from sim.engine import KinematicScene
    from sim.grasp import Grasp
    from sim.visual import grasp_artefacts

    with db.session() as s:
        job = s.get(Job, job_id)
        gs = s.scalars(sa.select(GraspSet).where(GraspSet.job_id == job_id)).first()
        if job is None or gs is None:
            return 0
        obj_row, hand_row = s.get_one(Object, job.object_id), s.get_one(Hand, job.hand_id)
        members = [
            (rank, c.pose, c.joints, c.record) for rank, c in queries.grasp_set_members(s, gs.id, limit=max_members)
        ]
        job_settings = dict(job.settings or {})
    if not members:
        return 0
    obj = load_object_model(obj_row, settings)
    hand = job_hand(db, hand_row.name, settings.cache_dir)
    scene = KinematicScene(obj, hand)
    data_dir = data_dir_of(settings)
    t0 = time.monotonic()
    n = 0
    for rank, pose, joints, record in members:
        grasp = Grasp(pose=np.asarray(pose, float), joints=joints or {})
        found, final = recorded_final_configuration(record)
        if not found and resimulate and time.monotonic() - t0 < resim_budget_s:
            try:
                final = final_configuration(obj, hand, grasp, job_settings)
            except Exception:  # noqa: BLE001 - a picture without the final pose is still useful
                log.exception("re-simulating the nominal trial of job %s rank %s failed", job_id, rank)
        art = grasp_artefacts(
            obj,
            hand,
            grasp,
            final_T_obj_hand=None if final is None else final[0],
            final_joints=None if final is None else final[1],
            thumbnail_px=thumbnail_px,
            kinematic_scene=scene,
        )
        write_artefact(data_dir, job_id, rank, "glb", art.glb)
        write_artefact(data_dir, job_id, rank, "png", art.png)
        n += 1
    log.info("rendered %d grasp pictures of job %s in %.1f s", n, job_id, time.monotonic() - t0)
    return n


def render_job(job_id: str, database_url: str | None = None) -> dict[str, Any]:
    """The job's render step, queued by the executor after finalize (the job is already ``succeeded``): the pictures
    of :func:`render_grasp_set_artefacts`. Never raises: a failure is logged and recorded with the count in
    ``render.json`` beside the pictures (:func:`worker.artefacts.read_render_record`), so it never fails the job.
    Returns that record."""
    from .artefacts import write_render_record
    from .runtime import get_database
    from .settings import get_settings

    settings = get_settings()
    t0 = time.monotonic()
    record: dict[str, Any] = {"status": "succeeded", "rendered": 0, "error": None}
    try:
        record["rendered"] = render_grasp_set_artefacts(
            job_id, get_database(database_url or settings.database_url), settings
        )
    except Exception as exc:  # noqa: BLE001 - pictures are optional; the job keeps its status
        log.exception("rendering the pictures of job %s failed", job_id)
        record.update(status="failed", error=f"{type(exc).__name__}: {exc}"[:500])
    record["seconds"] = round(time.monotonic() - t0, 3)
    try:
        write_render_record(data_dir_of(settings), job_id, record)
    except (OSError, ValueError):
        log.exception("could not record the render outcome of job %s", job_id)
    return record

"""Render the dashboard's pictures of a finished job's grasp set (runs in the worker: needs ``sim``/dartpy).

For every member (up to ``max_members``) it writes a GLB — the object at rest on the table with the hand at the
pre-grasp and at the final configuration of the nominal (unperturbed) trial — and a PNG thumbnail, under the shared
data dir (:mod:`worker.artefacts`). The final configuration is re-simulated: the nominal trial has no random input,
so ``sim.trial.run_trial`` with the job's trial settings reproduces it (the DB stores scores, not final poses).
Re-simulation stops after ``resim_budget_s`` of wall time; later members then show the pre-grasp only.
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
        members = [(rank, c.pose, c.joints) for rank, c in queries.grasp_set_members(s, gs.id, limit=max_members)]
        job_settings = dict(job.settings or {})
    if not members:
        return 0
    obj = load_object_model(obj_row, settings)
    hand = job_hand(db, hand_row.name, settings.cache_dir)
    scene = KinematicScene(obj, hand)
    data_dir = data_dir_of(settings)
    t0 = time.monotonic()
    n = 0
    for rank, pose, joints in members:
        grasp = Grasp(pose=np.asarray(pose, float), joints=joints or {})
        final = None
        if resimulate and time.monotonic() - t0 < resim_budget_s:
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

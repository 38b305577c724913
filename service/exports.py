"""A stored grasp set in a file format (``GET /v1/grasp-sets/{id}?format=…`` and ``graspset export``): the rows are
read here, the layouts are written by :mod:`sim.grasp_export` (pure writers) and, for ``json`` / ``csv``, by the API's
own views. Grasps evaluated before grasp records existed get a record rebuilt from their pose and preshape (no final
joints: those come only from the trial)."""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

import numpy as np
import sqlalchemy as sa
from sqlalchemy.orm import Session

from db import queries
from db.models import GraspSet, Hand, Job, Object
from service import views
from service.api.grasp_views import grasps_csv
from worker.defaults import EXPORT_FORMATS
from worker.errors import NotFound

#: The media type and file suffix of each of :data:`worker.defaults.EXPORT_FORMATS`.
FORMATS: dict[str, tuple[str, str]] = {
    "json": ("application/json", "json"),
    "csv": ("text/csv", "csv"),
    "acronym": ("application/x-hdf5", "h5"),
    "graspgen": ("application/json", "graspgen.json"),
    "moveit": ("application/json", "moveit.json"),
}


@dataclass(frozen=True)
class Exported:
    """A rendered export: the bytes, their media type and a file name."""

    content: bytes
    media_type: str
    filename: str


def _approach_distance(job_settings: dict[str, Any]) -> tuple[float, float]:
    from worker.spec import JobSettings

    ts = JobSettings.from_stored(job_settings or {}).trial_settings()
    return ts.approach_distance_m, ts.lift_height_m


def export_set(session: Session, grasp_set_id: int):
    """The :class:`sim.grasp_export.ExportSet` of a stored grasp set (rank order); raises :class:`NotFound`."""
    from sim.grasp import Grasp
    from sim.grasp_export import ExportGrasp, ExportSet
    from sim.grasp_record import grasp_record
    from sim.hands import get_hand

    found = session.execute(
        sa.select(GraspSet, Hand.name, Object, Job.settings)
        .join(Hand, Hand.id == GraspSet.hand_id)
        .join(Object, Object.id == GraspSet.object_id)
        .join(Job, Job.id == GraspSet.job_id)
        .where(GraspSet.id == grasp_set_id)
    ).first()
    if found is None:
        raise NotFound(f"no grasp set {grasp_set_id}")
    gs, hand_name, obj, job_settings = found
    members = queries.grasp_set_members(session, gs.id)
    grasps = []
    for rank, c in members:
        record = c.record
        if record is None:  # evaluated before records: the geometric part from the row
            approach_m, lift_m = _approach_distance(job_settings)
            record = grasp_record(
                get_hand(hand_name),
                Grasp(pose=np.asarray(c.pose, float), joints=c.joints or {}),
                mesh=None,
                T_world_obj=np.eye(4) if obj.T_world_obj is None else np.asarray(obj.T_world_obj, float),
                approach_distance_m=approach_m,
                lift_height_m=lift_m,
            )
        scores = {k: getattr(c, k) for k in ("db", "dc", "dbu", "dbu_se", "dcu", "dcu_se", "p_success")}
        scores.update(p_success_lo=c.p_success_lo, p_success_hi=c.p_success_hi, trials_run=c.trials_run)
        grasps.append(
            ExportGrasp(
                rank=rank,
                candidate_index=c.index,
                pose=np.asarray(c.pose, float),
                joints=c.joints or {},
                scores=scores,
                record=record,
            )
        )
    return ExportSet(
        grasp_set_id=gs.id,
        job_id=gs.job_id,
        hand=hand_name,
        object_name=obj.name,
        object_file=f"{obj.name}.{obj.mesh_format}",
        object_mass_kg=obj.mass_kg,
        grasps=grasps,
        object_mu_hand=obj.mu_hand,
        object_com_m=obj.com_m,
        object_inertia_kgm2=obj.inertia_kgm2,
        object_volume_m3=obj.volume_m3,
    )


def export_grasp_set(session: Session, grasp_set_id: int, fmt: str) -> Exported:
    """Grasp set ``grasp_set_id`` as ``fmt`` (one of :data:`EXPORT_FORMATS`); raises :class:`NotFound`."""
    if fmt not in FORMATS:
        raise ValueError(f"unknown export format {fmt!r} ({' | '.join(EXPORT_FORMATS)})")
    media_type, suffix = FORMATS[fmt]
    filename = f"grasp-set-{grasp_set_id}.{suffix}"
    if fmt in ("json", "csv"):
        public = views.grasp_set_public(session, grasp_set_id)
        body = grasps_csv(public.grasps) if fmt == "csv" else public.model_dump_json()
        return Exported(body.encode(), media_type, filename)
    from sim import grasp_export

    export = export_set(session, grasp_set_id)
    if fmt == "acronym":
        return Exported(grasp_export.acronym_bytes(export), media_type, filename)
    if fmt == "graspgen":
        return Exported(json.dumps(grasp_export.graspgen_dict(export)).encode(), media_type, filename)
    pre = [dict((g.record or {}).get("pre_grasp_joints") or {}) for g in export.grasps]
    return Exported(json.dumps(grasp_export.moveit_grasps(export, pre)).encode(), media_type, filename)

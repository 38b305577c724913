"""Job row → ``sim`` inputs: the object model of an ``objects`` row and the settings objects of a stored job body.

Used by the job steps (:mod:`worker.jobs`) and the picture step (:mod:`worker.visual_jobs`); neither imports the
other. The object model is cached per process (a process serves one object most of the time; RQ forks a fresh
work-horse per chunk anyway) and its convex decomposition on local disk in ``settings.cache_dir``.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

from db.models import Object

from .settings import Settings
from .spec import JobSettings

if TYPE_CHECKING:
    from sim.evaluation import EvaluationPolicy
    from sim.objects import ObjectModel
    from sim.trial_settings import TrialSettings

_object_cache: dict[tuple[Any, ...], ObjectModel] = {}


def load_object_model(row: Object, settings: Settings) -> ObjectModel:
    """The ``sim.objects.ObjectModel`` of an object row, rebuilt from the stored canonical mesh (metres)."""
    from sim.objects import load_mesh, prepare_object

    # Keyed by everything the model is built from: another database (or a re-stored row) with the same id and mesh
    # but another mass or friction must not get a stale model.
    key = (row.id, row.sha256, row.mass_kg, row.mu_hand, row.mu_table, row.rest, row.name)
    model = _object_cache.get(key)
    if model is None:
        # validated at ingest (with the uploader's allow_multiple_bodies choice): accept what was stored
        mesh = load_mesh(row.mesh_bytes, file_type=row.mesh_format, units="m", allow_multiple_bodies=True)
        model = prepare_object(
            mesh,
            mass_kg=row.mass_kg,
            mu_hand=row.mu_hand,
            mu_table=row.mu_table,
            rest=row.rest,
            cache_dir=settings.cache_dir,
            name=row.name,
        )
        _object_cache.clear()
        _object_cache[key] = model
    return model


def trial_settings(stored: Mapping[str, Any]) -> TrialSettings:
    """The dynamic-trial settings of a stored job body (its profile with its ``trial`` overrides)."""
    return JobSettings.from_stored(stored).trial_settings()


def evaluation_policy(stored: Mapping[str, Any], keep_trials: bool) -> EvaluationPolicy:
    """The evaluation policy (samples, pose errors in SI, early termination) of a stored job body."""
    return JobSettings.from_stored(stored).evaluation_policy(keep_trials)

"""The executable records a worker stores with a candidate's scores (:mod:`sim.grasp_record`), built from the trials
the evaluation just ran: the candidate's record from its nominal trial and, with the job setting
``records.per_trial``, one record per trial (index 0 = nominal, 1…N perturbed) for the trial rows."""

from __future__ import annotations

from typing import Any

import numpy as np

from sim.grasp import Grasp
from sim.grasp_record import grasp_record, trial_record
from sim.uncertainty import perturbation_matrix


def executable_records(
    obj: Any, hand: Any, grasp: Grasp, trial_settings: Any, scores: Any, *, per_trial: bool = False
) -> tuple[dict[str, Any], dict[int, dict[str, Any]]]:
    """``(candidate record, {trial index: trial record})`` of one evaluated candidate. ``scores`` is its
    ``sim.methods.MethodScores``; without a dynamic trial (the pre-filter stopped it) the record has no nominal
    outcome and there are no trial records. Trial records need the evaluation to have kept its trials."""
    gs = getattr(scores, "grasp_score", None)
    nominal = None if gs is None else gs.nominal
    record = grasp_record(
        hand,
        grasp,
        mesh=obj.mesh,
        T_world_obj=obj.T_world_obj,
        approach_distance_m=trial_settings.approach_distance_m,
        lift_height_m=trial_settings.lift_height_m,
        nominal=nominal,
    )
    trials: dict[int, dict[str, Any]] = {}
    if per_trial and gs is not None:
        trials[0] = trial_record(hand, grasp, None, nominal)
        com = np.asarray(obj.com, float)
        for t in gs.trials:
            if t.result is not None:
                delta = perturbation_matrix(t.translation_m, t.rotvec_rad, com)
                trials[int(t.index)] = trial_record(hand, grasp, delta, t.result)
    return record, trials

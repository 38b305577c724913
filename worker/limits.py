"""Upper bounds on what one job may ask for, checked at submit time (API → 422) and again when a worker plans it.

``sim.trial_settings.TrialSettings`` checks that each trial parameter is *physically meaningful*; this module checks
that it is *affordable*: every duration, speed and count has a ceiling, a trial's simulated time and step count are
bounded, and a job's total trial budget ``n_candidates × (1 + n_samples)`` is at most
``settings.max_trials_per_job``. The selection rule is parsed and every measure it names must be a stored score
column, so a bad rule fails at submit, not after the whole compute.

Bounds are data (:data:`TRIAL_BOUNDS`, :data:`SAMPLER_BOUNDS`), SI units like the settings they bound. The job-level
ceilings are settings (``GRASPSET_MAX_TRIALS_PER_JOB``, ``GRASPSET_MAX_TRIAL_SIM_S``, ``GRASPSET_MAX_TRIAL_STEPS``).
Imports only pure-Python ``sim`` modules (lazily), so the API can use it without dartpy.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from . import defaults
from .errors import JobLimitError

__all__ = ["JobLimitError", "check_job", "check_sampler", "check_selection", "check_trial", "trial_duration_s"]

#: (low, high) inclusive bounds of TrialSettings fields (None = no bound on that side). Units as in TrialSettings.
TRIAL_BOUNDS: dict[str, tuple[float | None, float | None]] = {
    "dt": (1e-5, 0.01),  # s
    "control_every": (1, 1000),  # steps
    "v0": (1e-4, 100.0),  # rad/s or m/s
    "tau_m": (1e-4, 1e4),  # N·m or N
    "squeeze_fraction": (0.0, 1.0),
    "hold_torque_factor": (0.0, 100.0),
    "backdrive_speed": (0.0, 10.0),
    "coupling_gain": (0.0, 1e4),  # 1/s
    "breakaway_torque": (0.0, 1e4),
    "breakaway_hold_s": (0.0, 5.0),  # s
    "close_timeout_s": (1e-3, 30.0),  # s
    "stall_speed": (0.0, 10.0),
    "stall_time_s": (0.0, 5.0),  # s
    "settle_s": (0.0, 5.0),  # s
    "lift_height_m": (0.0, 1.0),  # m
    "lift_speed_m_s": (1e-3, 10.0),  # m/s: slower lifts cost long simulated times
    "lift_accel_m_s2": (1e-2, 1000.0),  # m/s²
    "hold_s": (0.0, 10.0),  # s
    "mu_hand": (0.0, 10.0),
    "mu_table": (0.0, 10.0),
    "approach_distance_m": (0.0, 0.5),  # m: retreat of the guarded approach
    "approach_speed_m_s": (1e-3, 1.0),  # m/s: slower approaches cost long simulated times
    "approach_max_force_n": (1e-2, 1000.0),  # N
    "approach_guard_s": (0.0, 1.0),  # s
    "approach_step_m": (1e-4, 0.1),  # m: finer sweep steps mean more collision checks
    "max_object_speed_m_s": (1e-3, 100.0),
    "max_object_distance_m": (1e-3, 10.0),
    "max_penetration_m": (1e-5, 1.0),
    "c_limit_m": (1e-4, 1.0),
    "c_limit_rad": (1e-4, math.pi),
    "contact_window_s": (0.0, 1.0),
    "support_tol_m": (0.0, 0.1),
    "piece_tol_m": (0.0, 0.1),
}

#: Bounds of SamplerSettings fields: scalars (low, high); sequences by their maximum length.
SAMPLER_BOUNDS: dict[str, tuple[float | None, float | None]] = {
    "grid_spacing_m": (1e-3, 1.0),  # m: a finer grid multiplies the rays cast
    "box_padding_m": (0.0, 0.5),
    "approach_step_m": (1e-4, 0.5),
    "approach_fine_iterations": (0, 50),
    # fields of the antipodal sampler (sim.sampler.SamplerSettings); bounds apply when the field is given
    "surface_rays": (0, 100_000),
    "topup_surface_rays": (0, 100_000),
    "antipodal_approaches": (1, 64),
    "antipodal_max_points": (1, 200_000),
    "dedup_position_m": (0.0, 0.1),
    "dedup_angle_rad": (0.0, math.pi),
}
SAMPLER_MAX_LENGTHS = {"standoffs_m": 32, "rolls_rad": 64, "preshapes": 64, "faces": 6}
MAX_TARGET_JOINTS = 64


def _number(value: Any) -> float | None:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    return float(value)


def _check_bounds(
    group: str,
    values: Mapping[str, Any],
    bounds: Mapping[str, tuple[float | None, float | None]],
    errors: list[dict[str, Any]],
) -> None:
    for name, (lo, hi) in bounds.items():
        if name not in values or values[name] is None:
            continue
        x = _number(values[name])
        if x is None:
            errors.append({"loc": [group, name], "msg": "must be a number"})
            continue
        if not math.isfinite(x) or (lo is not None and x < lo) or (hi is not None and x > hi):
            errors.append({"loc": [group, name], "msg": f"must be in [{lo:g}, {hi:g}], got {values[name]!r}"})


def trial_duration_s(trial: Mapping[str, Any]) -> float:
    """Upper estimate of one dynamic trial's simulated time (s): closing timeout + settle + lift + hold."""
    from sim.trial_settings import TrialSettings

    d = TrialSettings()

    def get(name: str) -> float:
        value = trial.get(name)
        return float(value if value is not None else getattr(d, name))

    height, speed, accel = get("lift_height_m"), get("lift_speed_m_s"), get("lift_accel_m_s2")
    lift = height / speed + speed / accel if speed > 0 and accel > 0 else math.inf
    return get("close_timeout_s") + get("settle_s") + lift + get("hold_s")


def check_trial(trial: Mapping[str, Any], settings: Any) -> list[dict[str, Any]]:
    errors: list[dict[str, Any]] = []
    _check_bounds("trial", trial, TRIAL_BOUNDS, errors)
    targets = trial.get("target_joints") or ()
    if isinstance(targets, (list, tuple)) and len(targets) > MAX_TARGET_JOINTS:
        errors.append({"loc": ["trial", "target_joints"], "msg": f"at most {MAX_TARGET_JOINTS} targets"})
    if errors:
        return errors
    from sim.trial_settings import TrialSettings

    try:
        ts = TrialSettings(**dict(trial))
    except Exception as exc:  # unknown field, wrong type, sim's own checks
        return [{"loc": ["trial"], "msg": f"{type(exc).__name__}: {exc}"}]
    sim_s = trial_duration_s(trial)
    if sim_s > settings.max_trial_sim_s:
        errors.append(
            {
                "loc": ["trial"],
                "msg": f"one trial would simulate up to {sim_s:.3g} s; the limit is "
                f"{settings.max_trial_sim_s:g} s (GRASPSET_MAX_TRIAL_SIM_S)",
            }
        )
    steps = sim_s / ts.dt
    if steps > settings.max_trial_steps:
        errors.append(
            {
                "loc": ["trial", "dt"],
                "msg": f"one trial would take up to {steps:.3g} steps of {ts.dt:g} s; "
                f"the limit is {settings.max_trial_steps} "
                "(GRASPSET_MAX_TRIAL_STEPS)",
            }
        )
    return errors


def check_sampler(sampler: Mapping[str, Any]) -> list[dict[str, Any]]:
    errors: list[dict[str, Any]] = []
    _check_bounds("sampler", sampler, SAMPLER_BOUNDS, errors)
    for name, n in SAMPLER_MAX_LENGTHS.items():
        value = sampler.get(name)
        if isinstance(value, (list, tuple)) and len(value) > n:
            errors.append({"loc": ["sampler", name], "msg": f"at most {n} entries"})
    if errors:
        return errors
    from sim.sampler import SamplerSettings

    try:
        SamplerSettings(**dict(sampler))
    except Exception as exc:
        errors.append({"loc": ["sampler"], "msg": f"{type(exc).__name__}: {exc}"})
    return errors


def selection_measures() -> tuple[str, ...]:
    """The score columns a selection rule may name (what finalize hands the rule)."""
    from db.queries import ORDERABLE

    return tuple(ORDERABLE)


def check_selection(selection: Mapping[str, Any]) -> list[dict[str, Any]]:
    rule = selection.get("rule", defaults.SELECTION_RULE)
    from sim.selection import SelectionRule

    try:
        parsed = SelectionRule.parse(rule, top_n=int(selection.get("top_n", defaults.TOP_N)))
    except Exception as exc:
        return [{"loc": ["selection", "rule"], "msg": f"invalid selection rule: {exc}"}]
    known = set(selection_measures())
    used = [k.measure for k in parsed.keys] + [f.measure for f in parsed.filters]
    unknown = sorted({m for m in used if m.lower() not in known})
    if unknown:
        return [
            {
                "loc": ["selection", "rule"],
                "msg": f"unknown measure(s) {', '.join(unknown)}; expected one of {', '.join(sorted(known))}",
            }
        ]
    return []


def check_job(job_settings: Mapping[str, Any], settings: Any) -> None:
    """Raise :class:`JobLimitError` listing every limit ``job_settings`` (the stored JSON shape) breaks."""
    errors: list[dict[str, Any]] = []
    sampling = job_settings.get("sampling") or {}
    unc = job_settings.get("uncertainty") or {}
    n = int(sampling.get("n_candidates", defaults.N_CANDIDATES))
    samples = int(unc.get("n_samples", defaults.N_SAMPLES))
    trials = n * (1 + samples)
    if trials > settings.max_trials_per_job:
        errors.append(
            {
                "loc": ["sampling", "n_candidates"],
                "msg": f"{n} candidates × (1 + {samples} samples) = {trials} trials; the limit per job is "
                f"{settings.max_trials_per_job} (GRASPSET_MAX_TRIALS_PER_JOB)",
            }
        )
    errors += check_trial(job_settings.get("trial") or {}, settings)
    errors += check_sampler(job_settings.get("sampler") or {})
    errors += check_selection(job_settings.get("selection") or {})
    if errors:
        raise JobLimitError(errors)

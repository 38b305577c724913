"""The eight grasp-evaluation methods of the seed's Section V-A, per candidate, in one result.

- **Sa**: static (kinematic) closing on the fixed object + Measure A (Ferrari–Canny ε) — "the existing method".
- **SaU**: the mean of Sa over perturbed relative poses (Section III-C).
- **Pre-filter** (``policy.prefilter``, on by default; not in the seed): before any method runs, a kinematic
  closing must touch the object with two opposing fingers (or a finger and the palm,
  :func:`sim.static_grasp.prefilter`); a candidate that fails is ``stopped_early = "prefilter"`` with no scores.
- **Da / Db / Dc**: Measures A / B / C of the nominal (unperturbed) dynamic trial (Section III-A); Da is ε of the
  trial's final contacts (after lift and hold, object mesh frame).
- **DaU / DbU / DcU**: their means over the perturbed dynamic trials that ran (early termination, Section VI,
  may stop after the nominal trial or after the first ``stage2_samples``).

Standard errors are s/√n (ddof = 1) over the perturbed trials. A failed trial (diverged, dropped object) scores 0
on every measure. An infeasible perturbed trial (its retreat pose already collides; for the static closing:
``start_in_collision``) is left out of DaU, DbU, DcU and SaU unless ``policy.infeasible_as_failure`` counts it as 0,
the same rule for every U method; ``p_success`` (with its Wilson 95 % interval) and ``n_infeasible`` come from the
dynamic evaluation. The dynamic part is :func:`sim.evaluation.evaluate_grasp` with the caller's
generator, so Db/DbU/Dc/DcU are the numbers ``graspset score`` gives for the same generator. SaU uses the dynamic
trials' perturbations and draws the rest from the same generator afterwards (after the dynamic trials).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .errors import InvalidSettings
from .evaluation import STOP_PREFILTER, EvaluationPolicy, GraspScore, evaluate_grasp
from .grasp import Grasp
from .static_grasp import StaticSettings, close_static, prefilter, static_epsilon
from .stats import mean_se
from .uncertainty import perturbation_matrix, sample_perturbation
from .wrench import DEFAULT_CONE_EDGES, characteristic_length, ferrari_canny

ALL_METHODS: frozenset[str] = frozenset({"sa", "sau", "da", "dau", "db", "dbu", "dc", "dcu"})
#: Grasp-set jobs compute everything but SaU by default (it is cheap to add: static trials are milliseconds).
DEFAULT_METHODS: frozenset[str] = ALL_METHODS - {"sau"}
DYNAMIC_METHODS: frozenset[str] = frozenset({"da", "dau", "db", "dbu", "dc", "dcu"})
METHOD_ORDER: tuple[str, ...] = ("sa", "sau", "da", "dau", "db", "dbu", "dc", "dcu")


def parse_methods(value: str | frozenset[str] | set[str] | list[str]) -> frozenset[str]:
    """Method names from ``"all"``, ``"default"``, a comma-separated string or a collection (any case)."""
    if isinstance(value, str):
        v = value.strip().lower()
        if v == "all":
            return ALL_METHODS
        if v == "default":
            return DEFAULT_METHODS
        names = {p.strip() for p in v.split(",") if p.strip()}
    else:
        names = {str(p).strip().lower() for p in value}
    unknown = names - ALL_METHODS
    if unknown or not names:
        raise InvalidSettings(
            f"unknown methods {sorted(unknown)}; choose from {', '.join(METHOD_ORDER)}, 'all', 'default'"
        )
    return frozenset(names)


@dataclass
class MethodScores:
    """All eight methods of one candidate (None: not computed, or no trial to average)."""

    sa: float | None = None
    sau: float | None = None
    da: float | None = None
    dau: float | None = None
    db: float | None = None
    dbu: float | None = None
    dc: float | None = None
    dcu: float | None = None
    sau_se: float | None = None
    dau_se: float | None = None
    dbu_se: float | None = None
    dcu_se: float | None = None
    trials_run: int = 0  # dynamic trials, including the nominal one
    static_trials: int = 0  # static closings (1 for Sa + the SaU ones)
    stopped_early: str | None = None  # None | "prefilter" | the GraspScore values (sim.evaluation STOP_*)
    prefilter: dict | None = None  # the static pre-filter's verdict (sim.static_grasp.PrefilterResult JSON)
    p_success: float | None = None  # share of counted perturbed dynamic trials that held (B > 0)
    p_success_ci95: tuple[float, float] | None = None  # its Wilson 95 % interval
    n_infeasible: int = 0  # perturbed dynamic trials whose retreat pose collided
    infeasible_share: float | None = None
    static_start_in_collision: bool | None = None
    trials: list[dict] = field(default_factory=list)
    methods: frozenset[str] = DEFAULT_METHODS
    wall_time_s: float = 0.0
    grasp_score: GraspScore | None = field(default=None, repr=False)

    def to_json(self) -> dict:
        out: dict[str, Any] = {k: getattr(self, k) for k in METHOD_ORDER}
        out.update({k: getattr(self, k) for k in ("sau_se", "dau_se", "dbu_se", "dcu_se")})
        out.update(
            p_success=self.p_success,
            p_success_ci95=list(self.p_success_ci95) if self.p_success_ci95 is not None else None,
            n_infeasible=self.n_infeasible,
            infeasible_share=self.infeasible_share,
        )
        out.update(
            trials_run=self.trials_run,
            static_trials=self.static_trials,
            stopped_early=self.stopped_early,
            static_start_in_collision=self.static_start_in_collision,
            prefilter=self.prefilter,
            methods=[m for m in METHOD_ORDER if m in self.methods],
            trials=list(self.trials),
            wall_time_s=self.wall_time_s,
        )
        return out


def evaluate_candidate(
    obj,
    hand,
    grasp: Grasp,
    *,
    settings,
    policy: EvaluationPolicy,
    rng: np.random.Generator,
    methods: frozenset[str] = DEFAULT_METHODS,
    should_stop: Callable[[], bool] | None = None,
    scene=None,
    static: StaticSettings | None = None,
    trial_fn: Callable[..., Any] | None = None,
) -> MethodScores:
    """Compute ``methods`` for one candidate (see the module docstring).

    ``settings`` is a :class:`sim.trial_settings.TrialSettings`; ``scene`` a reusable :class:`sim.engine.KinematicScene`
    for ``obj`` + ``hand`` (built when a static method is asked for and none is given); ``static`` the kinematic closing
    settings (default: no break-away, the dynamic trial's approach distance and step). ``should_stop`` is passed to the
    dynamic evaluation (raises ``EvaluationCanceled``). ``trial_fn`` replaces :func:`sim.trial.run_trial` (tests)."""
    t0 = time.perf_counter()
    methods = parse_methods(methods)
    scores = MethodScores(methods=methods)
    mu = settings.mu_hand if getattr(settings, "mu_hand", None) is not None else obj.mu_hand
    L = characteristic_length(obj.mesh.vertices, obj.com)
    if static is None:
        static = StaticSettings(
            approach_distance_m=settings.approach_distance_m, approach_step_m=settings.approach_step_m
        )
    n_edges = static.n_edges if static is not None else DEFAULT_CONE_EDGES

    if policy.prefilter:
        # Stage 0 (before the seed's early termination): a kinematic closing on the fixed object, milliseconds.
        if scene is None:
            from .engine import KinematicScene

            scene = KinematicScene(obj, hand)
        verdict = prefilter(scene, hand, grasp, static)
        scores.prefilter = verdict.to_json()
        if not verdict.passed:
            scores.stopped_early = STOP_PREFILTER
            scores.wall_time_s = time.perf_counter() - t0
            return scores

    eps_by_trial: dict[int, float] = {}
    infeasible_by_trial: dict[int, bool] = {}

    def on_trial(i: int, result: Any) -> None:
        infeasible_by_trial[i] = bool(result.infeasible)
        if {"da", "dau"} & methods:
            failed = result.diverged is not None or result.infeasible
            eps_by_trial[i] = 0.0 if failed else ferrari_canny(result.final_contacts, mu, L, n_edges, center=obj.com)

    gs: GraspScore | None = None
    if methods & DYNAMIC_METHODS:
        gs = evaluate_grasp(
            obj,
            hand,
            grasp,
            settings=settings,
            policy=policy,
            rng=rng,
            should_stop=should_stop,
            on_trial=on_trial,
            trial_fn=trial_fn,
        )
        scores.grasp_score = gs
        scores.trials_run = gs.trials_run
        scores.stopped_early = gs.stopped_early
        scores.p_success, scores.p_success_ci95 = gs.p_success, gs.p_success_ci95
        scores.n_infeasible, scores.infeasible_share = gs.n_infeasible, gs.infeasible_share
        if "db" in methods:
            scores.db = gs.db
        if "dc" in methods:
            scores.dc = gs.dc
        if "dbu" in methods:
            scores.dbu, scores.dbu_se = gs.dbu, gs.dbu_se
        if "dcu" in methods:
            scores.dcu, scores.dcu_se = gs.dcu, gs.dcu_se
        if "da" in methods:
            scores.da = eps_by_trial.get(0, 0.0)
        if "dau" in methods:
            perturbed = [
                eps_by_trial[i]
                for i in sorted(eps_by_trial)
                if i >= 1 and (policy.infeasible_as_failure or not infeasible_by_trial.get(i, False))
            ]
            scores.dau, scores.dau_se = mean_se(perturbed)
        scores.trials = [
            {
                "index": t.index,
                "b": t.measure_b,
                "c": t.measure_c,
                "a": eps_by_trial.get(t.index),
                "diverged": t.diverged,
                "infeasible": t.infeasible,
                "translation_m": [float(x) for x in t.translation_m],
                "rotvec_rad": [float(x) for x in t.rotvec_rad],
            }
            for t in gs.trials
        ]

    if {"sa", "sau"} & methods:
        if scene is None:
            from .engine import KinematicScene

            scene = KinematicScene(obj, hand)
        nominal = close_static(scene, hand, grasp, static)
        scores.static_trials = 1
        scores.static_start_in_collision = nominal.start_in_collision
        if "sa" in methods:
            scores.sa = static_epsilon(obj, nominal, n_edges, L)
        if "sau" in methods:
            deltas = [perturbation_matrix(t.translation_m, t.rotvec_rad, obj.com) for t in (gs.trials if gs else [])]
            while len(deltas) < policy.n_samples:
                deltas.append(sample_perturbation(rng, policy.e_p_m, policy.e_r_rad, obj.com))
            closed = [close_static(scene, hand, grasp, static, perturbation=d) for d in deltas[: policy.n_samples]]
            values = [
                static_epsilon(obj, r, n_edges, L)
                for r in closed
                if policy.infeasible_as_failure or not r.start_in_collision
            ]
            scores.static_trials += len(closed)
            scores.sau, scores.sau_se = mean_se(values)
    scores.wall_time_s = time.perf_counter() - t0
    return scores

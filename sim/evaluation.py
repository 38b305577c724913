"""Monte Carlo grasp evaluation under pose uncertainty with the seed's early termination (Sections III-C and VI).

For one grasp: a nominal (unperturbed) dynamic trial, then up to ``n_samples`` trials from perturbed relative poses
(:mod:`sim.uncertainty`). DbU / DcU are the means of Measure B / C over the perturbed trials, with standard errors
s/sqrt(n) (s = sample standard deviation, ddof = 1), and the success probability p = the share of the counted
perturbed trials that held the object (B > 0) with its Wilson 95 % interval (:func:`sim.stats.wilson_interval`;
issue 8). Early termination (seed Section VI): stop when the nominal
trial fails, or when the mean B of the first ``stage2_samples`` perturbed trials is below ``stage2_threshold``.

Sequential stopping with error control (issue 13; :mod:`sim.stopping`): ``stopping="sprt"`` or ``"beta"`` replaces
the seed's stage-2 check (``stopping="seed"``) by a decision "p ≥ p*" made after every perturbed trial (SPRT is the
default, measured in benchmarks/results/stopping_rules_*_n100.json) —
Wald's SPRT with an indifference band ``p* ± sprt_delta`` and error rates α, β, or a Beta-posterior rule — so a
candidate stops as soon as it is shown bad (``"sprt_reject"`` / ``"beta_reject"``) or good (``"sprt_accept"`` /
``"beta_accept"``, unless ``stop_on_accept=False``), and runs to ``n_samples`` when undecided. The nominal-trial stop
and the pre-filter stay as they are for every rule; ``early_termination=False`` turns all stopping off.

Infeasible trials (the retreat pose of the approach already collides, :mod:`sim.trial`): a perturbed one is left
out of the means and of the stage-2 mean by default (``infeasible_as_failure=False``) and counted in
``n_infeasible`` / ``infeasible_share``; if none of the first ``stage2_samples`` is feasible, stage 2 stops. An
infeasible *nominal* trial means the planned grasp itself cannot be approached: with early termination the
candidate stops at once as ``"infeasible"`` (Db = Dc = 0, no U scores), like a failed nominal trial; without it, the
perturbed trials run as usual and Db = Dc = 0.

Determinism: all randomness comes from the generator passed in (use :func:`candidate_rng`), drawn in trial order, so
the same inputs give bit-identical scores regardless of chunking, retries or worker.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .errors import InvalidSettings, SimError
from .stats import mean_se, wilson_interval
from .stopping import (
    ACCEPT,
    REJECT,
    RULE_BETA,
    RULE_SEED,
    RULE_SPRT,
    STOPPING_RULES,
    beta_decision,
    check_error_rates,
    check_prior,
    sprt_decision,
    sprt_hypotheses,
)
from .uncertainty import E_P_DEFAULT_M, E_R_DEFAULT_RAD, perturbation_matrix, sample_error

#: Stages at which an evaluation can stop before ``n_samples`` perturbed trials.
STOP_NOMINAL = "nominal"  # the nominal trial failed (B < nominal_min_b)
STOP_STAGE2 = "stage2"  # mean B of the first stage2_samples perturbed trials < stage2_threshold
STOP_PREFILTER = (
    "prefilter"  # the static pre-filter found no two opposing fingers touching (sim.static_grasp.prefilter)
)
STOP_INFEASIBLE = "infeasible"  # the nominal retreat pose (approach start) collides with the object or table
# Sequential rules (policy.stopping "sprt" / "beta"): the decision "p ≥ p*" was made before n_samples trials.
STOP_SPRT_REJECT = "sprt_reject"  # SPRT log-likelihood ratio ≤ log(β/(1−α)): H0 (p ≤ p* − δ) accepted: dropped
STOP_SPRT_ACCEPT = "sprt_accept"  # SPRT log-likelihood ratio ≥ log((1−β)/α): H1 (p ≥ p* + δ) accepted: kept
STOP_BETA_REJECT = "beta_reject"  # P(p ≥ p* | data) ≤ β under the Beta prior: candidate dropped
STOP_BETA_ACCEPT = "beta_accept"  # P(p ≥ p* | data) ≥ 1 − α: enough trials
#: The ``stopped_early`` values that mean "judged not good enough" (a drop); "prefilter" is set by sim.methods.
#: None (ran all n_samples) and the two "*_accept" values mean the candidate was kept with the trials it ran.
DROP_REASONS: frozenset[str] = frozenset(
    {STOP_NOMINAL, STOP_STAGE2, STOP_PREFILTER, STOP_INFEASIBLE, STOP_SPRT_REJECT, STOP_BETA_REJECT}
)
_SEQUENTIAL_STOPS = {
    (RULE_SPRT, ACCEPT): STOP_SPRT_ACCEPT,
    (RULE_SPRT, REJECT): STOP_SPRT_REJECT,
    (RULE_BETA, ACCEPT): STOP_BETA_ACCEPT,
    (RULE_BETA, REJECT): STOP_BETA_REJECT,
}


@dataclass(frozen=True)
class EvaluationPolicy:
    """How many trials to run for a grasp. Defaults: seed Sections III-C (N = 100, 5 mm / 5°) and VI (10, 0.9).

    ``stopping`` chooses what follows the nominal-trial stop (see :mod:`sim.stopping`):

    - ``"seed"`` (default): the seed's stage-2 check — stop if the mean B of the first ``stage2_samples`` counted
      perturbed trials is below ``stage2_threshold``.
    - ``"sprt"``: after every perturbed trial, Wald's SPRT on the held/dropped outcomes (success = B > 0) of
      H0: p = ``p_star − sprt_delta`` against H1: p = ``p_star + sprt_delta``. ``alpha`` ≈ the probability of
      accepting a candidate whose p is at most p* − δ (keeping a bad one), ``beta`` ≈ that of rejecting one whose p is
      at least p* + δ (dropping a good one).
    - ``"beta"``: after every perturbed trial, the Beta(``prior_a``, ``prior_b``) posterior of p; accept when
      P(p ≥ p* | data) ≥ 1 − ``alpha``, reject when it is ≤ ``beta`` (posterior error probabilities).

    p, p*, δ, α, β are probabilities (dimensionless, in (0, 1)). The sequential rules decide only once at least one
    perturbed trial is counted, never at trial ``n_samples`` itself (that is the cap: the candidate simply ran all
    N), and only with ``early_termination`` on. ``stop_on_accept=False`` lets an accepted candidate run on to
    ``n_samples`` (its DbU/DcU then come from all N; only a reject stops early). The sequential parameters are
    validated whatever ``stopping`` is (the SPRT band only when ``stopping == "sprt"``).
    """

    n_samples: int = 100  # perturbed trials when nothing stops early
    e_p_m: float = E_P_DEFAULT_M  # expectation of the half-normal position error, m
    e_r_rad: float = E_R_DEFAULT_RAD  # expectation of the half-normal rotation error, rad
    early_termination: bool = True
    nominal_min_b: float = 0.5  # the nominal trial "fails" if its B is below this (i.e. B = 0)
    stage2_samples: int = 10  # perturbed trials after which the stage-2 check runs
    stage2_threshold: float = 0.9  # stop if the mean B of those trials is below this
    prefilter: bool = True  # a static closing must touch with two opposing fingers before any dynamic trial runs
    keep_trials: bool = True  # keep per-trial records (and their TrialResults) in the GraspScore
    # An infeasible perturbed trial (its retreat pose already collides, so a robot could not even start the approach;
    # sim.trial) is left out of the means and the stage-2 check (False, the default since issue 8; it is still
    # counted in n_infeasible and reported as a share), or counts as a failure, B = C = 0 (True: the rule before).
    infeasible_as_failure: bool = False
    stopping: str = RULE_SPRT  # "sprt" | "seed" | "beta" (sim.stopping.STOPPING_RULES)
    p_star: float = 0.9  # the success probability a good candidate must reach (seed footnote 10: > 90 %)
    alpha: float = 0.05  # sequential rules: error rate of accepting a bad candidate (SPRT) / posterior P(p < p*)
    beta: float = 0.05  # sequential rules: error rate of rejecting a good candidate (SPRT) / posterior P(p ≥ p*)
    sprt_delta: float = 0.05  # SPRT indifference half-width: H0 p = p* − δ, H1 p = p* + δ
    prior_a: float = 1.0  # Beta rule: prior Beta(prior_a, prior_b) on p (1, 1: uniform)
    prior_b: float = 1.0
    stop_on_accept: bool = True  # sequential rules: stop as soon as the candidate is shown good (False: run on to N)

    def __post_init__(self) -> None:
        if int(self.n_samples) != self.n_samples or self.n_samples < 0:
            raise InvalidSettings(f"n_samples must be an integer ≥ 0, not {self.n_samples}")
        if int(self.stage2_samples) != self.stage2_samples or self.stage2_samples < 1:
            raise InvalidSettings(f"stage2_samples must be an integer ≥ 1, not {self.stage2_samples}")
        for name in ("e_p_m", "e_r_rad"):
            v = getattr(self, name)
            if not math.isfinite(v) or v < 0:
                raise InvalidSettings(f"{name} must be finite and ≥ 0, not {v}")
        for name in ("nominal_min_b", "stage2_threshold"):
            v = getattr(self, name)
            if not math.isfinite(v) or not 0.0 <= v <= 1.0:
                raise InvalidSettings(f"{name} must be in [0, 1], not {v}")
        if self.stopping not in STOPPING_RULES:
            raise InvalidSettings(f"stopping must be one of {', '.join(STOPPING_RULES)}, not {self.stopping!r}")
        if not (isinstance(self.p_star, (int, float)) and math.isfinite(self.p_star) and 0.0 < self.p_star < 1.0):
            raise InvalidSettings(f"p_star must be a probability in (0, 1), not {self.p_star!r}")
        check_error_rates(self.alpha, self.beta)
        check_prior(self.prior_a, self.prior_b)
        if not (isinstance(self.sprt_delta, (int, float)) and math.isfinite(self.sprt_delta) and self.sprt_delta > 0):
            raise InvalidSettings(f"sprt_delta must be finite and > 0, not {self.sprt_delta!r}")
        if self.stopping == RULE_SPRT:
            sprt_hypotheses(self.p_star, self.sprt_delta)

    def sequential_decision(self, successes: int, n: int) -> tuple[str | None, float | None]:
        """``(ACCEPT | REJECT | None, statistic)`` of the sequential rule after ``successes`` held of ``n`` counted
        perturbed trials: the SPRT's log-likelihood ratio or the Beta rule's P(p ≥ p* | data); ``(None, None)`` for
        the seed's rule."""
        if self.stopping == RULE_SPRT:
            p0, p1 = sprt_hypotheses(self.p_star, self.sprt_delta)
            return sprt_decision(successes, n, p0=p0, p1=p1, alpha=self.alpha, beta=self.beta)
        if self.stopping == RULE_BETA:
            return beta_decision(
                successes,
                n,
                p_star=self.p_star,
                alpha=self.alpha,
                beta=self.beta,
                prior_a=self.prior_a,
                prior_b=self.prior_b,
            )
        return None, None


@dataclass(frozen=True)
class TrialRecord:
    """One perturbed trial: its index (1…N), the pose error that made it, and its measures."""

    index: int
    translation_m: np.ndarray  # (3,) object mesh frame
    rotvec_rad: np.ndarray  # (3,) rotation vector about the COM, object mesh frame
    measure_b: float
    measure_c: float
    measure_c_max: float
    diverged: str | None
    infeasible: bool
    result: Any = field(default=None, repr=False)  # the full TrialResult

    def to_json(self) -> dict:
        return {
            "index": self.index,
            "translation_m": [float(x) for x in self.translation_m],
            "rotvec_rad": [float(x) for x in self.rotvec_rad],
            "measure_b": self.measure_b,
            "measure_c": self.measure_c,
            "measure_c_max": self.measure_c_max,
            "diverged": self.diverged,
            "infeasible": self.infeasible,
        }


@dataclass
class GraspScore:
    """The scores of one grasp. ``dbu``/``dcu`` and their SEs are None when no perturbed trial ran (an SE also
    when fewer than 2 ran)."""

    db: float  # nominal trial Measure B
    dc: float  # nominal trial Measure C (final-pose variant)
    dbu: float | None  # mean Measure B over the perturbed trials run
    dbu_se: float | None
    dcu: float | None  # mean Measure C (final) over the perturbed trials run
    dcu_se: float | None
    dcu_max: float | None  # mean Measure C (max-deviation variant)
    dcu_max_se: float | None
    trials_run: int  # including the nominal trial
    # None (ran n_samples, or early termination off) | "nominal" | "stage2" | "infeasible" | "sprt_reject" |
    # "sprt_accept" | "beta_reject" | "beta_accept" (the STOP_* constants; trials_run says when it stopped)
    stopped_early: str | None
    nominal: Any  # TrialResult of the nominal trial
    trials: list[TrialRecord] = field(default_factory=list)
    n_infeasible: int = 0  # perturbed trials whose retreat pose collided (never simulated)
    n_diverged: int = 0  # perturbed trials that diverged
    n_held: int = 0  # counted perturbed trials that held the object (B > 0)
    n_counted: int = 0  # perturbed trials in the means (all run, less the infeasible ones unless they count)
    stopping: str = RULE_SEED  # the policy's stopping rule
    # The sequential rule's statistic after the last counted perturbed trial (SPRT: log-likelihood ratio; Beta:
    # P(p ≥ p* | data)); None for the seed's rule or when no perturbed trial was counted.
    stop_statistic: float | None = None

    @property
    def p_success(self) -> float | None:
        """Share of the counted perturbed trials that held the object (B > 0); None if none was counted."""
        return self.n_held / self.n_counted if self.n_counted else None

    @property
    def p_success_ci95(self) -> tuple[float, float] | None:
        """Wilson 95 % interval ``(low, high)`` of :attr:`p_success` (None if no trial was counted)."""
        return wilson_interval(self.n_held, self.n_counted) if self.n_counted else None

    @property
    def perturbed_run(self) -> int:
        return self.trials_run - 1

    @property
    def infeasible_share(self) -> float | None:
        """n_infeasible / perturbed trials run (None if none ran)."""
        return self.n_infeasible / self.perturbed_run if self.perturbed_run > 0 else None

    def to_json(self) -> dict:
        nominal = self.nominal.to_json() if hasattr(self.nominal, "to_json") else None
        return {
            "db": self.db,
            "dc": self.dc,
            "dbu": self.dbu,
            "dbu_se": self.dbu_se,
            "dcu": self.dcu,
            "dcu_se": self.dcu_se,
            "dcu_max": self.dcu_max,
            "dcu_max_se": self.dcu_max_se,
            "trials_run": self.trials_run,
            "stopped_early": self.stopped_early,
            "n_infeasible": self.n_infeasible,
            "infeasible_share": self.infeasible_share,
            "n_diverged": self.n_diverged,
            "p_success": self.p_success,
            "p_success_ci95": list(self.p_success_ci95) if self.p_success_ci95 is not None else None,
            "n_held": self.n_held,
            "n_counted": self.n_counted,
            "stopping": self.stopping,
            "stop_statistic": self.stop_statistic,
            "nominal": nominal,
            "trials": [t.to_json() for t in self.trials],
        }


class EvaluationCanceled(SimError):
    """``should_stop()`` returned True between trials. ``partial`` holds what had been measured (not a final score)."""

    def __init__(self, trials_run: int, partial: GraspScore | None) -> None:
        super().__init__(f"evaluation canceled after {trials_run} trials")
        self.trials_run = trials_run
        self.partial = partial


def candidate_rng(job_seed: int, candidate_index: int) -> np.random.Generator:
    """The generator for candidate ``candidate_index`` of a job seeded ``job_seed``: ``default_rng([seed, index])``."""
    return np.random.default_rng([int(job_seed), int(candidate_index)])


def _measures(result: Any) -> tuple[float, float, float]:
    """(B, C, C_max) of a trial; a diverged or infeasible trial is a failure: (0, 0, 0)."""
    if result.diverged is not None or result.infeasible:
        return 0.0, 0.0, 0.0
    return float(result.measure_b), float(result.measure_c), float(result.measure_c_max)


def evaluate_grasp(
    obj: Any,
    hand: Any,
    grasp: Any,
    *,
    settings: Any = None,
    policy: EvaluationPolicy = EvaluationPolicy(),
    rng: np.random.Generator,
    should_stop: Callable[[], bool] | None = None,
    on_trial: Callable[[int, Any], None] | None = None,
    trial_fn: Callable[..., Any] | None = None,
) -> GraspScore:
    """Score one grasp by a nominal trial plus up to ``policy.n_samples`` perturbed trials.

    ``trial_fn(obj, hand, grasp, settings, perturbation=Δ)`` defaults to :func:`sim.trial.run_trial`. ``on_trial(i, r)``
    is called after every trial (i = 0 for the nominal one, 1…N for perturbed ones). ``should_stop()`` is checked
    before every trial; when it returns True, :class:`EvaluationCanceled` is raised. Perturbation i is always the
    i-th draw from ``rng`` (nothing else consumes it), so stopping early never changes the trials that did run.
    With a sequential ``policy.stopping`` the rule is consulted after every perturbed trial before the last one.
    """
    if trial_fn is None:
        from .trial import run_trial

        trial_fn = run_trial
    if settings is None:
        from .trial_settings import TrialSettings

        settings = TrialSettings()

    if should_stop is not None and should_stop():
        raise EvaluationCanceled(0, None)
    nominal = trial_fn(obj, hand, grasp, settings, perturbation=None)
    if on_trial is not None:
        on_trial(0, nominal)
    db, dc, _ = _measures(nominal)
    records: list[TrialRecord] = []
    bs: list[float] = []  # the measures that count toward the means
    cs: list[float] = []
    cms: list[float] = []
    counts = {"run": 0, "infeasible": 0, "diverged": 0}  # perturbed trials
    statistic: list[float | None] = [None]  # the sequential rule's statistic after the last counted trial

    def score(stopped: str | None) -> GraspScore:
        dbu, dbu_se = mean_se(bs)
        dcu, dcu_se = mean_se(cs)
        dcu_max, dcu_max_se = mean_se(cms)
        return GraspScore(
            db=db,
            dc=dc,
            dbu=dbu,
            dbu_se=dbu_se,
            dcu=dcu,
            dcu_se=dcu_se,
            dcu_max=dcu_max,
            dcu_max_se=dcu_max_se,
            trials_run=1 + counts["run"],
            stopped_early=stopped,
            nominal=nominal,
            trials=list(records) if policy.keep_trials else [],
            n_infeasible=counts["infeasible"],
            n_diverged=counts["diverged"],
            n_held=sum(1 for b in bs if b > 0),
            n_counted=len(bs),
            stopping=policy.stopping,
            stop_statistic=statistic[0],
        )

    if policy.early_termination:
        if nominal.infeasible:
            return score(STOP_INFEASIBLE)
        if db < policy.nominal_min_b:
            return score(STOP_NOMINAL)

    com = getattr(obj, "com", None)
    for i in range(1, policy.n_samples + 1):
        dp, dr = sample_error(rng, policy.e_p_m, policy.e_r_rad)
        if should_stop is not None and should_stop():
            raise EvaluationCanceled(1 + counts["run"], score(None))
        result = trial_fn(obj, hand, grasp, settings, perturbation=perturbation_matrix(dp, dr, com))
        if on_trial is not None:
            on_trial(i, result)
        b, c, cm = _measures(result)
        counts["run"] += 1
        counts["infeasible"] += bool(result.infeasible)
        counts["diverged"] += result.diverged is not None
        if policy.infeasible_as_failure or not result.infeasible:
            bs.append(b)
            cs.append(c)
            cms.append(cm)
        if policy.keep_trials:
            records.append(
                TrialRecord(
                    index=i,
                    translation_m=dp,
                    rotvec_rad=dr,
                    measure_b=b,
                    measure_c=c,
                    measure_c_max=cm,
                    diverged=result.diverged,
                    infeasible=bool(result.infeasible),
                    result=result,
                )
            )
        if policy.stopping == RULE_SEED:
            if (
                policy.early_termination
                and i == policy.stage2_samples
                and i < policy.n_samples
                and (not bs or float(np.mean(bs)) < policy.stage2_threshold)
            ):
                return score(STOP_STAGE2)
        elif bs:
            decision, statistic[0] = policy.sequential_decision(sum(1 for b in bs if b > 0), len(bs))
            if (
                policy.early_termination
                and i < policy.n_samples
                and (decision == REJECT or (decision == ACCEPT and policy.stop_on_accept))
            ):
                return score(_SEQUENTIAL_STOPS[(policy.stopping, decision)])
    return score(None)

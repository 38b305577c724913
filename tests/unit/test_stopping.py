"""sim.stopping and the sequential stopping policies of sim.evaluation, against hand-computed answers.

Known answers used below (p* = 0.9, δ = 0.05, so p0 = 0.85 and p1 = 0.95):

- Wald's boundaries: α = β = 0.05 → log A = ln 19 = 2.944439, log B = −2.944439; α = 0.05, β = 0.10 →
  log A = ln 18 = 2.890372, log B = ln(0.10/0.95) = −2.251292.
- LLR steps: a success adds ln(0.95/0.85) = 0.111226, a failure adds ln(0.05/0.15) = −1.098612.
  All successes: accept at n = ⌈2.944439 / 0.111226⌉ = ⌈26.47⌉ = 27. All failures: reject at n = 3
  (2 failures: −2.197 > −2.944). One failure among the first trials: accept once (n − 1)·0.111226 − 1.098612 ≥
  2.944439, i.e. n − 1 ≥ 36.35 → n = 38.
- Beta rule, uniform prior: after n of n successes P(p ≥ 0.9) = 1 − 0.9^(n+1) ≥ 0.95 ⇔ n + 1 ≥ 28.43 → n = 28;
  after 0 of n, P(p ≥ 0.9) = 0.1^(n+1): a single failure gives 0.01 ≤ 0.05 → reject at n = 1.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from sim.errors import InvalidSettings
from sim.evaluation import (
    DROP_REASONS,
    STOP_BETA_ACCEPT,
    STOP_BETA_REJECT,
    STOP_NOMINAL,
    STOP_SPRT_ACCEPT,
    STOP_SPRT_REJECT,
    EvaluationPolicy,
    candidate_rng,
    evaluate_grasp,
)
from sim.stopping import (
    ACCEPT,
    REJECT,
    beta_decision,
    beta_tail,
    sprt_decision,
    sprt_hypotheses,
    sprt_llr,
    sprt_log_bounds,
)
from tests.unit.test_evaluation import Obj, Script, Scripted

HELD = Scripted(1.0, 0.8, 0.7)
DROPPED = Scripted(0.0, 0.0, 0.0)
SPRT = EvaluationPolicy(stopping="sprt")
BETA = EvaluationPolicy(stopping="beta")


def _evaluate(script, policy, seed=(3, 7)):
    return evaluate_grasp(
        Obj(), "hand", "grasp", settings="settings", policy=policy, rng=candidate_rng(*seed), trial_fn=script
    )


# ------------------------------------------------------------------------------------------------- the pure rules


def test_sprt_log_bounds_hand_computed():
    assert sprt_log_bounds(0.05, 0.05) == pytest.approx((2.944439, -2.944439), abs=1e-6)
    assert sprt_log_bounds(0.05, 0.10) == pytest.approx((2.890372, -2.251292), abs=1e-6)


def test_sprt_llr_hand_computed():
    p0, p1 = sprt_hypotheses(0.9, 0.05)
    assert (p0, p1) == pytest.approx((0.85, 0.95))
    assert sprt_llr(1, 1, p0, p1) == pytest.approx(0.111226, abs=1e-6)
    assert sprt_llr(0, 1, p0, p1) == pytest.approx(-1.098612, abs=1e-6)
    assert sprt_llr(9, 10, p0, p1) == pytest.approx(-0.097582, abs=1e-6)
    assert sprt_llr(0, 0, p0, p1) == 0.0


def test_sprt_decision_at_the_boundaries():
    kw = dict(p0=0.85, p1=0.95, alpha=0.05, beta=0.05)
    assert sprt_decision(26, 26, **kw)[0] is None
    assert sprt_decision(27, 27, **kw) == (ACCEPT, pytest.approx(27 * 0.1112256, abs=1e-5))
    assert sprt_decision(0, 2, **kw)[0] is None
    assert sprt_decision(0, 3, **kw)[0] == REJECT
    assert sprt_decision(36, 37, **kw)[0] is None and sprt_decision(37, 38, **kw)[0] == ACCEPT


@pytest.mark.parametrize(
    "k,n,a,b", [(0, 0, 1, 1), (10, 10, 1, 1), (27, 30, 1, 1), (5, 12, 0.5, 0.5), (90, 100, 2.0, 0.3), (3, 3, 9.0, 1.0)]
)
def test_beta_tail_against_scipy(k, n, a, b):
    assert beta_tail(k, n, 0.9, a, b) == pytest.approx(stats.beta.sf(0.9, a + k, b + n - k), rel=1e-9, abs=1e-15)


def test_beta_tail_closed_forms_under_the_uniform_prior():
    for n in (0, 1, 5, 28):
        assert beta_tail(n, n, 0.9) == pytest.approx(1 - 0.9 ** (n + 1), rel=1e-12)
        assert beta_tail(0, n, 0.9) == pytest.approx(0.1 ** (n + 1), rel=1e-9)
    # a tail far below double precision's 1 − x is still resolved (the 1 − I_x(a, b) = I_{1-x}(b, a) form)
    assert beta_tail(0, 20, 0.9) == pytest.approx(1e-21, rel=1e-9)


def test_beta_decision_thresholds():
    kw = dict(p_star=0.9, alpha=0.05, beta=0.05)
    assert beta_decision(27, 27, **kw)[0] is None
    assert beta_decision(28, 28, **kw)[0] == ACCEPT
    assert beta_decision(0, 1, **kw) == (REJECT, pytest.approx(0.01))
    assert beta_decision(0, 0, **kw)[0] is None  # the prior alone: P(p ≥ 0.9) = 0.1


def test_sprt_error_rates_hold_by_simulation():
    """Wald's bounds: P(accept | p = p0) ≤ α/(1−β) and P(reject | p = p1) ≤ β/(1−α) (fixed seed, 4000 runs each)."""
    rng = np.random.default_rng(2026)
    alpha, beta = 0.05, 0.10

    def run(p: float) -> str:
        k = n = 0
        while True:
            n += 1
            k += bool(rng.random() < p)
            decision, _ = sprt_decision(k, n, p0=0.85, p1=0.95, alpha=alpha, beta=beta)
            if decision is not None:
                return decision

    at_p0 = [run(0.85) for _ in range(4000)]
    at_p1 = [run(0.95) for _ in range(4000)]
    wrong_accept = at_p0.count(ACCEPT) / len(at_p0)
    wrong_reject = at_p1.count(REJECT) / len(at_p1)
    assert wrong_accept <= alpha / (1 - beta) + 0.01  # 3 binomial SEs ≈ 0.010
    assert wrong_reject <= beta / (1 - alpha) + 0.014
    assert wrong_accept > 0.005 and wrong_reject > 0.01  # the test is not vacuous: errors do happen


# ------------------------------------------------------------------------------------------- in evaluate_grasp


def test_all_successes_stop_at_the_analytic_trial():
    s = _evaluate(Script(HELD), SPRT)
    assert s.stopped_early == STOP_SPRT_ACCEPT and s.perturbed_run == 27 and s.trials_run == 28
    assert s.stop_statistic == pytest.approx(27 * 0.1112256, abs=1e-5) and s.stopping == "sprt"
    s = _evaluate(Script(HELD), BETA)
    assert s.stopped_early == STOP_BETA_ACCEPT and s.perturbed_run == 28
    assert s.stop_statistic == pytest.approx(1 - 0.9**29)


def test_all_failures_are_rejected_at_the_analytic_trial():
    s = _evaluate(Script(HELD, default=DROPPED), SPRT)
    assert s.stopped_early == STOP_SPRT_REJECT and s.perturbed_run == 3 and s.p_success == 0.0
    s = _evaluate(Script(HELD, default=DROPPED), BETA)
    assert s.stopped_early == STOP_BETA_REJECT and s.perturbed_run == 1
    assert STOP_SPRT_REJECT in DROP_REASONS and STOP_BETA_REJECT in DROP_REASONS
    assert STOP_SPRT_ACCEPT not in DROP_REASONS and STOP_BETA_ACCEPT not in DROP_REASONS


def test_one_early_failure_delays_the_accept_to_trial_38():
    s = _evaluate(Script(HELD, [HELD] * 4 + [DROPPED]), SPRT)
    assert s.stopped_early == STOP_SPRT_ACCEPT and s.perturbed_run == 38 and s.n_held == 37


def test_the_cap_n_samples_leaves_undecided_candidates_as_full_runs():
    s = _evaluate(Script(HELD), EvaluationPolicy(stopping="sprt", n_samples=20))
    assert s.stopped_early is None and s.perturbed_run == 20
    # deciding exactly at the last trial is not an early stop either
    s = _evaluate(Script(HELD), EvaluationPolicy(stopping="sprt", n_samples=27))
    assert s.stopped_early is None and s.perturbed_run == 27


def test_the_nominal_stop_is_kept_and_early_termination_off_runs_everything():
    s = _evaluate(Script(DROPPED), SPRT)
    assert s.stopped_early == STOP_NOMINAL and s.trials_run == 1 and s.stop_statistic is None
    s = _evaluate(Script(HELD), EvaluationPolicy(stopping="sprt", early_termination=False))
    assert s.stopped_early is None and s.perturbed_run == 100
    assert s.stop_statistic == pytest.approx(100 * 0.1112256, abs=1e-4)


def test_stop_on_accept_false_runs_good_candidates_to_n_but_still_rejects():
    policy = EvaluationPolicy(stopping="sprt", stop_on_accept=False, n_samples=60)
    assert _evaluate(Script(HELD), policy).perturbed_run == 60
    s = _evaluate(Script(HELD, [HELD] * 30 + [DROPPED] * 6), policy)
    # LLR after 30 successes = 3.337; each failure −1.0986: after 6 it is −3.255 ≤ −2.944 → reject at trial 36
    assert s.stopped_early == STOP_SPRT_REJECT and s.perturbed_run == 36


def test_infeasible_trials_do_not_count_toward_the_decision():
    infeasible = Scripted(0.0, 0.0, 0.0, infeasible=True)
    s = _evaluate(Script(HELD, [infeasible, HELD] * 10), SPRT)
    # 10 infeasible among the first 20 trials: 27 counted successes are reached at trial 37
    assert s.stopped_early == STOP_SPRT_ACCEPT and s.n_counted == 27 and s.n_infeasible == 10
    assert s.perturbed_run == 37


def test_sequential_stopping_is_deterministic_and_sees_the_same_trials():
    script_outcomes = [HELD if x > 0.1 else DROPPED for x in np.random.default_rng(5).random(100)]
    full = Script(HELD, script_outcomes)
    full_score = _evaluate(full, EvaluationPolicy(early_termination=False))
    for policy in (SPRT, BETA, EvaluationPolicy(stopping="beta", prior_a=9.0, prior_b=1.0)):
        a, b = Script(HELD, script_outcomes), Script(HELD, script_outcomes)
        sa, sb = _evaluate(a, policy), _evaluate(b, policy)
        assert sa.to_json() == sb.to_json()
        n = sa.perturbed_run
        assert [p.tolist() for p in a.perturbations] == [p.tolist() for p in full.perturbations[:n]]
        assert sa.n_held == sum(1 for r in script_outcomes[:n] if r.measure_b > 0)
    assert full_score.perturbed_run == 100


@pytest.mark.parametrize(
    "kwargs",
    [
        dict(stopping="wald"),
        dict(p_star=1.0),
        dict(p_star=0.0),
        dict(p_star=float("nan")),
        dict(alpha=0.0),
        dict(beta=1.0),
        dict(alpha=0.6, beta=0.5),
        dict(prior_a=0.0),
        dict(prior_b=-1.0),
        dict(prior_a=float("inf")),
        dict(sprt_delta=0.0),
        dict(stopping="sprt", p_star=0.97),  # p1 = 1.02
        dict(stopping="sprt", p_star=0.9, sprt_delta=0.9),
    ],
)  # p0 = 0
def test_invalid_stopping_settings_raise(kwargs):
    with pytest.raises(InvalidSettings):
        EvaluationPolicy(**kwargs)


def test_a_beta_policy_does_not_need_a_valid_sprt_band():
    assert EvaluationPolicy(stopping="beta", p_star=0.97).p_star == 0.97
    assert math.isclose(EvaluationPolicy(stopping="beta", p_star=0.97).sequential_decision(0, 0)[1], 0.03)

"""sim.evaluation: the Monte Carlo and early-termination arithmetic, with a deterministic scripted trial function.

The physics itself is exercised with the real ``run_trial`` in tests/physics; here each trial's measures come
from a script so the policy (stops, means, SEs, seeding, cancel) can be checked exactly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import partial

import numpy as np
import pytest

from sim.errors import InvalidSettings
from sim.evaluation import EvaluationCanceled, EvaluationPolicy, candidate_rng, evaluate_grasp
from sim.geometry import check_rigid

#: The seed's early termination (Section VI: the nominal trial, then the stage-2 mean) that these tests check; the
#: service's default stopping rule is SPRT (tests/unit/test_stopping.py).
SeedPolicy = partial(EvaluationPolicy, stopping="seed")


@dataclass(frozen=True)
class Scripted:
    """The fields of a TrialResult that the evaluation reads."""

    measure_b: float
    measure_c: float
    measure_c_max: float = 0.0
    diverged: str | None = None
    infeasible: bool = False

    def to_json(self) -> dict:
        return {"measure_b": self.measure_b, "measure_c": self.measure_c}


class Script:
    """A trial function returning scripted results in call order and recording the perturbations it was given."""

    def __init__(self, nominal: Scripted, perturbed: list[Scripted] | None = None, default: Scripted | None = None):
        self.nominal, self.perturbed, self.default = nominal, list(perturbed or []), default or Scripted(1.0, 0.8, 0.7)
        self.perturbations: list[np.ndarray] = []

    def __call__(self, obj, hand, grasp, settings, perturbation=None):
        if perturbation is None:
            assert not self.perturbations, "the nominal trial must come first"
            return self.nominal
        self.perturbations.append(check_rigid(perturbation))
        i = len(self.perturbations) - 1
        return self.perturbed[i] if i < len(self.perturbed) else self.default


class Obj:
    com = np.array([0.0, 0.0, 0.03])


def _evaluate(script, policy=SeedPolicy(), seed=(1, 0), **kwargs):
    return evaluate_grasp(
        Obj(), "hand", "grasp", settings="settings", policy=policy, rng=candidate_rng(*seed), trial_fn=script, **kwargs
    )


def test_full_run_means_and_standard_errors():
    perturbed = [Scripted(b, c, c / 2) for b, c in zip([1, 1, 0.5, 1, 1, 1, 1, 1, 1, 1] * 2, np.linspace(0.2, 0.9, 20))]
    script = Script(Scripted(1.0, 0.95), perturbed)
    score = _evaluate(script, SeedPolicy(n_samples=20))
    b = np.array([p.measure_b for p in perturbed])
    c = np.array([p.measure_c for p in perturbed])
    assert score.stopped_early is None and score.trials_run == 21 and len(script.perturbations) == 20
    assert (score.db, score.dc) == (1.0, 0.95)
    assert score.dbu == pytest.approx(b.mean()) and score.dcu == pytest.approx(c.mean())
    assert score.dbu_se == pytest.approx(b.std(ddof=1) / math.sqrt(20))
    assert score.dcu_se == pytest.approx(c.std(ddof=1) / math.sqrt(20))
    assert score.dcu_max == pytest.approx((c / 2).mean())
    assert score.dcu_max_se == pytest.approx((c / 2).std(ddof=1) / math.sqrt(20))
    assert [t.index for t in score.trials] == list(range(1, 21))
    js = score.to_json()
    assert js["trials_run"] == 21 and len(js["trials"]) == 20 and js["nominal"]["measure_b"] == 1.0


def test_nominal_failure_stops_at_once():
    script = Script(Scripted(0.0, 0.0))
    score = _evaluate(script)
    assert score.stopped_early == "nominal" and score.trials_run == 1 and not script.perturbations
    assert score.dbu is None and score.dcu is None and score.dbu_se is None and score.trials == []
    assert score.to_json()["dbu"] is None


def test_infeasible_nominal_and_diverged_trials():
    # A nominal trial whose retreat collides: the planned grasp cannot be approached, so it stops like a failed one.
    stopped = _evaluate(Script(Scripted(1.0, 1.0, infeasible=True)))
    assert stopped.stopped_early == "infeasible" and stopped.trials_run == 1
    assert (stopped.db, stopped.dc, stopped.dbu, stopped.infeasible_share) == (0.0, 0.0, None, None)
    # Without early termination the perturbed trials still run (they may be approachable); Db stays 0.
    kept = _evaluate(Script(Scripted(1.0, 1.0, infeasible=True)), SeedPolicy(n_samples=3, early_termination=False))
    assert kept.stopped_early is None and kept.trials_run == 4 and kept.db == 0.0 and kept.dbu == 1.0
    # A diverged trial is a failed trial (B = C = 0) whatever measures it carried.
    perturbed = [Scripted(1.0, 1.0, diverged="nan state")] + [Scripted(1.0, 1.0)] * 4
    score = _evaluate(Script(Scripted(1.0, 1.0), perturbed), SeedPolicy(n_samples=5))
    assert score.dbu == pytest.approx(0.8) and score.dcu == pytest.approx(0.8)
    assert score.trials[0].diverged == "nan state" and score.trials[0].measure_b == 0.0


def test_stage2_stops_after_ten_when_the_mean_is_below_the_threshold():
    perturbed = [Scripted(1.0, 0.9)] * 8 + [Scripted(0.0, 0.0)] * 2  # mean B 0.8 < 0.9
    script = Script(Scripted(1.0, 0.9), perturbed)
    score = _evaluate(script)
    assert score.stopped_early == "stage2" and score.trials_run == 11 and len(script.perturbations) == 10
    assert score.dbu == pytest.approx(0.8)
    # Exactly at the threshold (9 of 10) it continues to all N.
    perturbed = [Scripted(1.0, 0.9)] * 9 + [Scripted(0.0, 0.0)]
    score = _evaluate(Script(Scripted(1.0, 0.9), perturbed), SeedPolicy(n_samples=30))
    assert score.stopped_early is None and score.trials_run == 31


def test_thresholds_are_configurable_and_termination_can_be_off():
    perturbed = [Scripted(1.0, 0.9)] * 8 + [Scripted(0.0, 0.0)] * 2
    policy = SeedPolicy(n_samples=15, stage2_threshold=0.75, stage2_samples=5)
    score = _evaluate(Script(Scripted(1.0, 0.9), perturbed), policy)
    assert score.stopped_early is None and score.trials_run == 16
    policy = SeedPolicy(n_samples=15, stage2_samples=5, stage2_threshold=1.0)
    score = _evaluate(Script(Scripted(1.0, 0.9), [Scripted(0.5, 0.5)] + [Scripted(1, 1)] * 20), policy)
    assert score.stopped_early == "stage2" and score.trials_run == 6
    off = SeedPolicy(n_samples=12, early_termination=False)
    score = _evaluate(Script(Scripted(0.0, 0.0), [Scripted(0.0, 0.0)] * 12), off)
    assert score.stopped_early is None and score.trials_run == 13 and score.dbu == 0.0
    # A nominal B of 0.5 fails only if the bar is raised.
    assert _evaluate(Script(Scripted(0.5, 0.5)), SeedPolicy(n_samples=3)).stopped_early is None
    assert _evaluate(Script(Scripted(0.5, 0.5)), SeedPolicy(n_samples=3, nominal_min_b=1.0)).stopped_early == "nominal"
    # With N ≤ stage2_samples there is nothing to save: no stage-2 stop.
    score = _evaluate(Script(Scripted(1, 1), [Scripted(0, 0)] * 10), SeedPolicy(n_samples=10))
    assert score.stopped_early is None and score.trials_run == 11


def test_seeded_bit_identical_and_independent_of_order_and_stopping():
    a, b = Script(Scripted(1, 1)), Script(Scripted(1, 1))
    _evaluate(a, SeedPolicy(n_samples=20), seed=(99, 7))
    _evaluate(Script(Scripted(1, 1)), SeedPolicy(n_samples=5), seed=(99, 6))  # another candidate in between
    _evaluate(b, SeedPolicy(n_samples=20), seed=(99, 7))
    assert all(np.array_equal(x, y) for x, y in zip(a.perturbations, b.perturbations))
    other = Script(Scripted(1, 1))
    _evaluate(other, SeedPolicy(n_samples=20), seed=(99, 8))
    assert not np.array_equal(a.perturbations[0], other.perturbations[0])
    # A stage-2 stop runs exactly the first ten of the perturbations the full run used.
    stopped = Script(Scripted(1, 1), [Scripted(0, 0)] * 10)
    _evaluate(stopped, SeedPolicy(n_samples=20), seed=(99, 7))
    assert len(stopped.perturbations) == 10
    assert all(np.array_equal(x, y) for x, y in zip(stopped.perturbations, a.perturbations[:10]))


def test_recorded_errors_rebuild_the_perturbation_and_respect_the_expectations():
    script = Script(Scripted(1, 1))
    score = _evaluate(script, SeedPolicy(n_samples=400, e_p_m=0.01, e_r_rad=0.1), seed=(3, 3))
    from sim.uncertainty import perturbation_matrix

    for rec, delta in zip(score.trials, script.perturbations):
        np.testing.assert_allclose(perturbation_matrix(rec.translation_m, rec.rotvec_rad, Obj.com), delta)
    mags = np.array([np.linalg.norm(r.translation_m) for r in score.trials])
    assert mags.mean() == pytest.approx(0.01, rel=0.1)  # SE ≈ 3.8 % at n = 400


def test_should_stop_cancels_between_trials_and_on_trial_sees_every_trial():
    seen: list[int] = []
    calls = {"n": 0}

    def stop_after_four():
        calls["n"] += 1
        return calls["n"] > 4  # checked before trials 0, 1, 2, 3 → True before the 5th

    with pytest.raises(EvaluationCanceled) as info:
        _evaluate(Script(Scripted(1, 1)), should_stop=stop_after_four, on_trial=lambda i, r: seen.append(i))
    assert seen == [0, 1, 2, 3] and info.value.trials_run == 4 and info.value.partial.trials_run == 4
    with pytest.raises(EvaluationCanceled) as info:
        _evaluate(Script(Scripted(1, 1)), should_stop=lambda: True)
    assert info.value.trials_run == 0 and info.value.partial is None
    seen.clear()
    _evaluate(Script(Scripted(1, 1)), SeedPolicy(n_samples=3), on_trial=lambda i, r: seen.append(i))
    assert seen == [0, 1, 2, 3]


def test_keep_trials_false_keeps_only_the_aggregates():
    score = _evaluate(Script(Scripted(1, 1)), SeedPolicy(n_samples=5, keep_trials=False))
    assert score.trials == [] and score.trials_run == 6 and score.dbu == 1.0 and score.dbu_se == 0.0


@pytest.mark.parametrize(
    "kwargs",
    [
        {"n_samples": -1},
        {"n_samples": 2.5},
        {"stage2_samples": 0},
        {"e_p_m": -0.1},
        {"e_r_rad": float("inf")},
        {"stage2_threshold": 1.5},
        {"nominal_min_b": -0.1},
    ],
)
def test_policy_validation(kwargs):
    with pytest.raises(InvalidSettings):
        EvaluationPolicy(**kwargs)


def test_candidate_rng_is_default_rng_of_seed_and_index():
    assert np.array_equal(candidate_rng(5, 2).random(4), np.random.default_rng([5, 2]).random(4))


def test_infeasible_perturbed_trials_are_left_out_by_default_or_count_as_failures():
    perturbed = [Scripted(1.0, 0.9, infeasible=True)] * 3 + [Scripted(1.0, 0.9)] * 7 + [Scripted(1.0, 0.7)] * 5
    assert EvaluationPolicy().infeasible_as_failure is False  # issue 8: left out unless asked
    failure = _evaluate(Script(Scripted(1.0, 1.0), perturbed), SeedPolicy(n_samples=15, infeasible_as_failure=True))
    assert failure.stopped_early == "stage2" and failure.trials_run == 11  # 7/10 < 0.9
    assert failure.n_infeasible == 3 and failure.dbu == pytest.approx(0.7)
    left_out = _evaluate(Script(Scripted(1.0, 1.0), perturbed), SeedPolicy(n_samples=15))
    assert left_out.stopped_early is None and left_out.trials_run == 16 and left_out.n_infeasible == 3
    assert left_out.infeasible_share == pytest.approx(3 / 15) and left_out.to_json()["infeasible_share"] == 0.2
    assert left_out.dbu == 1.0 and left_out.dcu == pytest.approx((7 * 0.9 + 5 * 0.7) / 12)
    # With every one of the first ten left out there is no evidence of success: stage 2 stops.
    none = _evaluate(
        Script(Scripted(1, 1), [Scripted(1, 1, infeasible=True)] * 10),
        SeedPolicy(n_samples=15, infeasible_as_failure=False),
    )
    assert none.stopped_early == "stage2" and none.dbu is None and none.n_infeasible == 10
    diverged = _evaluate(Script(Scripted(1, 1), [Scripted(1, 1, diverged="flung")]), SeedPolicy(n_samples=1))
    assert diverged.n_diverged == 1 and diverged.to_json()["n_diverged"] == 1


def test_p_success_is_the_share_that_held_with_a_wilson_interval():
    """p = share of counted perturbed trials with B > 0 (B = 0.5 counts as held); infeasible ones are left out."""
    perturbed = (
        [Scripted(1.0, 0.9)] * 6
        + [Scripted(0.5, 0.5)] * 3
        + [Scripted(0.0, 0.0)]
        + [Scripted(1.0, 1.0, infeasible=True)] * 2
    )
    score = _evaluate(Script(Scripted(1.0, 1.0), perturbed), SeedPolicy(n_samples=12, early_termination=False))
    assert (score.n_held, score.n_counted, score.n_infeasible) == (9, 10, 2)
    assert score.p_success == pytest.approx(0.9)
    lo, hi = score.p_success_ci95
    assert lo == pytest.approx(0.5958, abs=1e-4) and hi == pytest.approx(0.9821, abs=1e-4)  # Wilson 9/10
    js = score.to_json()
    assert js["p_success"] == pytest.approx(0.9) and js["p_success_ci95"] == [lo, hi]
    # All ten held: the interval is [0.722, 1], not a zero-width "1 ± 0".
    full = _evaluate(Script(Scripted(1.0, 1.0), [Scripted(1.0, 0.9)] * 10), SeedPolicy(n_samples=10))
    assert full.p_success == 1.0 and full.p_success_ci95[0] == pytest.approx(0.7225, abs=1e-4)
    # No perturbed trial: no p.
    none = _evaluate(Script(Scripted(0.0, 0.0)))
    assert none.p_success is None and none.p_success_ci95 is None and none.to_json()["p_success_ci95"] is None

"""benchmarks/stopping_rules.py replays each rule it names: on a recorded candidate that holds in every trial, the
seed's rule (Kim et al. 2013, Section VI: nominal, stage-2 check after 10 trials, then on to N) runs all N, while
Wald's SPRT accepts as soon as its log-likelihood ratio of p* + δ against p* − δ passes log((1 − β) / α). No
simulation: the trials are recorded dicts."""

from __future__ import annotations

import math

from benchmarks.stopping_rules import replay_candidate, rule_policies


def _held_row(n: int) -> dict:
    trial = {"b": 1.0, "c": 0.8, "c_max": 0.7, "diverged": None, "infeasible": False}
    return {"index": 0, "prefilter_passed": True, "nominal": dict(trial), "trials": [dict(trial) for _ in range(n)]}


def test_each_policy_uses_the_rule_it_is_named_for():
    policies = rule_policies(100)
    assert not policies["full"].early_termination
    for name, pol in policies.items():
        if name != "full":
            assert pol.early_termination
            assert pol.stopping == name.split("_")[0]


def test_the_seeds_rule_runs_a_good_candidate_to_n_and_sprt_stops_it_early():
    policies = rule_policies(100)
    row = _held_row(100)
    seed = replay_candidate(row, policies["seed"], seed=1)
    sprt = replay_candidate(row, policies["sprt"], seed=1)
    assert seed.trials_run == 101 and seed.stopped_early is None
    # SPRT at p* = 0.9, δ = 0.05, α = β = 0.05: each held trial adds log(0.95 / 0.85); accept at log(0.95 / 0.05).
    k = math.ceil(math.log(0.95 / 0.05) / math.log(0.95 / 0.85))
    assert sprt.trials_run == 1 + k and sprt.stopped_early == "sprt_accept"

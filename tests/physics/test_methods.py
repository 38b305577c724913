"""The eight methods per candidate, on real (short) trials: a parallel-jaw top grasp on the box, fixed seeds."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.engine import KinematicScene
from sim.errors import InvalidSettings
from sim.evaluation import EvaluationPolicy, evaluate_grasp
from sim.geometry import make_pose
from sim.grasp import Grasp
from sim.hands import get_hand
from sim.methods import ALL_METHODS, DEFAULT_METHODS, METHOD_ORDER, evaluate_candidate, parse_methods
from sim.objects import prepare_object
from sim.static_grasp import StaticSettings, close_static, static_epsilon
from sim.trial_settings import TrialSettings
from sim.wrench import characteristic_length, ferrari_canny
from tests.conftest import make_box

POLICY = EvaluationPolicy(n_samples=3, early_termination=False)
TOP = np.diag([1.0, -1.0, -1.0])


@pytest.fixture(scope="module")
def box():
    return prepare_object(make_box(), mass_kg=0.3)


@pytest.fixture(scope="module")
def jaw():
    return get_hand("parallel_jaw")


@pytest.fixture(scope="module")
def grasp():
    return Grasp(make_pose([0, 0, 0.16], TOP), {})


@pytest.fixture(scope="module")
def scores(box, jaw, grasp):
    return evaluate_candidate(
        box, jaw, grasp, settings=TrialSettings(), policy=POLICY, rng=np.random.default_rng(11), methods=ALL_METHODS
    )


def test_all_eight_methods_and_counts(scores):
    j = scores.to_json()
    for k in METHOD_ORDER:
        assert j[k] is not None and 0.0 <= j[k] <= 1.0 + 1e-9, k
    for k in ("sau_se", "dau_se", "dbu_se", "dcu_se"):
        assert j[k] is not None and j[k] >= 0
    assert j["trials_run"] == 4 and j["static_trials"] == 4 and j["stopped_early"] is None
    assert len(j["trials"]) == 3 and {"index", "b", "c", "a", "diverged"} <= set(j["trials"][0])
    assert j["sa"] > 0.01  # a face-to-face jaw grasp of a fixed box is force closure


def test_dynamic_scores_are_those_of_evaluate_grasp_with_the_same_generator(box, jaw, grasp, scores):
    gs = evaluate_grasp(box, jaw, grasp, settings=TrialSettings(), policy=POLICY, rng=np.random.default_rng(11))
    assert (scores.db, scores.dbu, scores.dc, scores.dcu) == (gs.db, gs.dbu, gs.dc, gs.dcu)
    assert scores.dbu_se == gs.dbu_se and scores.dcu_se == gs.dcu_se
    # Da is ε of the nominal trial's final contacts; DaU the mean over the perturbed ones, SE = s/√n.
    L = characteristic_length(box.mesh.vertices, box.com)
    assert scores.da == pytest.approx(ferrari_canny(gs.nominal.final_contacts, box.mu_hand, L, center=box.com))
    a = np.array([t["a"] for t in scores.trials])
    assert scores.dau == pytest.approx(a.mean())
    assert scores.dau_se == pytest.approx(a.std(ddof=1) / math.sqrt(3))
    assert [t["b"] for t in scores.trials] == [t.measure_b for t in gs.trials]


def test_sa_is_the_static_closing_and_sau_uses_the_dynamic_perturbations(box, jaw, grasp, scores):
    scene = KinematicScene(box, jaw)
    st = StaticSettings(approach_distance_m=TrialSettings().approach_distance_m)
    assert scores.sa == pytest.approx(static_epsilon(box, close_static(scene, jaw, grasp, st)))
    from sim.uncertainty import perturbation_matrix

    sau = [
        static_epsilon(
            box,
            close_static(
                scene,
                jaw,
                grasp,
                st,
                perturbation=perturbation_matrix(np.array(t["translation_m"]), np.array(t["rotvec_rad"]), box.com),
            ),
        )
        for t in scores.trials
    ]
    assert scores.sau == pytest.approx(np.mean(sau))


def test_static_only_runs_no_dynamic_trial(box, jaw, grasp):
    s = evaluate_candidate(
        box,
        jaw,
        grasp,
        settings=TrialSettings(),
        policy=EvaluationPolicy(n_samples=5),
        rng=np.random.default_rng(3),
        methods=frozenset({"sa", "sau"}),
    )
    j = s.to_json()
    assert j["trials_run"] == 0 and j["static_trials"] == 6
    assert all(j[k] is None for k in ("da", "dau", "db", "dbu", "dc", "dcu"))
    assert j["sa"] > 0 and j["sau"] is not None


def test_a_missed_grasp_stops_after_the_nominal_trial(box, jaw):
    miss = Grasp(make_pose([0.3, 0, 0.16], TOP), {})  # 30 cm beside the box
    # By default the static pre-filter drops it before any dynamic trial: the jaw closes on air.
    pre = evaluate_candidate(
        box, jaw, miss, settings=TrialSettings(), policy=EvaluationPolicy(n_samples=10), rng=np.random.default_rng(5)
    )
    assert pre.stopped_early == "prefilter" and pre.trials_run == 0 and pre.db is None
    assert pre.prefilter["passed"] is False and pre.prefilter["reason"] == "closes on air"
    s = evaluate_candidate(
        box,
        jaw,
        miss,
        settings=TrialSettings(),
        policy=EvaluationPolicy(n_samples=10, prefilter=False),
        rng=np.random.default_rng(5),
    )
    assert s.stopped_early == "nominal" and s.trials_run == 1
    assert s.db == 0.0 and s.da == 0.0 and s.sa == 0.0
    assert s.dbu is None and s.dau is None and s.sau is None  # SaU is not in the default methods
    assert "sau" not in s.methods and DEFAULT_METHODS == ALL_METHODS - {"sau"}


def test_parse_methods():
    assert parse_methods("all") == ALL_METHODS
    assert parse_methods("default") == DEFAULT_METHODS
    assert parse_methods("Sa,DbU") == frozenset({"sa", "dbu"})
    with pytest.raises(InvalidSettings, match="unknown methods"):
        parse_methods("sa,dxu")

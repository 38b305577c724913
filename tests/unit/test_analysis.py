"""The analyses: correlation statistics, selection comparison and funnel, running statistics, and small real runs
of the convergence and sensitivity studies writing JSON + PNG."""

from __future__ import annotations

import json

import numpy as np
import pytest

from sim.analysis.convergence import run_convergence, running_statistics
from sim.analysis.correlation import brier, correlate, pearson_or_none, read_success_csv, roc_auc, run_correlate
from sim.analysis.scatter import compare_sets, funnel, run_scatter, select_sets
from sim.analysis.sensitivity import UNCERTAINTY_SETTINGS, closing_variants, run_sensitivity
from sim.errors import InvalidSettings
from sim.geometry import make_pose
from sim.grasp import Grasp
from sim.hands import get_hand
from sim.objects import prepare_object
from sim.trial_settings import TrialSettings
from tests.conftest import make_box

PNG = b"\x89PNG\r\n\x1a\n"


def _is_png(path) -> bool:
    return path.read_bytes()[:8] == PNG and path.stat().st_size > 1000


def test_pearson_auc_brier_known_values():
    assert pearson_or_none([1, 2, 3, 4], [2, 4, 6, 8]) == pytest.approx(1.0)
    assert pearson_or_none([1, 2, 3, 4], [8, 6, 4, 2]) == pytest.approx(-1.0)
    assert pearson_or_none([1, 1, 1, 1], [0, 1, 0, 1]) is None  # like the seed's Mug (Db)
    assert roc_auc([0.1, 0.2, 0.8, 0.9], [False, False, True, True]) == 1.0
    assert roc_auc([0.9, 0.8, 0.2, 0.1], [False, False, True, True]) == 0.0
    assert roc_auc([0.5, 0.5, 0.5, 0.5], [False, True, False, True]) == 0.5
    # one positive ranked above 2 of 3 negatives → 2/3
    assert roc_auc([0.1, 0.5, 0.9, 0.6], [False, False, False, True]) == pytest.approx(2 / 3)
    assert roc_auc([0.1, 0.2], [True, True]) is None
    assert brier([1.0, 0.0, 0.5], [1.0, 1.0, 0.5]) == pytest.approx(1 / 3)


def test_correlate_from_csv(tmp_path):
    csv = tmp_path / "measured.csv"
    csv.write_text("grasp_index,success_rate\n0,1.0\n1,0.0\n2,0.5\n3,0.9\n")
    measured = read_success_csv(csv)
    rows = [
        {"grasp_index": i, "sa": sa, "dbu": dbu, "db": 1.0, "dcu": None}
        for i, sa, dbu in ((0, 0.1, 0.95), (1, 0.3, 0.1), (2, 0.2, 0.6), (3, 0.05, 0.8))
    ]
    summary = run_correlate(rows, measured, tmp_path / "out")
    assert summary["n_grasps"] == 4
    assert summary["methods"]["db"]["pearson_r"] is None
    assert "dcu" not in summary["methods"]
    r_dbu = np.corrcoef([0.95, 0.1, 0.6, 0.8], [1.0, 0.0, 0.5, 0.9])[0, 1]
    assert summary["methods"]["dbu"]["pearson_r"] == pytest.approx(r_dbu)
    p = summary["dbu_as_probability"]
    assert p["roc_auc"] == 1.0  # successes (≥ 0.5): 0, 2, 3
    assert p["brier"] == pytest.approx(np.mean(np.square([0.05, 0.1, 0.1, 0.1])))
    assert json.loads((tmp_path / "out" / "correlation.json").read_text()) == summary
    assert _is_png(tmp_path / "out" / "correlation.png")


def test_success_csv_errors(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("index,rate\n0,1\n")
    with pytest.raises(InvalidSettings, match="header"):
        read_success_csv(bad)
    bad.write_text("grasp_index,success_rate\n0,1.5\n")
    with pytest.raises(InvalidSettings, match="outside"):
        read_success_csv(bad)
    with pytest.raises(InvalidSettings, match="no grasp index"):
        correlate([{"grasp_index": 7, "dbu": 1.0}], {0: 1.0})


ROWS = [  # sa, sau, dbu, dcu, stopped_early, trials_run
    dict(sa=0.30, sau=0.10, dbu=None, dcu=None, stopped_early="nominal", trials_run=1),
    dict(sa=0.20, sau=0.25, dbu=0.95, dcu=0.80, stopped_early=None, trials_run=11),
    dict(sa=0.10, sau=0.05, dbu=0.20, dcu=0.30, stopped_early="stage2", trials_run=6),
    dict(sa=0.05, sau=0.20, dbu=1.00, dcu=0.90, stopped_early=None, trials_run=11),
    dict(sa=0.00, sau=0.00, dbu=None, dcu=None, stopped_early="infeasible", trials_run=1),
]
SELECT2 = {
    "Sa": {"rule": "Sa", "top_n": 2},
    "SaU": {"rule": "SaU", "top_n": 2},
    "DcU+DbU": {"rule": "DcU|DbU>=0.9", "top_n": 2},
}


def test_selection_comparison_and_funnel():
    sets = select_sets(ROWS, SELECT2)
    assert sets == {"Sa": [0, 1], "SaU": [1, 3], "DcU+DbU": [3, 1]}
    cmp = compare_sets(ROWS, sets)
    assert cmp["overlap"] == {"Sa/SaU": 1, "Sa/DcU+DbU": 1, "SaU/DcU+DbU": 2}
    assert cmp["sets"]["Sa"]["mean_dbu"] == pytest.approx(0.95) and cmp["sets"]["Sa"]["n_dbu_missing"] == 1
    assert cmp["sets"]["DcU+DbU"]["mean_dbu"] == pytest.approx(0.975)
    f = funnel(ROWS)
    assert (f["candidates"], f["nominal"], f["stage2"], f["ran_all"], f["infeasible"]) == (5, 1, 1, 2, 1)
    assert f["trials_run"] == 30 and f["trials_if_no_termination"] == 55
    assert f["saving"] == pytest.approx(1 - 30 / 55)
    # A rule on a measure nobody computed (SaU here) is skipped rather than failing.
    assert "SaU" not in select_sets([{k: v for k, v in r.items() if k != "sau"} for r in ROWS], SELECT2)


def test_run_scatter_writes_json_and_pngs(tmp_path):
    summary = run_scatter(ROWS, tmp_path, SELECT2, stage2_samples=5)
    assert summary["funnel"]["ran_all"] == 2
    assert json.loads((tmp_path / "scatter.json").read_text())["overlap"]["Sa/SaU"] == 1
    assert _is_png(tmp_path / "scatter.png") and _is_png(tmp_path / "funnel.png")


def test_running_statistics_known_values():
    S = np.array([[1.0, 0.0, 1.0, 0.0], [0.0, 0.0, 1.0, 1.0]])
    s = running_statistics(S, every=2)
    assert s["iterations"] == [2, 4]
    # running means at 2: [0.5, 0.0]; at 4: [0.5, 0.5]
    assert s["mean"] == pytest.approx([0.25, 0.5])
    assert s["std"] == pytest.approx([np.std([0.5, 0.0], ddof=1), 0.0])
    assert running_statistics(S, every=3)["iterations"] == [3, 4]
    with pytest.raises(InvalidSettings):
        running_statistics(S, every=0)


def test_running_statistics_leave_out_uncounted_trials():
    """NaN = a trial left out (infeasible): process 0 counts trials 1 and 3 only, process 1 none until trial 2."""
    S = np.array([[1.0, np.nan, 0.0, np.nan], [np.nan, 1.0, 1.0, 0.0]])
    s = running_statistics(S, every=1)
    # running means — process 0: 1, 1, 0.5, 0.5; process 1: (none), 1, 1, 2/3
    assert s["mean"][0] == pytest.approx(1.0) and s["std"][0] == pytest.approx(0.0)
    assert s["mean"][1:] == pytest.approx([1.0, 0.75, (0.5 + 2 / 3) / 2])
    assert s["std"][3] == pytest.approx(np.std([0.5, 2 / 3], ddof=1))
    assert running_statistics(np.full((2, 2), np.nan), every=1)["mean"] == [None, None]


@pytest.fixture(scope="module")
def box_jaw():
    return (
        prepare_object(make_box(), mass_kg=0.3),
        get_hand("parallel_jaw"),
        Grasp(make_pose([0, 0, 0.16], np.diag([1.0, -1.0, -1.0])), {}),
    )


def test_small_real_convergence_run(tmp_path, box_jaw):
    obj, hand, grasp = box_jaw
    s = run_convergence(
        obj, hand, [grasp], tmp_path, settings=TrialSettings(), processes=2, iterations=2, every=1, seed=4
    )
    g = s["grasps"][0]
    assert g["b"]["iterations"] == [1, 2] and len(g["c"]["std"]) == 2
    assert all(0.0 <= v <= 1.0 for v in g["b"]["mean"] + g["c"]["mean"])
    assert _is_png(tmp_path / "convergence.png")
    again = run_convergence(
        obj, hand, [grasp], tmp_path / "again", settings=TrialSettings(), processes=2, iterations=2, every=1, seed=4
    )
    assert again["grasps"] == s["grasps"]  # seeded: identical


def test_small_real_sensitivity_run(tmp_path, box_jaw):
    obj, hand, grasp = box_jaw
    assert UNCERTAINTY_SETTINGS[0] == (5.0, 5.0) and UNCERTAINTY_SETTINGS[8] == (15.0, 15.0)
    base = TrialSettings(breakaway=False, target_joints=(("left_finger_joint", 0.01),))
    assert set(closing_variants(base)) == {"base", "breakaway_on", "joint_limits"}
    s = run_sensitivity(
        obj,
        hand,
        [grasp],
        tmp_path,
        settings=TrialSettings(),
        samples=1,
        uncertainty=[(5.0, 5.0), (15.0, 15.0)],
        measured={0: 1.0},
    )
    assert s["variants"] == ["base", "breakaway_off"]
    assert len(s["cells"]) == 4
    assert all(c["pearson_r"]["dbu"] is None for c in s["cells"])  # one grasp: no correlation
    assert all(c["scores"][0]["dbu"] is not None for c in s["cells"])
    assert _is_png(tmp_path / "sensitivity.png")

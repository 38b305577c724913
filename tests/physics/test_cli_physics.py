"""`graspset trial` / `graspset score` and `evaluate_grasp` with the real dynamic trial (fixed seeds).

Grasps: a Barrett side power grasp on the 595 g cylinder (seed Table I's Fuze bottle), a hand closing on air, and a
parallel-jaw top grasp on the 175 g box.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from service.cli import main
from sim.evaluation import EvaluationCanceled, EvaluationPolicy, candidate_rng, evaluate_grasp
from sim.geometry import invert, make_pose
from sim.grasp import Grasp
from sim.hands import get_hand
from sim.objects import prepare_object
from sim.trial_settings import TrialSettings
from sim.uncertainty import perturbation_matrix
from tests.conftest import make_cylinder

SIDE_ON_Y_CLOSING = np.array([[0, 0, -1], [0, 1, 0], [1, 0, 0]], float)  # hand +Z = object −X, hand Y = object Y
RADIUS = 0.0365
SIDE_GRASP = {"pose": make_pose([RADIUS + 0.005, 0, 0], SIDE_ON_Y_CLOSING).tolist(), "joints": {"spread": 0.0}}
AIR_GRASP = {"pose": make_pose([0, 0, 0.4], np.diag([1.0, -1.0, -1.0])).tolist(), "joints": {}}
TRIAL_KEYS = {
    "measure_b",
    "measure_c",
    "contact_links",
    "lifted",
    "diverged",
    "infeasible",
    "object_pose_in_hand_initial",
    "object_pose_in_hand_final",
    "sim_time_s",
    "wall_time_s",
}
SCORE_KEYS = {
    "dbu",
    "dcu",
    "dbu_se",
    "dcu_se",
    "trials_run",
    "stopped_early",
    "p_success",
    "p_success_ci95",
    "n_infeasible",
    "infeasible_share",
}


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("cli")
    make_cylinder().export(d / "cyl.stl")
    mm = make_cylinder()
    mm.apply_scale(1000.0)
    mm.export(d / "cyl_mm.stl")
    (d / "side.json").write_text(json.dumps(SIDE_GRASP))
    (d / "side_list.json").write_text(json.dumps([SIDE_GRASP]))
    (d / "air_list.json").write_text(json.dumps([AIR_GRASP, AIR_GRASP]))
    return d


def _run(capsys, argv) -> object:
    assert main(argv) == 0
    return json.loads(capsys.readouterr().out)


def test_trial_json_and_frames(files, capsys):
    argv = [
        "trial",
        str(files / "cyl.stl"),
        "--mass",
        "0.595",
        "--hand",
        "barrett",
        "--grasp",
        str(files / "side.json"),
        "--json",
        "--cache-dir",
        str(files / "cache"),
    ]
    out = _run(capsys, argv)
    assert TRIAL_KEYS <= out.keys()
    assert out["measure_b"] in (0.0, 0.5, 1.0) and 0.0 <= out["measure_c"] <= 1.0
    assert isinstance(out["lifted"], bool) and isinstance(out["infeasible"], bool) and out["diverged"] is None
    assert all(isinstance(x, str) for x in out["contact_links"]) and out["perturbation"] is None
    assert out["sim_time_s"] > 0 and out["wall_time_s"] > 0
    # The initial object pose in the hand frame is the inverse of the planned grasp pose (Measure C's reference).
    assert out["approach_start_m"] == 0.0 and out["approach_stop"] == "pre-grasp"
    np.testing.assert_allclose(out["object_pose_in_hand_initial"], invert(np.array(SIDE_GRASP["pose"])), atol=1e-9)
    assert np.array(out["object_pose_in_hand_final"]).shape == (4, 4)
    # This grasp holds the bottle with palm and fingers (issue 2: B = 1, C close to 1).
    assert out["measure_b"] == 1.0 and out["lifted"] and out["measure_c"] > 0.8

    perturbed = _run(capsys, argv + ["--perturb-seed", "7"])
    p = perturbed["perturbation"]
    assert p["seed"] == 7
    obj = prepare_object(make_cylinder(), mass_kg=0.595)
    delta = perturbation_matrix(p["translation_m"], p["rotvec_rad"], obj.com)
    assert (
        perturbed["approach_start_m"] == 0.0 and not perturbed["infeasible"]
    )  # this seed's pose error clears the bottle
    np.testing.assert_allclose(
        perturbed["object_pose_in_hand_initial"], invert(delta @ np.array(SIDE_GRASP["pose"])), atol=1e-9
    )
    assert 0.0 < np.linalg.norm(p["translation_m"]) < 0.05 and np.linalg.norm(p["rotvec_rad"]) > 0.01


def test_score_stops_an_air_grasp_after_the_nominal_trial(files, capsys):
    rows = _run(
        capsys,
        [
            "score",
            str(files / "cyl.stl"),
            "--mass",
            "0.595",
            "--hand",
            "barrett",
            "--grasps",
            str(files / "air_list.json"),
            "--samples",
            "50",
            "--seed",
            "3",
            "--limit",
            "1",
            "--json",
        ],
    )
    assert len(rows) == 1 and SCORE_KEYS <= rows[0].keys()
    assert rows[0]["db"] == 0.0 and rows[0]["stopped_early"] == "nominal" and rows[0]["trials_run"] == 1
    assert rows[0]["dbu"] is None and rows[0]["dcu"] is None


def test_score_is_bit_identical(files, capsys):
    base = ["--mass", "0.595", "--hand", "barrett", "--samples", "2", "--seed", "11", "--json"]
    first = _run(capsys, ["score", str(files / "cyl.stl"), "--grasps", str(files / "side_list.json")] + base)
    again = _run(capsys, ["score", str(files / "cyl.stl"), "--grasps", str(files / "side_list.json")] + base)
    assert first == again
    (row,) = first
    assert SCORE_KEYS <= row.keys() and row["trials_run"] == 3 and row["stopped_early"] is None
    assert row["dbu"] in (0.0, 0.25, 0.5, 0.75, 1.0) and 0.0 <= row["dcu"] <= 1.0
    # Infeasible perturbed trials are left out of the means (issue 8); with two feasible ones there is an SE.
    assert row["n_infeasible"] in (0, 1, 2)
    assert (row["dbu_se"] is not None and row["dbu_se"] >= 0.0) == (row["n_infeasible"] == 0)
    # p = share of the counted perturbed trials that held (B > 0), with its Wilson interval around it.
    counted = 2 - row["n_infeasible"]
    if counted:
        lo, hi = row["p_success_ci95"]
        assert (
            row["p_success"] * counted == pytest.approx(round(row["p_success"] * counted))
            and lo <= row["p_success"] <= hi
        )
    else:
        assert row["p_success"] is None and row["p_success_ci95"] is None


def test_score_reads_acronym_with_its_scale_and_gripper_configuration(files, capsys):
    """A parallel-jaw top grasp on the 175 g box: our JSON file (metres) vs an ACRONYM file (mesh in mm, scale
    0.001)."""
    from sim.grasp_io import write_grasps
    from tests.conftest import make_box

    make_box().export(files / "box.stl")
    mm = make_box()
    mm.apply_scale(1000.0)
    mm.export(files / "box_mm.stl")
    grasp = Grasp(make_pose([0, 0, 0.16], np.diag([1.0, -1.0, -1.0])), {"opening": 0.08})  # fingers close along X
    write_grasps(files / "top.json", [grasp])
    write_grasps(files / "top.h5", [grasp], object_file="box_mm.stl", object_scale=0.001)
    base = ["--mass", "0.175", "--hand", "parallel_jaw", "--samples", "3", "--seed", "4", "--json"]
    ours = _run(capsys, ["score", str(files / "box.stl"), "--grasps", str(files / "top.json")] + base)
    acr = _run(capsys, ["score", str(files / "box_mm.stl"), "--grasps", str(files / "top.h5")] + base)
    assert ours[0]["db"] == 1.0  # two finger pads: a secure hold by the jaw's rule (the seed's count: 0.5)
    # The default 5 cm guarded approach, p_success and all: the same seed gives the same JSON.
    assert _run(capsys, ["score", str(files / "box.stl"), "--grasps", str(files / "top.json")] + base) == ours
    assert ours[0]["p_success"] is not None and len(ours[0]["p_success_ci95"]) == 2
    assert acr[0]["trials_run"] == ours[0]["trials_run"] == 4
    assert acr[0]["db"] == ours[0]["db"] and acr[0]["dbu"] == ours[0]["dbu"]
    assert acr[0]["dcu"] == pytest.approx(ours[0]["dcu"], abs=0.02)
    # Without the scale the millimetre mesh is 1000× too big for the hand frame: rejected as absurd.
    assert (
        main(["score", str(files / "box_mm.stl"), "--grasps", str(files / "top.h5"), "--mesh-scale", "1"] + base) == 2
    )
    assert "absurd-size" in capsys.readouterr().err
    assert (
        main(["score", str(files / "box.stl"), "--grasps", str(files / "top.h5"), "--mass", "0.2", "--hand", "barrett"])
        == 2
    )
    assert "use --hand parallel_jaw" in capsys.readouterr().err


def test_evaluate_grasp_with_the_real_trial_cancels_and_reports(files):
    obj = prepare_object(make_cylinder(), mass_kg=0.595)
    hand = get_hand("barrett")
    grasp = Grasp.from_json(SIDE_GRASP)
    seen = []
    with pytest.raises(EvaluationCanceled) as info:
        evaluate_grasp(
            obj,
            hand,
            grasp,
            settings=TrialSettings(),
            policy=EvaluationPolicy(n_samples=5),
            rng=candidate_rng(1, 0),
            should_stop=lambda: len(seen) >= 1,
            on_trial=lambda i, r: seen.append((i, r)),
        )
    assert [i for i, _ in seen] == [0] and info.value.trials_run == 1
    assert info.value.partial.db == seen[0][1].measure_b == 1.0


@pytest.mark.slow
def test_full_score_follows_the_policy_with_the_real_trial(files):
    obj = prepare_object(make_cylinder(), mass_kg=0.595)
    hand = get_hand("barrett")
    score = evaluate_grasp(
        obj,
        hand,
        Grasp.from_json(SIDE_GRASP),
        settings=TrialSettings(),
        policy=EvaluationPolicy(n_samples=20),
        rng=candidate_rng(5, 0),
    )
    bs = [t.measure_b for t in score.trials]
    if score.stopped_early == "stage2":
        assert score.trials_run == 11 and np.mean(bs) < 0.9
    else:
        assert score.stopped_early is None and score.trials_run == 21 and np.mean(bs[:10]) >= 0.9
    assert score.dbu == pytest.approx(np.mean(bs))
    again = evaluate_grasp(
        obj,
        hand,
        Grasp.from_json(SIDE_GRASP),
        settings=TrialSettings(),
        policy=EvaluationPolicy(n_samples=20),
        rng=candidate_rng(5, 0),
    )
    assert again.to_json()["trials"] == score.to_json()["trials"] and again.dbu == score.dbu

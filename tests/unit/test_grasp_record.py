"""sim.grasp_record: pose encodings against scipy's published convention, standoffs against analytic distances on a
box, the jaw's width from its joints, and the fields of a failed trial."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from sim.geometry import make_pose
from sim.grasp import Grasp
from sim.grasp_record import gripper_width, palm_standoff, pose_from_json, pose_json, trial_outcome
from sim.hands import get_hand
from tests.conftest import make_box
from tests.stand_ins import held_jaw_trial

DOWN = np.diag([1.0, -1.0, -1.0])  # hand +Z along the object's −Z: approaching a top face


def test_pose_json_quaternion_is_scalar_last_with_w_nonnegative():
    T = make_pose([0.1, -0.2, 0.3], Rotation.from_rotvec([0.0, 0.0, math.pi / 2]))
    p = pose_json(T)
    assert p["position_m"] == pytest.approx([0.1, -0.2, 0.3])
    assert p["quaternion_xyzw"] == pytest.approx([0.0, 0.0, math.sin(math.pi / 4), math.cos(math.pi / 4)])
    assert np.array_equal(pose_from_json(p), T)
    # A rotation whose scipy quaternion comes out with w < 0 is flipped to w ≥ 0 (the same rotation).
    R = Rotation.from_quat([0.1, 0.2, 0.3, -0.9])
    q = pose_json(make_pose([0, 0, 0], R))["quaternion_xyzw"]
    assert q[3] > 0 and Rotation.from_quat(q).as_matrix() == pytest.approx(R.as_matrix())


def test_standoff_is_the_palm_face_distance_to_the_surface():
    box = make_box((0.05, 0.09, 0.14))  # top face at z = 0.07
    barrett = get_hand("barrett")  # palm face at the hand origin
    assert palm_standoff(box, barrett, make_pose([0.0, 0.0, 0.10], DOWN)) == pytest.approx(0.03)
    jaw = get_hand("parallel_jaw")  # palm face 66 mm along +Z of the hand origin
    T = make_pose([0.01, 0.0, 0.07 + get_hand("parallel_jaw").palm_z_m + 0.012], DOWN)
    assert palm_standoff(box, jaw, T) == pytest.approx(0.012)
    assert palm_standoff(box, barrett, make_pose([0.2, 0.0, 0.10], DOWN)) is None  # beside the box: the ray misses
    assert palm_standoff(box, barrett, make_pose([0.0, 0.0, 0.10], np.eye(3))) is None  # facing away


def test_jaw_width_is_the_pad_gap_and_other_hands_have_none():
    jaw = get_hand("parallel_jaw")
    for opening in (0.0, 0.03, 0.08):
        q = jaw.initial_joint_positions({"opening": opening})
        assert gripper_width(jaw, q) == pytest.approx(opening)
    assert gripper_width(get_hand("barrett"), get_hand("barrett").initial_joint_positions({})) is None


def test_trial_outcome_of_a_held_and_of_a_failed_trial():
    jaw = get_hand("parallel_jaw")
    held = trial_outcome(jaw, held_jaw_trial())
    assert held["failure"] is None and held["final_width_m"] == pytest.approx(0.023)
    T_ho = pose_from_json(held["object_pose_in_hand_final"])
    assert pose_from_json(held["hand_pose_final"]) @ T_ho == pytest.approx(np.eye(4))
    bad = trial_outcome(jaw, held_jaw_trial(infeasible=True, infeasible_reason="palm touches table", measure_b=0.0))
    assert bad["failure"] == "infeasible: palm touches table"
    assert bad["final_joints"] is None and bad["object_pose_in_hand_final"] is None and bad["hand_pose_final"] is None
    div = trial_outcome(jaw, held_jaw_trial(diverged="object flung"))
    assert div["failure"] == "diverged: object flung" and div["final_width_m"] is None


def test_grasp_record_geometry_without_a_trial():
    from sim.grasp_record import grasp_record

    box = make_box((0.05, 0.09, 0.14))
    T_world_obj = make_pose([0, 0, 0.07], Rotation.from_rotvec([math.pi / 2, 0, 0]))
    hand = get_hand("barrett")
    g = Grasp(make_pose([0.0, 0.0, 0.10], DOWN), {"spread": 0.5})
    rec = grasp_record(hand, g, mesh=box, T_world_obj=T_world_obj, approach_distance_m=0.05, lift_height_m=0.1)
    assert rec["grasp"]["matrix"] == g.pose.tolist()
    assert rec["pre_grasp"]["position_m"] == pytest.approx([0.0, 0.0, 0.15])  # 5 cm back along −approach
    assert rec["approach_direction"] == pytest.approx([0.0, 0.0, -1.0])
    assert rec["standoff_m"] == pytest.approx(0.03)
    # The object rests rotated +90° about x, so its mesh +Y points up: the lift (world +Z) is +Y in the mesh frame.
    assert rec["lift"] == {"direction": pytest.approx([0.0, 1.0, 0.0]), "distance_m": 0.1}
    assert rec["preshape"]["spread"] == 0.5 and rec["pre_grasp_joints"]["f1_spread_joint"] == pytest.approx(0.5)
    assert rec["nominal"] is None and rec["pre_grasp_width_m"] is None


def test_generate_flag_and_job_default_for_per_trial_records():
    from service.cli import build_parser
    from service.cli.jobs import _job_spec
    from worker.spec import JobSettings

    parser = build_parser()
    base = ["generate", "mug.stl", "--mass", "0.08", "--hand", "barrett"]
    assert _job_spec(parser.parse_args(base), 1).records.per_trial is False
    assert _job_spec(parser.parse_args([*base, "--records-per-trial"]), 1).records.per_trial is True
    assert JobSettings.from_stored({}).records.per_trial is False  # bodies stored before the setting: off

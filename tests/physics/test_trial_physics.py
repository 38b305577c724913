"""Known answers of the dynamic trial (issue 2, item 8). Fixed grasps, fixed seeds, default settings."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.engine import DynamicScene, KinematicScene
from sim.geometry import make_pose
from sim.grasp import Grasp
from sim.hands import get_hand
from sim.trial import run_trial
from sim.trial_settings import TrialSettings

from .known_grasps import BARRETT_GRASPS, BARRETT_IN_AIR, BARRETT_TOP_BOX, JAW_TOP_PINCH_BOX, physics_object


def _angle(R0, R1) -> float:
    return math.acos(max(-1.0, min(1.0, (np.trace(R0.T @ R1) - 1.0) / 2.0)))


@pytest.mark.parametrize("name", ["box", "cylinder", "mug"])
def test_untouched_object_rests(name):
    """An object left alone on the table moves < 0.5 mm and < 0.5° in 2 s (default dt, detector, contact geometry)."""
    s = TrialSettings()
    obj = physics_object(name)
    hand = get_hand("barrett")
    scene = DynamicScene(obj, hand, make_pose([0.0, 0.0, 1.0]), hand.initial_joint_positions({}), dt=s.dt,
                         detector=s.detector, matrix_free=s.matrix_free, support_tol_m=s.support_tol_m,
                         piece_tol_m=s.piece_tol_m)
    T0 = scene.object_pose()
    scene.step(int(round(2.0 / s.dt)))
    T1 = scene.object_pose()
    assert np.linalg.norm(T1[:3, 3] - T0[:3, 3]) < 0.0005
    assert math.degrees(_angle(T0[:3, :3], T1[:3, :3])) < 0.5


def test_side_power_grasp_lifts_the_cylinder():
    r = run_trial(physics_object("cylinder"), get_hand("barrett"), BARRETT_GRASPS["cylinder"])
    assert r.diverged is None and not r.infeasible
    assert r.lifted
    assert r.measure_b == 1.0
    assert len(r.contact_links) >= 3
    assert r.measure_c > 0.75
    # The hand really lifted it: the object rose with the hand by about the lift height.
    assert r.object_pose_in_hand_final[:3, 3] == pytest.approx(r.object_pose_in_hand_initial[:3, 3], abs=0.02)


@pytest.mark.parametrize("name, grasp", [("cylinder", BARRETT_GRASPS["cylinder"]), ("box", BARRETT_TOP_BOX)])
def test_power_grasps_lift_and_drop_at_low_friction(name, grasp):
    """A side power grasp of the 595 g cylinder and a top-down grasp of the 175 g box lift (B = 1); at μ = 0.01
    the object slides out of the same grasp."""
    obj = physics_object(name)
    held = run_trial(obj, get_hand("barrett"), grasp)
    assert held.diverged is None and held.lifted and held.measure_b == 1.0
    r = run_trial(obj, get_hand("barrett"), grasp, TrialSettings(mu_hand=0.01))
    assert r.diverged is None
    assert not r.lifted
    assert r.measure_b == 0.0
    assert r.measure_c < 0.6   # slid out of the hand by several centimetres


def test_fingers_closing_on_air_score_zero():
    r = run_trial(physics_object("box"), get_hand("barrett"), BARRETT_IN_AIR)
    assert r.diverged is None and not r.infeasible
    assert r.contact_links == []
    assert r.measure_b == 0.0 and not r.lifted
    # Every finger closed to its proximal limit (140°) or until its fingertip met the palm (F1/F2 reach over the
    # palm toward F3 at spread 0); no link ends inside another (contact depth only).
    for f in ("f1", "f2", "f3"):
        assert math.radians(130) <= r.final_joints[f"{f}_proximal_joint"] <= math.radians(140) + 0.01
    scene = KinematicScene(physics_object("box"), get_hand("barrett"))
    scene.set_hand(BARRETT_IN_AIR.pose, r.final_joints)
    assert all(depth < 0.002 for _, _, depth in scene.self_collisions())


def test_two_link_pinch_scores_half():
    r = run_trial(physics_object("box"), get_hand("parallel_jaw"), JAW_TOP_PINCH_BOX)
    assert r.lifted
    assert r.contact_links == ["left_finger", "right_finger"]
    assert r.measure_b == 0.5


def test_closing_stops_at_the_torque_limit():
    """At the stall the squeeze equals τm through the coupling: for the jaw F_left + F_right = τm (140 N)."""
    hand = get_hand("parallel_jaw")
    r = run_trial(physics_object("box"), hand, JAW_TOP_PINCH_BOX)
    tau_m = hand.motors[0].tau_m
    squeeze = {}
    for side, axis in (("left_finger", np.array([1.0, 0, 0])), ("right_finger", np.array([-1.0, 0, 0]))):
        # force on the object from this finger, along the finger's closing direction (−axis of its joint)
        squeeze[side] = sum(float(-(c.force @ axis)) for c in r.final_contacts if c.link == side)
    assert squeeze["left_finger"] + squeeze["right_finger"] == pytest.approx(tau_m, rel=0.1)
    # A quarter of the torque limit squeezes much less: the closing law, not geometry, sets the force.
    r4 = run_trial(physics_object("box"), hand, JAW_TOP_PINCH_BOX, TrialSettings(tau_m=tau_m / 4))
    total4 = sum(float(-(c.force @ np.array([np.sign(c.point[0]), 0, 0]))) for c in r4.final_contacts)
    assert total4 == pytest.approx(tau_m / 4, rel=0.15)


def test_same_inputs_give_identical_results():
    from sim.uncertainty import sample_perturbation

    obj = physics_object("mug")
    delta = sample_perturbation(np.random.default_rng(7), 0.005, math.radians(5), com=obj.com)
    a = run_trial(obj, get_hand("barrett"), BARRETT_GRASPS["mug"], perturbation=delta).to_json()
    b = run_trial(obj, get_hand("barrett"), BARRETT_GRASPS["mug"], perturbation=delta).to_json()
    a.pop("wall_time_s"), b.pop("wall_time_s")
    assert a == b


def test_default_settings_match_the_reference_setting():
    """The default (dt 0.5 ms, 100 Hz controller, reduced contact hulls) gives the same B as the reference (dt 0.5 ms,
    control every step, full collision pieces) on the test grasps; C within 0.15 (measured 0.06–0.13 with the
    BH8-280 mesh links: under the reference the closing runs to the 2 s timeout while the object creeps in the
    hand, the default stops at the stall)."""
    hand = get_hand("barrett")
    for name, grasp in [*BARRETT_GRASPS.items(), ("box", BARRETT_TOP_BOX)]:
        obj = physics_object(name)
        d = run_trial(obj, hand, grasp, TrialSettings())
        ref = run_trial(obj, hand, grasp, TrialSettings.reference())
        assert d.diverged is None and ref.diverged is None
        assert d.measure_b == ref.measure_b == 1.0, name
        assert abs(d.measure_c - ref.measure_c) < 0.15, name


def test_unstable_setting_is_reported_as_diverged():
    """A 10 ms step with a 15× closing speed and a 100 N·m motor drives the fingers deep into the mug."""
    s = TrialSettings(dt=0.01, control_every=1, v0=30.0, tau_m=100.0)
    r = run_trial(physics_object("mug"), get_hand("barrett"), BARRETT_GRASPS["mug"], s)
    assert r.diverged is not None and ("penetration" in r.diverged or "flung" in r.diverged)
    assert r.measure_b == 0.0 and r.measure_c == 0.0 and not r.lifted


def test_initial_interpenetration_is_infeasible_not_simulated():
    """Palm 2 cm inside the cylinder: a back-off of at most 1 cm does not clear it → infeasible, nothing simulated."""
    g = BARRETT_GRASPS["cylinder"]
    T = g.pose.copy()
    T[:3, 3] += 0.03 * T[:3, 2]
    r = run_trial(physics_object("cylinder"), get_hand("barrett"), Grasp(T, g.joints), TrialSettings(backoff_max_m=0.01))
    assert r.infeasible and r.infeasible_reason and "palm" in r.infeasible_reason
    assert r.sim_time_s == 0.0 and r.measure_b == 0.0


def test_backoff_clears_a_shallow_start():
    """Palm 3 mm inside the cylinder: backed off along −Z of the hand, then simulated."""
    g = BARRETT_GRASPS["cylinder"]
    T = g.pose.copy()
    T[:3, 3] += 0.013 * T[:3, 2]
    r = run_trial(physics_object("cylinder"), get_hand("barrett"), Grasp(T, g.joints))
    assert not r.infeasible
    assert 0.003 <= r.backoff_m <= 0.02
    assert r.sim_time_s > 0.5


def test_coupling_and_target_joint_angles_in_free_closing():
    """In free air the distal follows 0.3214 × proximal (HERB mimic); a target angle stops the proximal there."""
    hand = get_hand("barrett")
    r = run_trial(physics_object("box"), hand, BARRETT_IN_AIR,
                  TrialSettings(target_joints=(("f3_proximal_joint", 0.5), ("f1_proximal_joint", 1.2)),
                                lift_height_m=0.0, hold_s=0.0))
    q = r.final_joints
    assert q["f3_proximal_joint"] == pytest.approx(0.5, abs=0.01)
    assert q["f3_distal_joint"] == pytest.approx(0.5 * 45 / 140, abs=0.02)
    assert q["f1_proximal_joint"] == pytest.approx(1.2, abs=0.01)
    assert q["f1_distal_joint"] == pytest.approx(1.2 * 45 / 140, abs=0.02)
    # F2 closes fully and its fingertip meets the palm, which may trip its clutch; the fingers held at targets do not.
    assert not {"f1", "f3"} & set(r.breakaway_fingers)


def test_breakaway_trips_on_a_blocked_proximal_and_can_be_disabled():
    obj = physics_object("cylinder")
    hand = get_hand("barrett")
    on = run_trial(obj, hand, BARRETT_GRASPS["cylinder"])
    off = run_trial(obj, hand, BARRETT_GRASPS["cylinder"], TrialSettings(breakaway=False))
    assert on.breakaway_fingers          # the proximal links meet the cylinder first
    # After break-away the distal closed further than its coupled 0.3214 × proximal.
    f = on.breakaway_fingers[0]
    ratio = 45 / 140
    assert on.final_joints[f"{f}_distal_joint"] > on.final_joints[f"{f}_proximal_joint"] * ratio + 0.05
    assert off.breakaway_fingers == []
    assert off.final_joints[f"{f}_distal_joint"] == pytest.approx(off.final_joints[f"{f}_proximal_joint"] * ratio,
                                                                  abs=0.03)

"""The closing phase of the trial: finger joints follow their published coupling from a joint limit, the free part
of the closing swept kinematically agrees with simulating it, and the closing ends when every motor has stopped."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.approach import sweep_free_closing
from sim.engine import DynamicScene, KinematicScene
from sim.hands import get_hand
from sim.trial import run_trial
from sim.trial_settings import TrialSettings

from .known_grasps import BARRETT_GRASP_SETS, BARRETT_GRASPS, BARRETT_IN_AIR, physics_object

# HERB bh280.urdf.xacro: proximal 0–140°, distal mimics 0.3214 × proximal (45/140), distal limit 48°.
PROXIMAL_MAX_RAD = math.radians(140.0)
DISTAL_RATIO = 45.0 / 140.0


def test_a_finger_joint_resting_on_its_lower_limit_follows_a_closing_command():
    """DART replaces a joint's servo row by its limit row while the position is past the limit: a Barrett distal
    left at −2e-15 rad by a step with a zero command never moved again (it stayed at 0 while its proximal closed
    to 140°). Now it follows: 1 rad/s for 10 ms moves it 10 mrad."""
    hand = get_hand("barrett")
    scene = DynamicScene(
        physics_object("mug"),
        hand,
        np.asarray(BARRETT_IN_AIR.pose),
        hand.initial_joint_positions(hand.resolve_joints({})),
        dt=0.0005,
    )
    prox = np.array([j.endswith("proximal_joint") for j in scene.finger_joints])
    limits = np.where(prox, 0.5, 1.556)  # the trial's split of τm = 1 N·m over proximal and distal
    scene.set_finger_servo(np.where(prox, 2.0, 0.0), limits)
    scene.step(20)
    q0 = scene.finger_positions()
    scene.set_finger_servo(np.where(prox, 2.0, 1.0), limits)
    scene.step(20)
    moved = scene.finger_positions() - q0
    assert moved[~prox] == pytest.approx(np.full((~prox).sum(), 0.010), abs=1e-3)


def test_closing_on_air_ends_with_the_published_coupling():
    """F3 (no spread joint, nothing in its way) closes on air to the proximal limit, 140°, with its distal at
    0.3214 × 140° = 45° (below the distal's own 48° limit): the mimic of the published description, simulated
    step by step."""
    r = run_trial(physics_object("mug"), get_hand("barrett"), BARRETT_IN_AIR, TrialSettings(free_closing="simulated"))
    assert r.final_joints["f3_proximal_joint"] == pytest.approx(PROXIMAL_MAX_RAD, abs=1e-3)
    assert r.final_joints["f3_distal_joint"] == pytest.approx(DISTAL_RATIO * PROXIMAL_MAX_RAD, abs=0.01)


def test_swept_free_closing_agrees_with_simulating_it_on_air():
    """Closing on air touches nothing but the hand itself: sweeping it gives the simulated phase times (to one
    controller period) and final joints (to 0.01 rad)."""
    obj, hand = physics_object("mug"), get_hand("barrett")
    kin = run_trial(obj, hand, BARRETT_IN_AIR, TrialSettings(free_closing="kinematic", end_when_decided=False))
    sim = run_trial(obj, hand, BARRETT_IN_AIR, TrialSettings(free_closing="simulated", end_when_decided=False))
    period = TrialSettings().control_dt
    for phase in ("lift", "hold"):
        assert kin.phase_times_s[phase] == pytest.approx(sim.phase_times_s[phase], abs=period + 1e-9)
    for name, q in sim.final_joints.items():
        assert kin.final_joints[name] == pytest.approx(q, abs=0.01), name


def test_free_closing_sweep_stops_one_period_before_the_first_touch():
    """On the cylinder side grasp the sweep's last configuration is collision-free and one controller period later
    a finger touches the cylinder."""
    obj, hand, grasp = physics_object("cylinder"), get_hand("barrett"), BARRETT_GRASPS["cylinder"]
    scene = KinematicScene(obj, hand)
    q0 = hand.initial_joint_positions(hand.resolve_joints(grasp.joints))
    names = hand.finger_joint_names()
    motors = [(m.couplings, m.v0) for m in hand.motors]
    bounds = {n: (hand.joint(n).lower, hand.joint(n).upper) for n in names}
    period = 0.01
    t, q = sweep_free_closing(scene, np.asarray(grasp.pose), q0, motors, bounds, period, 2.0)
    assert 0.0 < t < 2.0
    scene.set_hand(np.asarray(grasp.pose), {**q0, **q})
    assert not scene.in_collision()
    later = {j: q[j] + r * v0 * period for couplings, v0 in motors for j, r in couplings}
    scene.set_hand(np.asarray(grasp.pose), {**q0, **later})
    assert scene.in_collision()
    for couplings, _ in motors:  # the coupling holds along the sweep
        (j0, r0), (j1, r1) = couplings
        assert q[j1] - q0[j1] == pytest.approx((r1 / r0) * (q[j0] - q0[j0]), abs=1e-9)


def test_closing_ends_once_every_motor_has_stopped():
    """On the mug side grasp a fingertip creeps along the surface in stick-slip after the motors first reach τm;
    the lift starts once every motor has stopped (measured 1.8 s) rather than at the 2 s closing timeout."""
    r = run_trial(physics_object("mug"), get_hand("barrett"), BARRETT_GRASPS["mug"], TrialSettings())
    assert r.measure_b == 1.0
    assert r.phase_times_s["lift"] < TrialSettings().close_timeout_s - 0.05


@pytest.mark.parametrize("case", ["in-air", "box-slips-at-mu-0.01"])
def test_a_decided_drop_ends_early_with_the_scores_of_the_full_run(case):
    """A dropped trial stops once the hand is a C limit (5 cm) from the object, which rests still on the table and
    untouched: B, C and C's maximum equal those of running lift and hold to the end (the hand only translates)."""
    hand = get_hand("barrett")
    obj, grasp, s = physics_object("mug"), BARRETT_IN_AIR, TrialSettings()
    if case != "in-air":
        obj, grasp, s = physics_object("box"), BARRETT_GRASPS["box"], TrialSettings(mu_hand=0.01)
    early = run_trial(obj, hand, grasp, s)
    full = run_trial(obj, hand, grasp, s.replace(end_when_decided=False))
    assert early.measure_b == full.measure_b == 0.0
    assert early.measure_c == pytest.approx(full.measure_c, abs=1e-4)
    assert early.measure_c_max == pytest.approx(full.measure_c_max, abs=1e-4)
    assert "decided" in early.phase_times_s and early.sim_time_s < full.sim_time_s - 0.05


@pytest.mark.parametrize("index", [0, 3])
def test_a_held_trial_still_in_the_hand_ends_early_with_the_scores_of_the_full_hold(index):
    """A held trial stops during the hold once the object has risen, has been touched by the same links over a whole
    contact window inside the hold and is still (under 1 mm/s and 0.01 rad/s): B equals the full run's and C differs
    by what the object creeps in the rest of the 0.1 s hold (measured on these cylinder grasps: ≤ 1e-4, also with the
    friction ratio scaled by 1 ± 4e-16). Not grasp 2: its cylinder chatters in the hand, so whether a still moment
    falls inside the hold flips with rounding-level changes (ratio × (1 + 4e-16): lift at 1.43 s instead of 1.22 s),
    and when it does C may differ from the full hold's by up to 7.7e-3."""
    obj, hand = physics_object("cylinder"), get_hand("barrett")
    grasp = BARRETT_GRASP_SETS["cylinder"][index]
    early = run_trial(obj, hand, grasp, TrialSettings())
    full = run_trial(obj, hand, grasp, TrialSettings(end_when_decided=False))
    assert early.measure_b == full.measure_b == 1.0
    assert "decided" in early.phase_times_s and early.sim_time_s < full.sim_time_s
    assert early.measure_c == pytest.approx(full.measure_c, abs=5e-3)
    assert early.measure_c_max == pytest.approx(full.measure_c_max, abs=5e-3)

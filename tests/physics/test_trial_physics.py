"""Known answers of the dynamic trial (issue 2, item 8). Fixed grasps, fixed seeds, default settings."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.engine import DynamicScene, KinematicScene
from sim.geometry import invert, make_pose
from sim.grasp import Grasp
from sim.hands import get_hand
from sim.objects import prepare_object
from sim.trial import run_trial
from sim.trial_settings import TrialSettings
from tests.conftest import make_cylinder

from .known_grasps import (
    BARRETT_GRASPS,
    BARRETT_IN_AIR,
    BARRETT_TOP_BOX,
    JAW_TOP_PINCH_BOX,
    OFF_M,
    barrett_side_grasp,
    physics_object,
)


def _angle(R0, R1) -> float:
    return math.acos(max(-1.0, min(1.0, (np.trace(R0.T @ R1) - 1.0) / 2.0)))


@pytest.mark.parametrize("name", ["box", "cylinder", "mug"])
def test_untouched_object_rests(name):
    """An object left alone on the table moves < 0.5 mm and < 0.5° in 2 s (default dt, detector, contact geometry)."""
    s = TrialSettings()
    obj = physics_object(name)
    hand = get_hand("barrett")
    scene = DynamicScene(
        obj,
        hand,
        make_pose([0.0, 0.0, 1.0]),
        hand.initial_joint_positions({}),
        dt=s.dt,
        detector=s.detector,
        matrix_free=s.matrix_free,
        support_tol_m=s.support_tol_m,
        piece_tol_m=s.piece_tol_m,
    )
    T0 = scene.object_pose()
    scene.step(int(round(2.0 / s.dt)))
    T1 = scene.object_pose()
    assert np.linalg.norm(T1[:3, 3] - T0[:3, 3]) < 0.0005
    assert math.degrees(_angle(T0[:3, :3], T1[:3, :3])) < 0.5


def test_side_power_grasp_lifts_the_cylinder():
    r = run_trial(physics_object("cylinder"), get_hand("barrett"), BARRETT_GRASPS["cylinder"], TrialSettings())
    assert r.diverged is None and not r.infeasible
    assert r.lifted
    assert r.measure_b == 1.0
    assert len(r.contact_links) >= 3 and "palm" in r.contact_links
    # A power grasp pulls the cylinder onto the palm across the planned 14.4 mm clearance (known_grasps.OFF_M):
    # C's position term alone drops to about 1 − 14.4/50 = 0.71 of its weight.
    assert r.measure_c > 0.65
    # The hand really lifted it: the object rose with the hand by about the lift height.
    assert r.object_pose_in_hand_final[:3, 3] == pytest.approx(r.object_pose_in_hand_initial[:3, 3], abs=0.025)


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
    assert r.measure_c < 0.6  # slid out of the hand by several centimetres


def test_fingers_closing_on_air_score_zero():
    r = run_trial(physics_object("box"), get_hand("barrett"), BARRETT_IN_AIR, TrialSettings())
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


def test_two_pad_pinch_is_a_secure_hold_for_the_jaw():
    """Issue 8: the jaw's hold rule gives a lifted two-pad pinch B = 1 (the seed's link count would give 0.5)."""
    r = run_trial(physics_object("box"), get_hand("parallel_jaw"), JAW_TOP_PINCH_BOX)
    assert r.lifted
    assert r.contact_links == ["left_finger", "right_finger"]
    assert r.measure_b == 1.0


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
    a = run_trial(obj, get_hand("barrett"), BARRETT_GRASPS["mug"], TrialSettings(), perturbation=delta).to_json()
    b = run_trial(obj, get_hand("barrett"), BARRETT_GRASPS["mug"], TrialSettings(), perturbation=delta).to_json()
    a.pop("wall_time_s"), b.pop("wall_time_s")
    assert a == b


def test_default_settings_match_the_reference_setting():
    """The default (dt 0.5 ms, 100 Hz controller, reduced contact hulls, free closing swept) gives the same B as the
    reference (dt 0.5 ms, control every step, full collision pieces, every step simulated) on the test grasps (the
    top-down box, the cylinder and mug side grasps), and C within 0.1 on the side grasps (measured 0.03 cylinder,
    0.02 mug). The top-down box grasp is chaotic (over perturbed draws the default gives the reference's B on 78 %,
    mean |ΔC| 0.11; docs/breakaway.md): its C within 0.25 (measured 0.21). ``benchmarks/closing_law_rate.py``
    compares the two over perturbed trials."""
    hand = get_hand("barrett")
    for name, grasp in BARRETT_GRASPS.items():
        obj = physics_object(name)
        d = run_trial(obj, hand, grasp, TrialSettings())
        ref = run_trial(obj, hand, grasp, TrialSettings.reference())
        assert d.diverged is None and ref.diverged is None
        assert d.measure_b == ref.measure_b == 1.0, name
        assert abs(d.measure_c - ref.measure_c) < (0.25 if name == "box" else 0.1), name


def _motor_loads(obj, hand, r) -> dict[str, float]:
    """Each motor's load τ = −Σ r·g (N·m, seed eq. 1) from a trial's final object contacts, with the hand put back
    where the trial ended (the contact forces act on the object; the links feel the opposite)."""
    scene = DynamicScene(obj, hand, invert(r.object_pose_in_hand_final), r.final_joints, dt=0.0005)
    T = scene.object_pose()
    cs = [c for c in r.final_contacts if c.other == "object"]
    pts = np.array([T[:3, :3] @ c.point + T[:3, 3] for c in cs])
    forces = np.array([-(T[:3, :3] @ c.force) for c in cs])
    g = scene.joint_loads([c.link for c in cs], pts, forces)
    return {m.finger: -sum(ratio * g[scene.finger_joints.index(j)] for j, ratio in m.couplings) for m in hand.motors}


def test_a_stalled_barrett_finger_squeezes_with_its_torque_limit():
    """Seed eq. 1: a finger stops closing when its motor's load reaches τm (1 N·m [BWIKI]), whichever link carries
    it. On the cylinder side grasp (break-away off, no lift, so that only the squeeze loads the fingers) every motor
    ends at 0.9–1.05 τm, F3 with only its proximal link touching. Splitting τm evenly over a finger's two joints (the
    model before) left them at 0.50–0.62 τm: a proximal alone could push with τm/2 only."""
    obj, hand = physics_object("cylinder"), get_hand("barrett")
    s = TrialSettings(breakaway=False, lift_height_m=0.0, hold_s=0.2)
    r = run_trial(obj, hand, BARRETT_GRASPS["cylinder"], s)
    tau_m = hand.motors[0].tau_m
    loads = _motor_loads(obj, hand, r)
    assert all(0.9 * tau_m <= tau <= 1.05 * tau_m for tau in loads.values()), loads
    assert {c.link for c in r.final_contacts if c.link.startswith("f3")} == {"f3_proximal"}
    even = _motor_loads(obj, hand, run_trial(obj, hand, BARRETT_GRASPS["cylinder"], s.replace(torque_split="even")))
    assert all(tau < 0.7 * tau_m for tau in even.values()), even


def test_unstable_setting_is_reported_as_diverged():
    """A 10 ms step with a 15× closing speed and a 100 N·m motor drives the fingers deep into the mug."""
    s = TrialSettings(dt=0.01, control_every=1, v0=30.0, tau_m=100.0)
    r = run_trial(physics_object("mug"), get_hand("barrett"), BARRETT_GRASPS["mug"], s)
    assert r.diverged is not None and ("penetration" in r.diverged or "flung" in r.diverged)
    assert r.measure_b == 0.0 and r.measure_c == 0.0 and not r.lifted


def test_a_retreat_pose_that_collides_is_infeasible_not_simulated():
    """Palm 3.5 cm inside the cylinder (3 cm past the 5 mm standoff): retreated 1 cm it is still 2.5 cm inside →
    infeasible, nothing simulated, and the reason names the retreat and the palm."""
    g = BARRETT_GRASPS["cylinder"]
    T = g.pose.copy()
    T[:3, 3] += 0.03 * T[:3, 2]
    r = run_trial(
        physics_object("cylinder"), get_hand("barrett"), Grasp(T, g.joints), TrialSettings(approach_distance_m=0.01)
    )
    assert (
        r.infeasible
        and r.infeasible_reason.startswith("retreat pose 10 mm back collides")
        and "palm" in r.infeasible_reason
    )
    assert r.sim_time_s == 0.0 and r.measure_b == 0.0 and r.approach_stop == "none"


def _jaw_shifted_onto_the_box_top(dx_m: float) -> Grasp:
    T = JAW_TOP_PINCH_BOX.pose.copy()
    T[0, 3] += dx_m
    return Grasp(T, JAW_TOP_PINCH_BOX.joints)


def test_a_start_inside_the_object_approaches_from_outside_and_stops_on_contact():
    """The jaw's top pinch moved 2 cm along the closing axis puts the right finger (inner face x = −20 mm, 12 mm
    thick) 3 cm deep into the box's −X wall (x = −25 mm): without a retreat it is infeasible (as the old 2 cm back-off
    was: the fingertip is 3 cm down). Retreated 5 cm it is clear; the guarded move lands the finger on the box top and
    stops on the force threshold about 3 cm short of the pre-grasp (the fingertip was planned 3 cm below the top)."""
    obj, hand = physics_object("box"), get_hand("parallel_jaw")
    g = _jaw_shifted_onto_the_box_top(0.02)
    assert run_trial(obj, hand, g, TrialSettings(approach_distance_m=0.0)).infeasible
    r = run_trial(obj, hand, g, TrialSettings())
    assert not r.infeasible and r.diverged is None
    assert r.approach_stop == "force"
    assert r.approach_shortfall_m == pytest.approx(0.03, abs=0.004)
    assert 0.0 < r.approach_start_m <= 0.05 and r.phase_times_s["close"] > 0.0


def test_the_approach_pushes_an_object_in_the_way():
    """Jaw approaching the box's 5 × 14 cm face horizontally with its body planned 1 cm inside the face: the swept
    path stops 0–2.5 mm before contact (one sweep step plus the detector margin), and the guarded move pushes the 175 g
    box (friction ≈ 0.5 N, far below the 5 N threshold) about 1 cm along the approach to reach the pre-grasp."""
    obj, hand = physics_object("box"), get_hand("parallel_jaw")
    zh = np.array([0.0, -1.0, 0.0])  # approach toward the box's +Y face (y = +45 mm)
    xh = np.array([1.0, 0.0, 0.0])  # fingers close along the 5 cm side
    body_front = 0.066  # hand body front face along hand +Z (franka_description hand.stl top)
    g = Grasp(
        make_pose([0.0, 0.045 + body_front - 0.01, 0.0], np.column_stack([xh, np.cross(zh, xh), zh])), {"opening": 0.08}
    )
    s = TrialSettings(lift_height_m=0.0, hold_s=0.0, close_timeout_s=0.05)
    r = run_trial(obj, hand, g, s)
    assert not r.infeasible and r.diverged is None
    assert r.approach_stop == "pre-grasp" and r.approach_shortfall_m < 1e-4
    assert 0.01 <= r.approach_start_m <= 0.0125
    # The object moved ≈ 1 cm along the approach (object −Y) relative to the planned relative pose.
    moved = r.object_pose_in_hand_final[:3, 3] - r.object_pose_in_hand_initial[:3, 3]
    assert moved[2] == pytest.approx(0.01, abs=0.002)


def test_coupling_and_target_joint_angles_in_free_closing():
    """In free air the distal follows 0.3214 × proximal (HERB mimic); a target angle stops the proximal there."""
    hand = get_hand("barrett")
    r = run_trial(
        physics_object("box"),
        hand,
        BARRETT_IN_AIR,
        TrialSettings(
            target_joints=(("f3_proximal_joint", 0.5), ("f1_proximal_joint", 1.2)), lift_height_m=0.0, hold_s=0.0
        ),
    )
    q = r.final_joints
    assert q["f3_proximal_joint"] == pytest.approx(0.5, abs=0.01)
    assert q["f3_distal_joint"] == pytest.approx(0.5 * 45 / 140, abs=0.02)
    assert q["f1_proximal_joint"] == pytest.approx(1.2, abs=0.01)
    assert q["f1_distal_joint"] == pytest.approx(1.2 * 45 / 140, abs=0.02)
    # F2 closes fully and its fingertip meets the palm, which may trip its clutch; the fingers held at targets do not.
    assert not {"f1", "f3"} & set(r.breakaway_fingers)


def test_breakaway_trips_on_a_blocked_proximal_and_can_be_disabled():
    """The side power grasp of the cylinder blocks the proximal links and trips every clutch; the fingers have
    wrapped it by then, so the distals stay put. The worm drive locks a tripped proximal (BH8-280 manual; GraspIt's
    ``BreakAwayDOF`` keeps it at its trip angle): its own distal must not push it back open, so each proximal ends
    where it ends with the clutch disabled (before the tripped hold exceeded the distal's torque, the distals pushed
    them 0.05–0.08 rad open)."""
    obj = physics_object("cylinder")
    hand = get_hand("barrett")
    on = run_trial(obj, hand, BARRETT_GRASPS["cylinder"], TrialSettings())
    off = run_trial(obj, hand, BARRETT_GRASPS["cylinder"], TrialSettings(breakaway=False))
    assert sorted(on.breakaway_fingers) == ["f1", "f2", "f3"]
    assert off.breakaway_fingers == []
    assert on.lifted and off.lifted
    for f in ("f1", "f2", "f3"):
        assert on.final_joints[f"{f}_proximal_joint"] == pytest.approx(
            off.final_joints[f"{f}_proximal_joint"], abs=0.015
        )


def test_after_breakaway_the_distal_closes_on_to_its_limit():
    """A 15 mm rod blocks the proximal links only: after the trip the distals close on past the 0.3214 × proximal
    coupling to their 48° limit (HERB bh280.urdf: distal upper 0.8378 rad); with the clutch disabled
    they stay coupled."""
    rod = prepare_object(make_cylinder(radius=0.015), mass_kg=0.1, mu_hand=0.5, mu_table=0.3, name="rod")
    hand = get_hand("barrett")
    g = barrett_side_grasp(0.015 + OFF_M, 0.0, 0.0, 0.0)
    on = run_trial(rod, hand, g, TrialSettings())
    off = run_trial(rod, hand, g, TrialSettings(breakaway=False))
    ratio = 45 / 140
    assert on.breakaway_fingers and off.breakaway_fingers == []
    for f in on.breakaway_fingers:
        assert on.final_joints[f"{f}_distal_joint"] == pytest.approx(math.radians(48), abs=0.01)
        assert on.final_joints[f"{f}_distal_joint"] > on.final_joints[f"{f}_proximal_joint"] * ratio + 0.05
    for f in ("f1", "f2", "f3"):
        assert off.final_joints[f"{f}_distal_joint"] == pytest.approx(
            off.final_joints[f"{f}_proximal_joint"] * ratio, abs=0.03
        )


def test_paper_profile_uses_each_grasps_targets_and_no_breakaway():
    """Seed V-A's settings: a grasp's own target (F3 proximal 0.5 rad) stops F3 there in free air under the "paper"
    profile and is ignored by the default profile (F3 closes to its 140° limit); the paper profile never trips the
    break-away on the cylinder grasp that trips it by default (test above)."""
    hand = get_hand("barrett")
    g = Grasp(BARRETT_IN_AIR.pose, BARRETT_IN_AIR.joints, targets={"f3_proximal_joint": 0.5})
    quick = {"lift_height_m": 0.0, "hold_s": 0.0}
    paper = run_trial(physics_object("box"), hand, g, TrialSettings.profile("paper", **quick))
    default = run_trial(physics_object("box"), hand, g, TrialSettings.profile("default", **quick))
    assert paper.final_joints["f3_proximal_joint"] == pytest.approx(0.5, abs=0.01)
    assert default.final_joints["f3_proximal_joint"] == pytest.approx(math.radians(140), abs=0.02)
    cyl = run_trial(physics_object("cylinder"), hand, BARRETT_GRASPS["cylinder"], TrialSettings.profile("paper"))
    assert cyl.breakaway_fingers == []


def test_perturbed_starts_inside_the_object_become_feasible_approaches():
    """The jaw's top pinch under 5 mm / 5° errors, the first 100 draws of candidate_rng(8, 0) (what a score run with
    seed 8 uses for grasp 0): draws 1, 51 and 89 put a finger inside the box at the pre-grasp (infeasible without a
    retreat, and under the old ≤ 2 cm back-off too: the fingertips are 3 cm down the sides). With the default 5 cm
    retreat every draw is feasible; draw 1 approaches from outside, is simulated, and gives identical JSON twice."""
    from sim.approach import sweep_approach
    from sim.engine import KinematicScene
    from sim.evaluation import candidate_rng
    from sim.uncertainty import perturbation_matrix, sample_error

    obj, hand = physics_object("box"), get_hand("parallel_jaw")
    scene, joints = KinematicScene(obj, hand), hand.resolve_joints(JAW_TOP_PINCH_BOX.joints)
    rng = candidate_rng(8, 0)
    deltas = [perturbation_matrix(*sample_error(rng, 0.005, math.radians(5)), obj.com) for _ in range(100)]
    inside = [
        i + 1
        for i, d in enumerate(deltas)
        if sweep_approach(scene, d @ JAW_TOP_PINCH_BOX.pose, joints, 0.0, 0.002).infeasible
    ]
    assert inside == [1, 51, 89]
    d = TrialSettings()
    assert not any(
        sweep_approach(scene, x @ JAW_TOP_PINCH_BOX.pose, joints, d.approach_distance_m, d.approach_step_m).infeasible
        for x in deltas
    )
    a = run_trial(obj, hand, JAW_TOP_PINCH_BOX, perturbation=deltas[0])
    assert not a.infeasible and a.diverged is None and a.sim_time_s > 0 and a.approach_start_m > 0.02
    b = run_trial(obj, hand, JAW_TOP_PINCH_BOX, perturbation=deltas[0])
    ja, jb = a.to_json(), b.to_json()
    ja.pop("wall_time_s"), jb.pop("wall_time_s")
    assert ja == jb

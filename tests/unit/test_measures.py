"""Measures B and C (seed III-B), the closing law (eq. 1) and the lift profile — known answers."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from sim.errors import InvalidSettings
from sim.geometry import make_pose
from sim.measures import C_LIMIT_M, C_LIMIT_RAD, deviation_score, measure_b, measure_c, pose_deviation
from sim.trial import closing_speed, lift_duration, lift_velocity
from sim.trial_settings import TrialSettings


def test_measure_b_three_step_score():
    assert measure_b(0) == 0.0
    assert measure_b(1) == 0.0
    assert measure_b(2) == 0.5
    assert measure_b(3) == 1.0
    assert measure_b(7) == 1.0
    assert measure_b(5, held=False) == 0.0


def test_measure_b_follows_each_hands_hold_rule():
    """Barrett: the seed's rule (≥ 3 links → 1, 2 → 0.5, whatever links). Parallel jaw: both pads → 1 (with or
    without the body), one pad + body → 0.5, one pad alone → 0; a dropped object → 0 for both."""
    from sim.hands import get_hand
    from sim.measures import SEED_HOLD_RULE

    barrett, jaw = get_hand("barrett"), get_hand("parallel_jaw")
    assert barrett.hold_rule == SEED_HOLD_RULE
    b = barrett.hold_rule
    assert measure_b(["palm", "f1_proximal", "f3_distal"], rule=b) == 1.0
    assert measure_b(["f1_proximal", "f1_distal"], rule=b) == 0.5  # one finger, two links: may dangle
    assert measure_b(["f3_distal"], rule=b) == 0.0
    assert measure_b(["palm", "f1_proximal", "f3_distal"], held=False, rule=b) == 0.0
    j = jaw.hold_rule
    assert set(j.full_requires) <= set(jaw.link_names)
    assert measure_b(["left_finger", "right_finger"], rule=j) == 1.0  # the two-pad pinch (seed rule: 0.5)
    assert measure_b(["hand", "left_finger", "right_finger"], rule=j) == 1.0
    assert measure_b(["hand", "left_finger"], rule=j) == 0.5
    assert measure_b(["right_finger"], rule=j) == 0.0 and measure_b(["hand"], rule=j) == 0.0
    assert measure_b(["left_finger", "right_finger"], held=False, rule=j) == 0.0
    assert measure_b(["left_finger", "right_finger"]) == 0.5  # the seed's count for comparison
    with pytest.raises(ValueError):
        measure_b(2, rule=j)


def test_seed_limits():
    assert C_LIMIT_M == 0.05 and C_LIMIT_RAD == pytest.approx(math.radians(30))


def test_pose_deviation_known_answers():
    com = np.array([0.0, 0.0, 0.05])
    T0 = make_pose([0.1, 0.0, 0.0])
    T1 = make_pose([0.1, 0.02, 0.0])
    dp, dr = pose_deviation(T0, T1, com)
    assert dp == pytest.approx(0.02) and dr == pytest.approx(0.0, abs=1e-12)
    # Rotating about the COM moves the COM not at all.
    R = Rotation.from_rotvec([0.0, 0.3, 0.0])
    T2 = make_pose(T0[:3, 3] + com - R.apply(com), R)
    dp, dr = pose_deviation(T0, T2, com)
    assert dp == pytest.approx(0.0, abs=1e-12) and dr == pytest.approx(0.3)


def test_pose_deviation_is_frame_invariant():
    rng = np.random.default_rng(3)
    com = np.array([0.01, -0.02, 0.03])
    T0 = make_pose(rng.normal(size=3) * 0.1, Rotation.from_rotvec(rng.normal(size=3)))
    T1 = make_pose(rng.normal(size=3) * 0.1, Rotation.from_rotvec(rng.normal(size=3)))
    H = make_pose(rng.normal(size=3), Rotation.from_rotvec(rng.normal(size=3)))  # another hand frame
    a = pose_deviation(T0, T1, com)
    b = pose_deviation(H @ T0, H @ T1, com)
    assert a == pytest.approx(b)


def test_measure_c_averages_the_two_scores():
    assert deviation_score(0.0, 0.05) == 1.0
    assert deviation_score(0.025, 0.05) == pytest.approx(0.5)
    assert deviation_score(0.06, 0.05) == 0.0
    assert measure_c(0.0, 0.0) == 1.0
    assert measure_c(0.025, 0.0) == pytest.approx(0.75)
    assert measure_c(0.0, math.radians(15)) == pytest.approx(0.75)
    assert measure_c(1.0, 1.0) == 0.0


def test_closing_law_falls_linearly_and_stops_at_tau_m():
    v0, tau_m = 2.0, 1.0
    taus = np.linspace(0.0, 0.99, 12)
    v = np.array([closing_speed(t, v0, tau_m) for t in taus])
    np.testing.assert_allclose(v, v0 * (1 - taus / tau_m))
    assert np.allclose(np.diff(v) / np.diff(taus), -v0 / tau_m)
    assert closing_speed(tau_m, v0, tau_m) == 0.0
    assert closing_speed(5.0, v0, tau_m) == 0.0
    assert closing_speed(-1.0, v0, tau_m) == v0  # a pulling load never speeds the motor past v0


@pytest.mark.parametrize("height,v,a", [(0.1, 0.3, 3.0), (0.01, 0.3, 3.0), (0.2, 0.1, 1.0)])
def test_lift_profile_integrates_to_the_height(height, v, a):
    T = lift_duration(height, v, a)
    ts = np.linspace(0, T, 20001)
    vel = np.array([lift_velocity(t, height, v, a) for t in ts])
    assert np.trapezoid(vel, ts) == pytest.approx(height, rel=1e-3)
    assert vel.max() <= v + 1e-12
    assert lift_velocity(T + 0.1, height, v, a) == 0.0


def test_settings_validate_and_serialise():
    s = TrialSettings()
    assert s.control_dt == pytest.approx(s.dt * s.control_every)
    assert TrialSettings.reference().dt == 0.0005 and TrialSettings.reference().control_every == 1
    assert s.to_json()["dt"] == s.dt
    with pytest.raises(InvalidSettings):
        TrialSettings(dt=0.5)
    with pytest.raises(InvalidSettings):
        TrialSettings(detector="physx")

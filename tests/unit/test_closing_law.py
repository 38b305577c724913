"""The closing law's torque split and the TorqueSwitch trip, against the statics they stand for.

The split: one motor through a rigid gear train delivers its torque where the resistance is, and the seed's motor
stops once its load τ = Σ r·τ_joint reaches τm (Kim et al. 2013, eq. 1), whichever joint carries it. So by virtual
work the servo limits must satisfy Σ |r|·limit = τm, and a joint that carries the whole load must get almost all of
τm. The trip: a blocked link holds its load; a one-step impact does not (docs/breakaway.md).
"""

from __future__ import annotations

import numpy as np
import pytest

from sim.trial import SPLIT_FLOOR, _broken_hold, _clutch_trips, _Motor, _torque_shares

BARRETT_DISTAL_RATIO = 45 / 140  # [HERB] j02/j12/j22 mimic 0.3214 × proximal
TAU_M = 1.0  # N·m [BWIKI]
BREAKAWAY = 0.5  # N·m [GRASPIT]


def _limits(g: np.ndarray, split: str) -> np.ndarray:
    active = [(0, 1.0), (1, BARRETT_DISTAL_RATIO)]
    shares = _torque_shares(active, g, split, TAU_M)
    return np.array([TAU_M * shares[i] / abs(r) for i, r in active])


@pytest.mark.parametrize("split", ["load", "even"])
@pytest.mark.parametrize("g", [[0.0, 0.0], [-0.8, 0.0], [0.0, -2.0], [-0.3, -1.1], [0.4, -0.2]])
def test_the_servo_limits_do_the_motors_virtual_work(split, g):
    limits = _limits(np.array(g), split)
    assert limits @ np.array([1.0, BARRETT_DISTAL_RATIO]) == pytest.approx(TAU_M)


def test_an_unloaded_finger_splits_evenly():
    np.testing.assert_allclose(_limits(np.zeros(2), "load"), _limits(np.zeros(2), "even"))
    np.testing.assert_allclose(_limits(np.zeros(2), "even"), [0.5, 0.5 / BARRETT_DISTAL_RATIO])


def test_a_loaded_proximal_gets_the_motors_torque():
    """A proximal resisting τm alone (its closing load −g = τm) may push with all but the floor's share of τm: the
    motor's load reaches τm, as in eq. 1; the even split capped it at τm/2, the break-away torque."""
    limits = _limits(np.array([-TAU_M, 0.0]), "load")
    assert limits[0] == pytest.approx(TAU_M * (1 + SPLIT_FLOOR) / (1 + 2 * SPLIT_FLOOR))
    assert limits[0] > BREAKAWAY
    assert _limits(np.array([-TAU_M, 0.0]), "even")[0] == pytest.approx(BREAKAWAY)


def test_a_joint_pushed_the_closing_way_gets_only_the_floor():
    """A load along the closing direction (g > 0 on a joint closing with +q) is no resistance."""
    limits = _limits(np.array([0.7, -0.5]), "load")
    share0 = SPLIT_FLOOR / (SPLIT_FLOOR + 0.5 * BARRETT_DISTAL_RATIO + SPLIT_FLOOR)
    assert limits[0] == pytest.approx(TAU_M * share0)


def _motor() -> _Motor:
    return _Motor(
        idx=[0, 1],
        ratio=np.array([1.0, BARRETT_DISTAL_RATIO]),
        v0=2.0,
        tau_m=TAU_M,
        breakaway_idx=0,
        breakaway_torque=BREAKAWAY,
        speedup=4 / 3,
        name="f1",
        split="load",
    )


def _first_trip(loads, dt: float, hold_s: float) -> float | None:
    m = _motor()
    for k, load in enumerate(loads):
        if _clutch_trips(m, load, (k + 1) * dt, hold_s):
            return (k + 1) * dt
    return None


@pytest.mark.parametrize("dt", [0.0005, 0.01])  # the law every step and at the default 100 Hz
def test_a_one_step_impact_does_not_trip_the_clutch(dt):
    n = int(round(0.2 / dt))
    spike = [0.0] * n
    spike[n // 2] = 1.88  # N·m, one step: the rigid first touch measured on mug grasp 4
    assert _first_trip(spike, dt, 0.02) is None
    assert _first_trip(spike, dt, 0.0) is not None  # a trip on a single reading (the model before) takes it


@pytest.mark.parametrize("dt", [0.0005, 0.01])
def test_a_held_load_trips_the_clutch_after_the_hold_time_at_any_rate(dt):
    t_block = 0.1  # s: the proximal is blocked from here on and its load stays above the break-away torque
    n = int(round(0.3 / dt))
    loads = [0.0 if (k + 1) * dt < t_block - 1e-12 else 0.6 for k in range(n)]
    t = _first_trip(loads, dt, 0.02)
    assert t == pytest.approx(t_block + 0.02, abs=1e-9)


def test_a_load_that_drops_below_the_torque_restarts_the_hold():
    dt = 0.0005
    loads = [0.6] * 30 + [0.4] + [0.6] * 50  # 15 ms held, one reading below, then held again
    t = _first_trip(loads, dt, 0.02)
    assert t == pytest.approx((32 + 40) * dt, abs=1e-9)  # held again from t = 32 dt


def test_a_tripped_proximal_holds_more_than_its_distal_can_push():
    """After the trip the motor drives the distal alone at 4/3 its rate (ratio 0.3214 · 4/3) and may give it all of
    τm / ratio = 2.33 τm; the distal's torque reacts on the proximal, which the worm drive locks, so the proximal's
    hold must exceed it (a hold of 2 τm let a finger's own distal push its proximal open)."""
    m = _motor()
    m.broken = True
    post_trip = BARRETT_DISTAL_RATIO * m.speedup
    distal_max = TAU_M * _torque_shares([(1, post_trip)], np.zeros(2), "load", TAU_M)[1] / post_trip
    assert distal_max == pytest.approx(TAU_M * 140 / 45 * 3 / 4)
    hold = _broken_hold(m, [(1, post_trip)], hold_torque_factor=2.0)
    assert hold == pytest.approx(2.0 * distal_max)
    assert hold > distal_max

"""Kinematic closing on a fixed box: contacts land on the expected faces, couplings and limits are honoured."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.engine import KinematicScene
from sim.errors import InvalidSettings
from sim.geometry import make_pose
from sim.grasp import Grasp
from sim.hands import get_hand
from sim.objects import prepare_object
from sim.static_grasp import PREFILTER_HOOK_RAD, StaticSettings, close_static, prefilter, static_epsilon
from sim.trial import run_trial
from tests.conftest import make_box

from .known_grasps import physics_object

TOP_DOWN_X_CLOSING = np.diag([1.0, -1.0, -1.0])  # hand +Z = object −Z, hand X = object X
SIDE_ON_Y_CLOSING = np.array([[0, 0, -1], [0, 1, 0], [1, 0, 0]], float)  # hand +Z = object −X, hand Y = object Y


@pytest.fixture(scope="module")
def box():
    return prepare_object(make_box(), mass_kg=0.3)  # 5 × 9 × 14 cm


@pytest.fixture(scope="module")
def slab():
    return prepare_object(make_box((0.04, 0.06, 0.2)), mass_kg=0.2)


def test_parallel_jaw_touches_both_x_faces_of_the_box(box):
    hand = get_hand("parallel_jaw")
    scene = KinematicScene(box, hand)
    r = close_static(scene, hand, Grasp(make_pose([0, 0, 0.16], TOP_DOWN_X_CLOSING), {}))
    assert not r.start_in_collision
    assert r.link_names == ["left_finger", "right_finger"]
    assert set(r.stop_reasons.values()) == {"contact"}
    pts = np.array([c.point for c in r.object_contacts])
    assert np.allclose(np.abs(pts[:, 0]), 0.025, atol=2e-4)  # on the ±x faces
    assert (pts[:, 0] > 0).any() and (pts[:, 0] < 0).any()
    assert max(c.depth for c in r.object_contacts) < 1e-4  # just touching
    # The jaws stopped at the 5 cm box: each finger moved in from 40 mm to about 25 mm.
    assert r.joints["left_finger_joint"] == pytest.approx(0.025, abs=5e-4)
    assert r.joints["right_finger_joint"] == pytest.approx(0.025, abs=5e-4)
    assert static_epsilon(box, r) > 0.01


def test_barrett_side_grasp_puts_f3_opposite_f1_f2(slab):
    hand = get_hand("barrett")
    scene = KinematicScene(slab, hand)
    r = close_static(scene, hand, Grasp(make_pose([0.03, 0, 0], SIDE_ON_Y_CLOSING), {"spread": 0.0}))
    assert not r.start_in_collision
    by_link = {}
    for c in r.object_contacts:
        by_link.setdefault(c.link.split("_")[0], []).append(c.point)
    assert set(by_link) == {"f1", "f2", "f3"}
    for finger, sign in (("f3", 1.0), ("f1", -1.0), ("f2", -1.0)):
        ys = np.array(by_link[finger])[:, 1]
        assert np.allclose(ys, sign * 0.03, atol=2e-4), finger  # F3 on +y, F1/F2 on −y
    # Without break-away a touching proximal link stops its distal joint too (HERB mimic: 0.3214 × proximal).
    assert r.stop_reasons["f3_distal_joint"] == "coupled"
    assert r.joints["f3_distal_joint"] == pytest.approx(r.joints["f3_proximal_joint"] * 45 / 140, rel=1e-6)
    assert static_epsilon(slab, r) > 0.01


def test_breakaway_lets_distal_joints_keep_closing(slab):
    hand = get_hand("barrett")
    scene = KinematicScene(slab, hand)
    g = Grasp(make_pose([0.03, 0, 0], SIDE_ON_Y_CLOSING), {"spread": 0.0})
    coupled = close_static(scene, hand, g)
    free = close_static(scene, hand, g, StaticSettings(breakaway=True))
    assert free.joints["f3_proximal_joint"] == pytest.approx(coupled.joints["f3_proximal_joint"], abs=1e-9)
    assert free.joints["f3_distal_joint"] > coupled.joints["f3_distal_joint"] + 0.1
    assert free.stop_reasons["f3_distal_joint"] in ("contact", "limit")


def test_far_hand_closes_to_the_limits_without_contacts(box):
    hand = get_hand("barrett")
    scene = KinematicScene(box, hand)
    r = close_static(scene, hand, Grasp(make_pose([0, 0, 0.4], TOP_DOWN_X_CLOSING), {"spread": 0.0}))
    assert r.contacts == [] and r.link_names == []
    assert {r.stop_reasons[f"{f}_proximal_joint"] for f in ("f1", "f2", "f3")} == {"limit"}
    assert r.joints["f1_proximal_joint"] == pytest.approx(hand.joint("f1_proximal_joint").upper)
    assert static_epsilon(box, r) == 0.0


def test_start_in_collision_scores_zero_unless_the_approach_starts_outside(box):
    """Hand body (its palm face, franka_description hand.stl's top at 66 mm, at z = 0.115 − 0.066 = 49 mm) planned
    21 mm inside the box top (70 mm): without an approach it starts in collision; retreated 5 cm the kinematic approach
    stops at the first contact, about 21 mm short (to within one 2 mm sweep step and the detector margin), and the jaws
    close on the sides; retreated only 1 cm the retreat pose itself collides."""
    hand = get_hand("parallel_jaw")
    scene = KinematicScene(box, hand)
    g = Grasp(make_pose([0, 0, 0.115], TOP_DOWN_X_CLOSING), {})  # hand body inside the box top
    r = close_static(scene, hand, g)
    assert r.start_in_collision and r.contacts == [] and static_epsilon(box, r) == 0.0
    approached = close_static(scene, hand, g, StaticSettings(approach_distance_m=0.05))
    assert not approached.start_in_collision
    assert 0.021 <= approached.approach_shortfall_m <= 0.021 + 0.0025
    assert approached.link_names == ["left_finger", "right_finger"]
    assert close_static(scene, hand, g, StaticSettings(approach_distance_m=0.01)).start_in_collision


def test_perturbation_moves_the_hand_relative_to_the_object(box):
    hand = get_hand("parallel_jaw")
    scene = KinematicScene(box, hand)
    g = Grasp(make_pose([0, 0, 0.16], TOP_DOWN_X_CLOSING), {})
    delta = make_pose([0.0, 0.01, 0.0])  # 1 cm along object +y
    a = close_static(scene, hand, g)
    b = close_static(scene, hand, g, perturbation=delta)
    ya = np.mean([c.point[1] for c in a.object_contacts])
    yb = np.mean([c.point[1] for c in b.object_contacts])
    assert yb - ya == pytest.approx(0.01, abs=5e-4)


# A default-sampler Barrett candidate on the generated mug (seed 1, OpenRAVE ray on the -y face, tripod preshape
# (0.5, 0.5, 0.5, 60°), palm 25 mm off): F3 reaches the rim only with its fingertip after closing past 100°.
MUG_HOOK = Grasp(
    np.array(
        [
            [-0.83147, 0.0, -0.55557, 0.034889],
            [-0.55557, 0.0, 0.83147, -0.05476],
            [0.0, 1.0, 0.0, 0.0875],
            [0.0, 0.0, 0.0, 1.0],
        ]
    ),
    {"spread": math.pi / 3, "f1": 0.5, "f2": 0.5, "f3": 0.5},
)


def test_prefilter_rejects_a_fingertip_hooking_back_at_the_palm():
    mug, hand = physics_object("mug"), get_hand("barrett")
    scene = KinematicScene(mug, hand)
    closed = close_static(scene, hand, MUG_HOOK)
    f3 = sorted(link for link in closed.link_names if link.startswith("f3_"))
    assert f3 == ["f3_distal"] and closed.joints["f3_proximal_joint"] > math.radians(100)
    assert StaticSettings().prefilter_hook_rad == PREFILTER_HOOK_RAD  # on by default
    verdict = prefilter(scene, hand, MUG_HOOK)
    assert not verdict.passed and verdict.reason.startswith("f3_proximal_joint only hook(s) the object")
    assert prefilter(scene, hand, MUG_HOOK, StaticSettings(prefilter_hook_rad=None)).passed
    # ... and the dynamic trial agrees: the mug is not held.
    assert run_trial(mug, hand, MUG_HOOK).measure_b == 0.0


def test_prefilter_keeps_a_power_grasp_wrapping_past_90_degrees(slab):
    """Fingers wrapping an object close to the palm touch it with their proximal links past 90°: not a hook."""
    hand = get_hand("barrett")
    scene = KinematicScene(slab, hand)
    g = Grasp(make_pose([0.03, 0, 0], SIDE_ON_Y_CLOSING), {"spread": 0.0})
    closed = close_static(scene, hand, g)
    assert all(closed.joints[f"{f}_proximal_joint"] > math.radians(90) for f in ("f1", "f2", "f3"))
    assert {link.split("_")[1] for link in closed.link_names} == {"proximal"}
    assert prefilter(scene, hand, g, StaticSettings(prefilter_hook_rad=math.radians(1.0))).passed


def test_hook_limit_must_be_positive():
    with pytest.raises(InvalidSettings):
        StaticSettings(prefilter_hook_rad=0.0)

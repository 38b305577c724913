"""The dartpy facts sim.engine relies on (field notes), checked on this wheel."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from sim.engine import GRAVITY_M_S2, DynamicScene
from sim.geometry import make_pose
from sim.hands import get_hand

from .known_grasps import physics_object


def test_contact_force_acts_on_the_first_collision_object():
    """Resting box: the table's contact forces on the object sum to m·g upward."""
    obj = physics_object("box")
    hand = get_hand("barrett")
    scene = DynamicScene(obj, hand, make_pose([0, 0, 1.0]), hand.initial_joint_positions({}), dt=0.001)
    scene.step(200)
    total = np.zeros(3)
    for c in scene.contacts():
        if {c.a, c.b} == {"object", "table"}:
            total += c.force if c.a == "object" else -c.force
            # and the normal points from collisionObject2 toward collisionObject1
            expected = np.array([0, 0, 1.0]) if c.a == "object" else np.array([0, 0, -1.0])
            np.testing.assert_allclose(c.normal, expected, atol=1e-6)
    np.testing.assert_allclose(total, [0, 0, obj.mass_kg * GRAVITY_M_S2], rtol=1e-3, atol=1e-6)


def test_hand_lift_moves_along_world_z_whatever_the_hand_orientation():
    """FreeJoint velocity commands are [ω; v] in the world frame: a tilted hand still lifts straight up."""
    obj = physics_object("box")
    hand = get_hand("barrett")
    T = make_pose([0.3, 0.0, 0.5], Rotation.from_euler("xyz", [1.0, 0.5, 2.0]))
    scene = DynamicScene(obj, hand, T, hand.initial_joint_positions({}), dt=0.001)
    p0 = scene.hand_pose()[:3, 3]
    scene.set_hand_velocity(np.array([0.0, 0.0, 0.1]))
    scene.step(500)
    p1 = scene.hand_pose()[:3, 3]
    np.testing.assert_allclose(p1 - p0, [0, 0, 0.05], atol=2e-4)
    np.testing.assert_allclose(scene.hand_pose()[:3, :3], (obj.T_world_obj @ T)[:3, :3], atol=1e-6)


def test_jacobian_transpose_matches_a_hand_computed_lever():
    obj = physics_object("box")
    hand = get_hand("barrett")
    scene = DynamicScene(obj, hand, make_pose([0, 0, 1.0]), hand.initial_joint_positions({}), dt=0.001)
    origins, axes = scene.finger_joint_frames()
    i = scene.finger_joints.index("f3_proximal_joint")
    j = scene.finger_joints.index("f3_distal_joint")
    p = origins[j] + np.array([0.0, 0.0, 0.0])
    f = np.array([0.0, 0.0, 3.0])  # at proximal 0 the F3 link lies along hand +Y: push along the approach
    g = scene.joint_loads(["f3_distal"], p[None, :], f[None, :])
    assert g[i] == pytest.approx(axes[i] @ np.cross(p - origins[i], f))
    assert g[j] == pytest.approx(0.0, abs=1e-12)
    assert all(g[k] == 0.0 for k in range(len(g)) if k not in (i, j))
    # 3 N across the proximal link: HERB j22 origin 0.069936 m along it (0.003 m across it, parallel to the force).
    assert abs(g[i]) == pytest.approx(3.0 * 0.069935684739622, rel=1e-6)

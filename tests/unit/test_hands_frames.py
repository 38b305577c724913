"""Frame conventions of the built-in hands (docs/CONTRACTS.md "Frames") and the KinematicScene seam."""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh

from sim.errors import InvalidGrasp, InvalidHand
from sim.hands import HAND_NAMES, get_hand


def _centre(hand, q, link):
    T = hand.forward_kinematics(q)[link]
    mesh = dict(hand.link_meshes(q))[link]
    return T, mesh.bounds.mean(axis=0)


def test_hand_names_and_unknown_hand():
    assert set(HAND_NAMES) == {"barrett", "parallel_jaw", "robotiq_2f85"}
    with pytest.raises(InvalidHand):
        get_hand("no-such-hand")


def test_barrett_f3_on_plus_y_and_f1_f2_opposite_at_spread_zero():
    h = get_hand("barrett")
    q = h.initial_joint_positions({"spread": 0.0})
    _, f3 = _centre(h, q, "f3_proximal")
    _, f1 = _centre(h, q, "f1_proximal")
    _, f2 = _centre(h, q, "f2_proximal")
    assert f3[1] > 0.04 and f1[1] < -0.04 and f2[1] < -0.04
    assert f1[0] < 0 < f2[0]
    # Proximal 0 (HERB bh280.urdf.xacro): fingers flat in the palm plane, pointing radially outward.
    for link, sign in (("f1_distal", -1.0), ("f2_distal", -1.0), ("f3_distal", 1.0)):
        c = _centre(h, q, link)[1]
        assert sign * c[1] > 0.12 and abs(c[2]) < 0.05


def test_barrett_closing_moves_fingertips_inward_and_forward():
    h = get_hand("barrett")
    q_open = h.initial_joint_positions({})
    q_closed = h.initial_joint_positions({"f1": 1.0, "f2": 1.0, "f3": 1.0})
    for f, sign in (("f3", -1.0), ("f1", 1.0), ("f2", 1.0)):
        y_open = _centre(h, q_open, f"{f}_distal")[1][1]
        y_closed = _centre(h, q_closed, f"{f}_distal")[1][1]
        assert sign * (y_closed - y_open) > 0.02  # tips move toward the palm's centre line (y = 0)


def test_barrett_spread_counter_rotates_f1_f2():
    h = get_hand("barrett")
    q = h.initial_joint_positions({"spread": math.pi / 2})
    f1 = _centre(h, q, "f1_proximal")[1]
    f2 = _centre(h, q, "f2_proximal")[1]
    assert f1[0] < -0.06 and f2[0] > 0.06 and abs(f1[1]) < 0.01 and abs(f2[1]) < 0.01
    q = h.initial_joint_positions({"spread": math.pi})
    assert _centre(h, q, "f1_proximal")[1][1] > 0.04


def test_parallel_jaw_fingers_close_along_x():
    h = get_hand("parallel_jaw")
    q = h.initial_joint_positions({"opening": 0.06})
    left = dict(h.link_meshes(q))["left_finger"].bounds
    right = dict(h.link_meshes(q))["right_finger"].bounds
    assert left[0][0] == pytest.approx(0.03, abs=1e-4)  # pad faces at x = ±opening/2 (franka_hand.xacro: 0.02 mm)
    assert right[1][0] == pytest.approx(-0.03, abs=1e-4)
    assert left[1][2] == pytest.approx(0.1129, abs=1e-4)  # fingertips ahead of the base along +Z
    q = h.initial_joint_positions({"opening": 0.02})
    assert dict(h.link_meshes(q))["left_finger"].bounds[0][0] == pytest.approx(0.01, abs=1e-4)


def test_resolve_joints_defaults_and_errors():
    h = get_hand("barrett")
    assert h.resolve_joints({}) == {"spread": 0.0, "f1": 0.0, "f2": 0.0, "f3": 0.0}
    with pytest.raises(InvalidGrasp):
        h.resolve_joints({"spreed": 0.1})
    with pytest.raises(InvalidGrasp):
        h.resolve_joints({"spread": 4.0})
    assert get_hand("parallel_jaw").default_joints() == {"opening": pytest.approx(0.08)}


def test_motors_drive_only_finger_joints():
    for name in HAND_NAMES:
        h = get_hand(name)
        finger = set(h.finger_joint_names())
        driven = {j for m in h.motors for j, _ in m.couplings}
        assert driven == finger
        assert h.approach_depth_m > 0.05


def test_kinematic_scene_matches_numpy_kinematics(box_mesh):
    from scipy.spatial.transform import Rotation

    from sim.engine import KinematicScene
    from sim.geometry import make_pose
    from sim.objects import prepare_object

    obj = prepare_object(box_mesh, mass_kg=0.175)
    for name in HAND_NAMES:
        h = get_hand(name)
        scene = KinematicScene(obj, h)
        T_obj_hand = make_pose([0.01, -0.02, 0.4], Rotation.from_euler("xyz", [2.9, 0.2, 0.4]))
        pre = {"barrett": {"spread": 0.7}, "parallel_jaw": {"opening": 0.05}}.get(name, {"open_angle": 0.3})
        scene.set_hand(T_obj_hand, pre)
        q = h.initial_joint_positions(pre)
        q[h.finger_joint_names()[0]] = 0.02
        scene.set_joint_positions(q)
        fk = h.forward_kinematics(q)
        for link, T in scene.link_poses().items():
            np.testing.assert_allclose(T, T_obj_hand @ fk[link], atol=1e-9)
        assert not scene.in_collision()


def test_kinematic_scene_contacts_point_out_of_the_object(box_mesh):
    from scipy.spatial.transform import Rotation

    from sim.engine import KinematicScene
    from sim.geometry import make_pose
    from sim.objects import prepare_object

    # A 2 × 2 cm post fits between the knuckles that stand proud of the BH8-280's palm face (HERB meshes).
    obj = prepare_object(trimesh.creation.box(extents=(0.02, 0.02, 0.14)), mass_kg=0.175)
    h = get_hand("barrett")
    scene = KinematicScene(obj, h)
    # Palm 1 mm into the post's top face (z = +0.07 in the mesh frame), approach −Z.
    scene.set_hand(make_pose([0, 0, 0.069], Rotation.from_euler("x", math.pi)), {"spread": 0.0})
    assert scene.in_collision()
    palm = [c for c in scene.contacts() if c.link == "palm"]
    assert palm and all(c.other == "object" for c in palm)
    for c in palm:
        np.testing.assert_allclose(c.normal, [0, 0, 1], atol=0.03)  # ODE mesh–mesh normals: within 2°
        assert c.point[2] == pytest.approx(0.07, abs=2e-3)

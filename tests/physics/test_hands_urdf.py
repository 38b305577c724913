"""Hands built from URDF + hand file: the URDF reader's forward kinematics against DART's own URDF loader (urdfdom),
and the Robotiq 2F-85 against its published description and datasheet (stroke, parallel pads) and in trials."""

from __future__ import annotations

import math
import tomllib

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from sim.engine import dart_urdf_link_poses
from sim.geometry import make_pose
from sim.grasp import Grasp
from sim.hands import BUILT_IN_HAND_FILES, get_hand
from sim.hands.spec import urdf_origin
from sim.trial import run_trial
from tests.physics.known_grasps import physics_object

ROBOTIQ_DIR = BUILT_IN_HAND_FILES["robotiq_2f85"].parent
PACKAGES = {"robotiq_2f85": {"robotiq_2f_85_gripper_visualization": str(ROBOTIQ_DIR)}}


def _preshapes(hand):
    grid = [
        dict(zip(hand.preshape_dofs, v))
        for v in zip(*[(d.lower, d.default, d.upper) for d in hand.preshape_dofs.values()])
    ]
    return [*grid, *hand.default_preshapes]


@pytest.mark.parametrize("name", sorted(BUILT_IN_HAND_FILES))
def test_forward_kinematics_match_darts_urdf_loader(name):
    """Every hand link's pose from sim.hands (HandSpec.forward_kinematics, hand frame) equals DART's model of the same
    URDF (its root frame) moved into the hand frame the hand file declares, at every preshape tried."""
    hand_file = BUILT_IN_HAND_FILES[name]
    meta = tomllib.loads(hand_file.read_text())
    frame = meta["frame"]
    T_root_hand = urdf_origin(tuple(frame.get("xyz", (0, 0, 0))), tuple(frame.get("rpy", (0, 0, 0))))
    hand = get_hand(name)
    for pre in _preshapes(hand):
        q = hand.initial_joint_positions(pre)
        dart = dart_urdf_link_poses(str(hand_file.parent / meta["urdf"]), q, PACKAGES.get(name))
        ours = hand.forward_kinematics(q)
        for link in hand.link_names[1:]:  # the root link's frame is the hand frame itself
            np.testing.assert_allclose(ours[link], np.linalg.inv(T_root_hand) @ dart[link], atol=1e-9, err_msg=link)


def _pad_faces(hand, angle):
    """The pads' inner faces (hand x of the left pad's max and the right pad's min, m; the pads close along ±X) and
    the pads' rotations."""
    q = hand.initial_joint_positions({"open_angle": angle})
    T = hand.forward_kinematics(q)
    meshes = dict(hand.link_meshes(q))
    left, right = meshes["left_inner_finger"].bounds, meshes["right_inner_finger"].bounds
    assert left[1][0] < right[0][0]  # the left finger on −X
    return left[1][0], right[0][0], T


def test_robotiq_stroke_is_85_mm_and_the_pads_stay_parallel():
    """Robotiq 2F-85 datasheet: 85 mm stroke (open gap between the pads), closing to touch; the four-bar linkage of
    mimic joints keeps the pads parallel (their orientation constant) over the whole stroke."""
    hand = get_hand("robotiq_2f85")
    left, right, T0 = _pad_faces(hand, 0.0)
    assert (right - left) * 1e3 == pytest.approx(85.0, abs=1.5)
    left, right, _ = _pad_faces(hand, 0.8)
    assert 0.0 <= (right - left) * 1e3 < 3.0
    for angle in np.linspace(0.0, 0.8, 9):
        _, _, T = _pad_faces(hand, angle)
        for pad in ("left_inner_finger", "right_inner_finger"):
            np.testing.assert_allclose(T[pad][:3, :3], T0[pad][:3, :3], atol=1e-9)


def test_robotiq_motor_settings_lie_inside_the_datasheet_ranges():
    """Robotiq 2F-85 specifications [RIQ-SPEC in the hand file]: grip force 20-235 N, closing speed 20-150 mm/s. The
    hand file's motor (``tau_m`` N m and ``v0`` rad/s on finger_joint) gives per pad, by virtual work through the
    linkage's forward kinematics (gap g between the pads): force = tau_m / |dg/dθ|, speed = v0 · |dg/dθ| / 2."""
    hand = get_hand("robotiq_2f85")
    (motor,) = hand.motors
    h = 0.01
    for angle in (0.1, 0.4, 0.7):
        l0, r0, _ = _pad_faces(hand, angle - h)
        l1, r1, _ = _pad_faces(hand, angle + h)
        dgap = abs((r1 - l1) - (r0 - l0)) / (2 * h)  # m per rad of finger_joint
        assert 20.0 <= motor.tau_m / dgap <= 235.0, angle
        assert 20.0 <= motor.v0 * dgap / 2 * 1e3 <= 150.0, angle


def test_robotiq_motor_drives_the_linkage_through_its_mimic_joints():
    hand = get_hand("robotiq_2f85")
    (motor,) = hand.motors
    assert dict(motor.couplings) == {
        "finger_joint": 1.0,
        "left_inner_knuckle_joint": 1.0,
        "left_inner_finger_joint": -1.0,
        "right_outer_knuckle_joint": 1.0,
        "right_inner_knuckle_joint": 1.0,
        "right_inner_finger_joint": -1.0,
    }
    assert hand.tcp_z_m == pytest.approx(0.1303, abs=1e-4)


def _top_grasp(hand, top_z, depth):
    """From above, the pads' centre ``depth`` below the top face, closing along mesh ±X (hand X)."""
    return Grasp(make_pose([0.0, 0.0, top_z + hand.tcp_z_m - depth], Rotation.from_euler("x", math.pi)), {})


def _side_grasp(hand, radius, depth):
    """From the side (hand +Z = mesh −X), the pads' centre ``depth`` inside the surface, closing along mesh ±Y."""
    zh, xh = np.array([-1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])
    return Grasp(make_pose([radius + hand.tcp_z_m - depth, 0.0, 0.0], np.column_stack([xh, np.cross(zh, xh), zh])), {})


@pytest.mark.parametrize(
    "obj_name, grasp_of",
    [
        ("box", lambda h: _top_grasp(h, 0.07, 0.03)),
        ("cylinder", lambda h: _top_grasp(h, 0.1, 0.025)),
        ("cylinder", lambda h: _side_grasp(h, 0.0365, 0.03)),
    ],
    ids=["box-top", "cylinder-top", "cylinder-side"],
)
def test_robotiq_lifts_the_box_and_the_cylinder(obj_name, grasp_of):
    hand = get_hand("robotiq_2f85")
    r = run_trial(physics_object(obj_name), hand, grasp_of(hand))
    assert not r.infeasible and r.diverged is None
    assert r.lifted
    assert r.measure_b == 1.0
    assert {"left_inner_finger", "right_inner_finger"} <= set(r.contact_links)
    assert r.measure_c > 0.6

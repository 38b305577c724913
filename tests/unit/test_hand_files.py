"""Hands from URDF + hand file (sim.hands.loader): a small user hand builds and works in the engine; malformed URDFs
and hand files fail with an InvalidHand naming the file, the element and the defect."""

from __future__ import annotations

import numpy as np
import pytest

from sim.errors import InvalidHand
from sim.hands.loader import content_hash, load_hand_file
from tests.hand_package import TINY_HAND_FILE, TINY_URDF, write_tiny_hand


def test_tiny_hand_builds_with_its_mimic_joint_and_tcp(tmp_path):
    hand = load_hand_file(write_tiny_hand(tmp_path))
    assert hand.name == "tiny_gripper"
    assert hand.link_names == ("base", "left_pad", "right_pad")  # tcp merged into base (fixed joint, no geometry)
    assert dict(hand.motors[0].couplings) == {"left_joint": -1.0, "right_joint": -1.0}
    assert hand.is_parallel_jaw
    assert hand.tcp_z_m == pytest.approx(0.09)
    q = hand.initial_joint_positions({"opening": 0.05})
    assert q == {"left_joint": 0.025, "right_joint": 0.025}
    T = hand.forward_kinematics(q)
    # The frame is turned 90° about z: the URDF's +Y (the left pad's slide) is the hand's +X.
    assert T["left_pad"][0, 3] == pytest.approx(0.03) and T["right_pad"][0, 3] == pytest.approx(-0.03)
    # The palm mesh became its (reduced) convex hull: a box has 8 vertices.
    (palm,) = hand.link("base").geoms
    assert len(palm.vertices) == 8
    assert hand.approach_depth_m == pytest.approx(0.09)  # top of the pads


def test_tiny_hand_in_the_kinematic_scene(tmp_path, box_mesh):
    from sim.engine import KinematicScene
    from sim.geometry import make_pose
    from sim.objects import prepare_object

    hand = load_hand_file(write_tiny_hand(tmp_path))
    scene = KinematicScene(prepare_object(box_mesh, mass_kg=0.2), hand)
    scene.set_hand(make_pose([0, 0, 0.5], np.eye(3)), {"opening": 0.08})
    assert not scene.in_collision() and scene.self_collisions() == []


def test_content_hash_depends_on_paths_and_bytes():
    a = content_hash({"a.urdf": b"x", "m/p.stl": b"y"})
    assert a == content_hash({"m/p.stl": b"y", "a.urdf": b"x"})
    assert a != content_hash({"a.urdf": b"x", "m/q.stl": b"y"})
    assert a != content_hash({"a.urdf": b"x", "m/p.stl": b"z"})


URDF_DEFECTS = [
    (TINY_URDF.replace("</robot>", ""), "tiny.urdf: XML: not well-formed"),
    (
        '<?xml version="1.0"?><!DOCTYPE r [<!ENTITY x SYSTEM "file:///etc/passwd">]>' + TINY_URDF.split("?>", 1)[1],
        "tiny.urdf: <!DOCTYPE>: DTDs and entity declarations are not accepted",
    ),
    (TINY_URDF.replace('<axis xyz="0 1 0"/>', '<axis xyz="0 1"/>'), '<joint name="left_joint">: <axis xyz> has 2'),
    (TINY_URDF.replace('type="prismatic">\n    <origin xyz="0 0.005', 'type="planar">\n    <origin xyz="0 0.005'),
     "type 'planar' is not supported"),
    (TINY_URDF.replace('<child link="left_pad"/>', '<child link="left_padd"/>'), "<child link='left_padd'> names no"),
    (TINY_URDF.replace("package://tiny_gripper/meshes/palm.stl", "../../etc/passwd"), "must be a relative path"),
    (TINY_URDF.replace("package://tiny_gripper/meshes/palm.stl", "/etc/passwd"), "must be a relative path"),
    (TINY_URDF.replace("package://tiny_gripper/meshes/palm.stl", "meshes/nope.stl"), "'meshes/nope.stl' not found"),
    (TINY_URDF.replace('<box size="0.02 0.01 0.04"/>', '<box size="0.02 -0.01 0.04"/>', 1), "must be positive"),
    (TINY_URDF.replace('lower="0" upper="0.04"', 'lower="0.05" upper="0.04"', 1), "upper 0.04 is below lower 0.05"),
    (TINY_URDF.replace('joint="left_joint" multiplier', 'joint="nope" multiplier'), "<mimic joint='nope'> names no"),
]  # fmt: skip


HAND_FILE_DEFECTS = [
    (TINY_HAND_FILE.replace('urdf = "tiny.urdf"', 'urdf = "../tiny.urdf"'), "urdf: '../tiny.urdf' must be a relative"),
    (TINY_HAND_FILE.replace('name = "tiny_gripper"', 'name = "tiny gripper!"'), "name: String should match pattern"),
    (TINY_HAND_FILE.replace("tau_m = 40.0", "tau_m = -1.0"), "motors[0].tau_m: Input should be greater than 0"),
    (TINY_HAND_FILE.replace("tau_m = 40.0", "tau_m = 40.0\ntorque = 3"), "motors[0].torque: Extra inputs"),
    (TINY_HAND_FILE.replace("joints = { left_joint = -1.0 }", "joints = { leftjoint = -1.0 }"),
     "motors[0].joints.leftjoint: names no movable joint of tiny.urdf"),
    (TINY_HAND_FILE.replace("joints = { left_joint = -1.0 }", "joints = { right_joint = -1.0 }"),
     "mimics 'left_joint'; drive that joint instead"),
    (TINY_HAND_FILE.replace("default = 0.08", "default = 0.1"), "needs lower <= default"),
    (TINY_HAND_FILE.replace("[[default_preshapes]]\nopening = 0.08", "[[default_preshapes]]\nopenin = 0.08"),
     "default_preshapes[0] names unknown preshape DOFs ['openin']"),
    (TINY_HAND_FILE.replace('link = "base"', 'link = "left_pad"', 1), "frame.link: 'left_pad' moves with joint"),
    (TINY_HAND_FILE.replace('full_requires = ["left_pad", "right_pad"]', 'full_requires = ["pad"]'),
     "hold_rule.full_requires: 'pad' is no link"),
    (TINY_HAND_FILE.replace("[frame]", "[frame"), "tiny.hand.toml: TOML:"),
    (TINY_HAND_FILE.replace("[preshape.opening]\njoints = { left_joint = 0.5 }", "[preshape.opening]\njoints = {}"),
     "preshape.opening.joints: Dictionary should have at least 1 item"),
]  # fmt: skip


DEFECTS = [("urdf", text, message) for text, message in URDF_DEFECTS] + [
    ("hand_file", text, message) for text, message in HAND_FILE_DEFECTS
]


@pytest.mark.parametrize("which, text, message", DEFECTS, ids=[f"{w}-{i}" for i, (w, _, _) in enumerate(DEFECTS)])
def test_malformed_urdf_or_hand_file_names_file_element_and_defect(tmp_path, which, text, message):
    with pytest.raises(InvalidHand) as e:
        load_hand_file(write_tiny_hand(tmp_path, **{which: text}))
    assert message in str(e.value)
    assert str(e.value).startswith("tiny.urdf: " if which == "urdf" else "tiny.hand.toml: ")


def test_a_parallel_jaw_must_close_along_hand_x(tmp_path):
    hand_file = TINY_HAND_FILE.replace("rpy = [0.0, 0.0, 1.5707963267948966]", "rpy = [0.0, 0.0, 0.0]")
    with pytest.raises(InvalidHand, match=r"tiny.hand.toml: frame: the jaw joint 'left_joint' slides along \[0.0, 1.0"):
        load_hand_file(write_tiny_hand(tmp_path, hand_file=hand_file))


def test_a_joint_neither_driven_nor_preshaped_is_an_error(tmp_path):
    urdf = TINY_URDF.replace('    <mimic joint="left_joint" multiplier="1" offset="0"/>\n', "")
    with pytest.raises(InvalidHand, match="joint 'right_joint' is neither driven by a motor nor set by a preshape"):
        load_hand_file(write_tiny_hand(tmp_path, urdf=urdf))


def test_visual_meshes_follow_the_links(tmp_path, box_mesh):
    """URDF <visual> meshes are kept per link and posed like the collision geometry (HandSpec and engine agree)."""
    from sim.engine import KinematicScene
    from sim.geometry import make_pose
    from sim.objects import prepare_object

    hand = load_hand_file(write_tiny_hand(tmp_path))
    (palm_visual,) = hand.link("base").visuals
    assert len(palm_visual.faces) == 12  # the palm STL as published, not its hull
    scene = KinematicScene(prepare_object(box_mesh, mass_kg=0.2), hand)
    T = make_pose([0.0, 0.0, 0.5], np.eye(3))
    scene.set_hand(T, {"opening": 0.06})
    ours = dict(hand.link_meshes(hand.initial_joint_positions({"opening": 0.06}), T, visual=True))
    for name, mesh in scene.link_meshes(visual=True):
        np.testing.assert_allclose(mesh.vertices, ours[name].vertices, atol=1e-9)
    assert set(ours) == {"base", "left_pad", "right_pad"}  # pads have no <visual>: their boxes are drawn


def test_cylinder_and_sphere_collisions_are_primitives_that_touch(tmp_path, box_mesh):
    """URDF <cylinder> and <sphere> stay primitives (DART CylinderShape / SphereShape) and collide with the object
    where their geometry is: a 1 cm sphere pad and a cylinder pad, posed just into and just clear of the box."""
    from sim.engine import KinematicScene
    from sim.geometry import make_pose
    from sim.hands.spec import CylinderGeom, SphereGeom
    from sim.objects import prepare_object

    urdf = TINY_URDF.replace('<box size="0.02 0.01 0.04"/>', '<sphere radius="0.01"/>', 1).replace(
        '<box size="0.02 0.01 0.04"/>', '<cylinder radius="0.01" length="0.04"/>', 1
    )
    hand = load_hand_file(write_tiny_hand(tmp_path, urdf=urdf))
    (sphere,) = hand.link("left_pad").geoms
    (cyl,) = hand.link("right_pad").geoms
    assert isinstance(sphere, SphereGeom) and isinstance(cyl, CylinderGeom)
    scene = KinematicScene(prepare_object(box_mesh, mass_kg=0.2), hand)  # box: x ±0.025, z ±0.07
    q = {"opening": 0.08}
    T_hand_sphere = hand.forward_kinematics(hand.initial_joint_positions(q))["left_pad"] @ sphere.T_link_geom
    # Put the sphere's centre 5 mm (then 15 mm) outside the box's +x face: 5 mm into it (then 5 mm clear).
    for gap, touching in ((0.005, True), (0.015, False)):
        T = make_pose([0.025 + gap - T_hand_sphere[0, 3], 0.0, 0.0 - T_hand_sphere[2, 3]], np.eye(3))
        scene.set_hand(T, q)
        links = {c.link for c in scene.contacts(with_table=False)}
        assert ("left_pad" in links) is touching, (gap, links)

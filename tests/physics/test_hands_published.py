"""The built-in hands against their published descriptions.

Barrett BH8-280: forward kinematics composed here, independently of :mod:`sim.hands`, from the vendored HERB
``bh280.urdf.xacro`` (joint origins, axes, mimic ratios), plus the published facts of the HERB description and
Barrett's documentation (``fingertip span ≈ 335 mm at proximal 0 and ≈ 251 mm at 0.5 rad``; 0 = flat and outward,
90° = along the approach, 140° = 50° past it). Franka hand: pad boxes, stroke and body envelope from the vendored
``franka_hand.xacro`` and ``hand.stl``, within 1 mm.
"""

from __future__ import annotations

import json
import math
import xml.etree.ElementTree as ET

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from sim.engine import KinematicScene
from sim.geometry import make_pose
from sim.hands import BUILT_IN_HAND_FILES, get_hand
from sim.hands.handfile import parse_hand_file
from sim.hands.spec import translation
from sim.objects import prepare_object
from tests.conftest import make_mug
from tests.physics.known_grasps import barrett_side_grasp

BH_DIR = BUILT_IN_HAND_FILES["barrett"].parent
FRANKA_DIR = BUILT_IN_HAND_FILES["parallel_jaw"].parent
# The hand frame in HERB hand_base coordinates, as the hand file declares it: hand_base sits at T_HAND_BASE in it.
_BH_FRAME = parse_hand_file(BUILT_IN_HAND_FILES["barrett"].read_bytes()).frame
T_HAND_BASE = translation(*(-np.asarray(_BH_FRAME.xyz)))
assert _BH_FRAME.rpy == (0.0, 0.0, 0.0)
# panda_hand in the hand frame: the hand frame is panda_hand turned by the hand file's rpy about z.
_FR_FRAME = parse_hand_file(BUILT_IN_HAND_FILES["parallel_jaw"].read_bytes()).frame
T_HAND_PANDA = np.eye(4)
T_HAND_PANDA[:3, :3] = Rotation.from_euler("xyz", _FR_FRAME.rpy).as_matrix().T
TCP_Z_M = 0.1034  # franka_hand.xacro tcp_xyz default
HULL_TOL_M = 0.001  # the hand file's hull tolerance


def link_mesh(link: str) -> trimesh.Trimesh:
    """The published fine mesh of a Barrett link in its link frame (the palm in the hand frame): its visual mesh."""
    hand = get_hand("barrett")
    parts = [g.mesh() for g in hand.link(link).visuals]
    assert len(parts) == 1
    return parts[0]


# Our link names for the HERB URDF's links (the table the vendored bh280.urdf was written with).
HERB_LINKS = json.loads((BH_DIR / "herb_names.json").read_text())["links"]


def _origin(el) -> np.ndarray:
    o = el.find("origin")
    xyz = [float(v) for v in o.get("xyz").split()]
    rpy = [float(v) for v in o.get("rpy").split()]
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("xyz", rpy).as_matrix()  # URDF: fixed-axis roll, pitch, yaw
    T[:3, 3] = xyz
    return T


def herb_fk(spread: float, proximal: float) -> dict[str, np.ndarray]:
    """Link frames in the HERB hand_base frame from the vendored URDF, all fingers at ``proximal`` (rad), the
    distal joints and F2's spread following their ``<mimic>`` elements."""
    text = (BH_DIR / "bh280.urdf.xacro").read_text().replace("${prefix}/", "")
    root = ET.fromstring(text).find("{http://www.ros.org/wiki/xacro}macro")
    joints = {j.get("name"): j for j in root.findall("joint")}
    value = {"j00": spread, "j01": proximal, "j11": proximal, "j21": proximal}
    for name, j in joints.items():
        m = j.find("mimic")
        if m is not None:
            value[name] = float(m.get("multiplier")) * value[m.get("joint").replace("${prefix}/", "")]
    frames = {"hand_base": np.eye(4)}
    pending = list(joints.values())
    while pending:
        for j in list(pending):
            parent, child = j.find("parent").get("link"), j.find("child").get("link")
            if parent not in frames:
                continue
            axis = np.array([float(v) for v in j.find("axis").get("xyz").split()])
            M = np.eye(4)
            M[:3, :3] = Rotation.from_rotvec(axis / np.linalg.norm(axis) * value[j.get("name")]).as_matrix()
            frames[child] = frames[parent] @ _origin(j) @ M
            pending.remove(j)
    return frames


@pytest.mark.parametrize("spread", [0.0, math.pi / 3, math.pi / 2, math.pi])
@pytest.mark.parametrize("proximal", [0.0, 0.5, math.pi / 2, 2.44])
def test_barrett_fk_matches_the_herb_urdf(spread, proximal):
    hand = get_hand("barrett")
    ours = hand.forward_kinematics(
        hand.initial_joint_positions({"spread": spread, "f1": proximal, "f2": proximal, "f3": proximal})
    )
    herb = herb_fk(spread, proximal)
    T_base = T_HAND_BASE
    for herb_name, link in HERB_LINKS.items():
        if link == "palm":  # the palm's frame is the hand frame itself; hand_base sits at T_HAND_BASE in it
            continue
        np.testing.assert_allclose(ours[link], T_base @ herb[herb_name], atol=1e-6, err_msg=link)


def test_barrett_joint_zero_is_flat_and_outward_ninety_along_approach():
    hand = get_hand("barrett")
    outward = {"f1": np.array([0, -1, 0]), "f2": np.array([0, -1, 0]), "f3": np.array([0, 1, 0])}
    for angle, expect in ((0.0, "outward"), (math.pi / 2, "approach"), (math.radians(140), "past")):
        T = hand.forward_kinematics(hand.initial_joint_positions({"f1": angle, "f2": angle, "f3": angle}))
        for f, out in outward.items():
            d = T[f"{f}_proximal"][:3, 0]  # the link's x axis points from its joint toward the distal joint
            if expect == "outward":
                assert d @ out > 0.999
            elif expect == "approach":
                assert d[2] > 0.999
            else:  # 50° past the approach axis, toward the palm centre
                assert d[2] == pytest.approx(math.cos(math.radians(50)), abs=0.01)
                assert d @ out == pytest.approx(-math.sin(math.radians(50)), abs=0.01)


@pytest.mark.parametrize("proximal, span_mm", [(0.0, 335.0), (0.5, 251.0)])
def test_barrett_fingertip_span_of_the_published_meshes(proximal, span_mm):
    """hand-geometry-facts (HERB meshes): fingertip span ≈ 335 mm fully open, ≈ 251 mm at 0.5 rad (±10 mm)."""
    hand = get_hand("barrett")
    T = hand.forward_kinematics(hand.initial_joint_positions({"f1": proximal, "f2": proximal, "f3": proximal}))
    pts = np.vstack([link_mesh(f"{f}_distal").apply_transform(T[f"{f}_distal"]).vertices for f in ("f1", "f3")])
    assert (pts[:, 1].max() - pts[:, 1].min()) * 1e3 == pytest.approx(span_mm, abs=10.0)


def test_barrett_collision_hulls_cover_the_published_meshes():
    """Every published mesh vertex lies inside its link's collision hulls or within 1 mm (HULL_TOL_M) of them."""
    hand = get_hand("barrett")
    for link in hand.links:
        verts = link_mesh(link.name).vertices
        # signed_distance is positive inside a hull; a vertex's best hull is the one it is deepest in.
        d = np.max([trimesh.proximity.signed_distance(g.mesh(), verts) for g in link.geoms], axis=0)
        assert np.max([0.0, -d.min()]) <= HULL_TOL_M + 1e-4, link.name


def test_barrett_limits_and_coupling_from_the_published_description():
    hand = get_hand("barrett")
    assert hand.joint("f1_spread_joint").upper == pytest.approx(math.pi, abs=1e-6)
    for f in ("f1", "f2", "f3"):
        assert hand.joint(f"{f}_proximal_joint").upper == pytest.approx(math.radians(140), abs=1e-6)
        assert hand.joint(f"{f}_distal_joint").upper == pytest.approx(math.radians(48), abs=1e-6)
        motor = next(m for m in hand.motors if m.finger == f)
        assert dict(motor.couplings)[f"{f}_distal_joint"] == pytest.approx(45 / 140, abs=1e-9)


def test_barrett_breakaway_speedup_is_the_torqueswitch_gear_ratio():
    """Barrett wiki (TorqueSwitch): motor → proximal 125:1, motor → distal 93.75:1; once the proximal's clutch
    slips the distal closes at 125 / 93.75 = 4/3 its coupled rate. The post-trip distal torque and the tripped
    proximal's hold (sim.trial) both scale with it."""
    hand = get_hand("barrett")
    for f in ("f1", "f2", "f3"):
        motor = next(m for m in hand.motors if m.finger == f)
        assert motor.breakaway_joint == f"{f}_proximal_joint"
        assert motor.breakaway_speedup == pytest.approx(125 / 93.75, rel=1e-6)


def test_barrett_open_hand_clears_an_80_mm_mug_from_above_and_from_the_side():
    mug = prepare_object(make_mug(), mass_kg=0.08)
    hand = get_hand("barrett")
    scene = KinematicScene(mug, hand)
    # The knuckles and the F3 post stand proud of the palm face (published meshes): the open hand's lowest point
    # toward the object is that far in front of the palm; put it 3 mm over the rim.
    base = ("palm", "f1_knuckle", "f2_knuckle", "f1_proximal", "f2_proximal", "f3_proximal")
    proud = max(m.bounds[1][2] for name, m in hand.link_meshes(hand.initial_joint_positions({})) if name in base)
    assert 0.005 < proud < 0.015
    top = make_pose([0.0, 0.0, 0.095 + proud + 0.003], Rotation.from_euler("x", math.pi))
    # From the side with the fingers spreading horizontally (a vertical spread would reach the table).
    side = barrett_side_grasp(-0.04 - proud - 0.003, 0.0, 0.05, 180.0).pose

    for T, spread in ((top, math.pi / 3), (side, 0.0)):
        for pre in ({}, {"f1": 0.5, "f2": 0.5, "f3": 0.5, "spread": spread}):
            scene.set_hand(T, pre)
            assert not scene.in_collision(), (T[:3, 3], pre)


def test_barrett_open_configurations_have_no_self_collision():
    mug = prepare_object(make_mug(), mass_kg=0.08)
    hand = get_hand("barrett")
    scene = KinematicScene(mug, hand)
    for spread in np.linspace(0.0, math.pi, 7):
        for proximal in (0.0, 0.5, 1.0, math.pi / 2):
            scene.set_hand(
                make_pose([0, 0, 0.6], np.eye(3)), {"spread": spread, "f1": proximal, "f2": proximal, "f3": proximal}
            )
            assert scene.self_collisions() == [], (spread, proximal)


def _xacro_boxes(side: str) -> list[tuple[np.ndarray, np.ndarray]]:
    root = ET.fromstring((FRANKA_DIR / "franka_hand.xacro").read_text())
    macro = root.find("{http://www.ros.org/wiki/xacro}macro")
    link = next(el for el in macro.findall("link") if el.get("name") == "${arm_id}_" + side + "finger")
    out = []
    for c in link.findall("collision"):
        o = c.find("origin")
        xyz = [float(v) for v in o.get("xyz").split()]
        rpy = [float(eval(v, {"pi": math.pi})) for v in o.get("rpy").replace("${", "").replace("}", "").split()]
        size = [float(v) for v in c.find("geometry/box").get("size").split()]
        out.append((np.array(xyz), np.array(rpy), np.array(size)))
    return out


def test_franka_pads_stroke_and_body_match_franka_description():
    hand = get_hand("parallel_jaw")
    for opening in (0.0, 0.04, 0.08):
        q = hand.initial_joint_positions({"opening": opening})
        meshes = dict(hand.link_meshes(q))
        for side, sign in (("left", 1.0), ("right", -1.0)):
            published = []
            for xyz, rpy, size in _xacro_boxes(side):
                box = trimesh.creation.box(extents=size)
                T = np.eye(4)
                T[:3, :3] = Rotation.from_euler("xyz", rpy).as_matrix()
                T[:3, 3] = xyz + np.array([0.0, sign * opening / 2, 0.0584])  # joint along ±y of panda_hand
                published.append(box.apply_transform(T_HAND_PANDA @ T))
            np.testing.assert_allclose(
                meshes[f"{side}_finger"].bounds, trimesh.util.concatenate(published).bounds, atol=1e-3
            )
            pad = published[-1].bounds  # the rubber tip: inner face at ±opening/2, TCP height in its middle
            inner = pad[0][0] if sign > 0 else pad[1][0]
            assert inner == pytest.approx(sign * opening / 2, abs=1e-3)
            assert 0.5 * (pad[0][2] + pad[1][2]) == pytest.approx(TCP_Z_M, abs=1e-3)
    assert hand.joint("left_finger_joint").upper == pytest.approx(0.04)
    body = trimesh.load_mesh(FRANKA_DIR / "hand.stl").apply_transform(T_HAND_PANDA)
    np.testing.assert_allclose(
        dict(hand.link_meshes(hand.initial_joint_positions({})))["hand"].bounds, body.bounds, atol=1e-3
    )
    # ACRONYM's gripper marker: fingertips at x = ±0.041 m up to z = 0.112 m.
    tip = dict(hand.link_meshes(hand.initial_joint_positions({})))["left_finger"].bounds
    assert tip[0][0] == pytest.approx(0.041, abs=1.5e-3) and tip[1][2] == pytest.approx(0.112, abs=1.5e-3)


def test_few_perturbed_retreats_of_the_known_grasps_collide():
    """Issue target: with 5 mm / 5° errors at most 10 % of the known grasps' perturbed trials are infeasible (their
    5 cm retreat pose already touches the object or the table). Measured: Barrett box 2 %, cylinder 0 %, mug 3 %,
    jaw top pinch 0 % (benchmarks/infeasible_share.py; the hand before the rebuild: 100 / 100 / 100 %)."""
    from sim.approach import sweep_approach
    from sim.evaluation import candidate_rng
    from sim.trial_settings import TrialSettings
    from sim.uncertainty import perturbation_matrix, sample_error
    from tests.physics.known_grasps import BARRETT_GRASPS, JAW_TOP_PINCH_BOX, physics_object

    s = TrialSettings()
    cases = [("barrett", name, g) for name, g in BARRETT_GRASPS.items()] + [("parallel_jaw", "box", JAW_TOP_PINCH_BOX)]
    infeasible = total = 0
    for g_index, (hand_name, obj_name, grasp) in enumerate(cases):
        obj, hand = physics_object(obj_name), get_hand(hand_name)
        scene, joints = KinematicScene(obj, hand), hand.resolve_joints(grasp.joints)
        rng = candidate_rng(0, g_index)
        for _ in range(50):
            d = perturbation_matrix(*sample_error(rng, 0.005, math.radians(5)), obj.com)
            infeasible += sweep_approach(
                scene, d @ grasp.pose, joints, s.approach_distance_m, s.approach_step_m
            ).infeasible
            total += 1
    assert infeasible / total <= 0.10, f"{infeasible}/{total} perturbed retreat poses collide"

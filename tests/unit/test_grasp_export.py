"""sim.grasp_export: the gripper frames against their published descriptions, and write → read round trips of the
ACRONYM, GraspGen and MoveIt layouts (same poses, same qualities)."""

from __future__ import annotations

import io
import json
import math

import h5py
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from sim.geometry import invert, make_pose
from sim.grasp_export import (
    ExportGrasp,
    ExportSet,
    acronym_bytes,
    graspgen_dict,
    gripper_frame,
    moveit_grasps,
    qualities,
    read_graspgen,
    read_moveit,
    write_acronym,
)
from sim.grasp_io import read_acronym
from sim.hands import get_hand


def test_acronym_frame_of_the_jaw_is_acronyms_gripper_frame():
    """ACRONYM's gripper marker (notes: fingertips at x = ±0.041 m, up to z = 0.112 m; +Z approach, fingers along
    ±X): our jaw's pads, posed by forward kinematics at full opening in the exported frame, sit there."""
    hand = get_hand("parallel_jaw")
    T_export = invert(gripper_frame("parallel_jaw", "acronym").T_hand_frame)  # hand frame → ACRONYM frame
    links = hand.forward_kinematics(hand.initial_joint_positions({"opening": 0.08}))
    for link, sign in (("left_finger", 1.0), ("right_finger", -1.0)):
        (spec,) = [lk for lk in hand.links if lk.name == link]
        pad = spec.geoms[-1].mesh().apply_transform(T_export @ links[link])  # the rubber tip
        inner_x = pad.bounds[0][0] if sign > 0 else -pad.bounds[1][0]
        assert inner_x == pytest.approx(0.041, abs=1.5e-3)
        assert pad.bounds[1][2] == pytest.approx(0.112, abs=1.5e-3)
        assert abs(pad.bounds[:, 1]).max() < 0.01  # the fingers are on the X axis, not on Y


def test_moveit_frame_of_the_jaw_is_panda_hand_with_fingers_on_y():
    """franka_description: panda_finger_joint1/2 move the fingers along ±y of panda_hand, 0.0584 m above it."""
    hand = get_hand("parallel_jaw")
    frame = gripper_frame("parallel_jaw", "moveit")
    assert frame.name == "panda_hand"
    links = hand.forward_kinematics(hand.initial_joint_positions({"opening": 0.06}))
    left = invert(frame.T_hand_frame) @ links["left_finger"]
    assert left[:3, 3] == pytest.approx([0.0, 0.03, 0.0584], abs=1e-9)


def test_barrett_frame_is_herb_hand_base():
    """HERB bh280.urdf.xacro (notes): F1 spread joint at (−0.025, 0, 0.0754), F3 proximal at (−0.0008, 0.05, 0.0754)
    in hand_base."""
    hand = get_hand("barrett")
    for target in ("acronym", "moveit"):
        frame = gripper_frame("barrett", target)
        assert frame.name == "hand_base"
        links = hand.forward_kinematics(hand.initial_joint_positions({}))
        to_base = invert(frame.T_hand_frame)
        assert (to_base @ links["f1_knuckle"])[:3, 3] == pytest.approx([-0.025, 0.0, 0.0754], abs=1e-6)
        assert (to_base @ links["f3_proximal"])[:3, 3] == pytest.approx([-0.0008, 0.05, 0.0754], abs=1e-6)


def _export(hand: str, n: int = 4) -> ExportSet:
    rng = np.random.default_rng(1)
    spec = get_hand(hand)
    grasps = []
    for i in range(n):
        pose = make_pose(rng.normal(0, 0.1, 3), Rotation.random(random_state=i))
        joints = {"opening": 0.08} if hand == "parallel_jaw" else {"spread": 0.3 * i}
        pre = spec.initial_joint_positions(joints)
        final = {k: v + 0.01 * (i + 1) for k, v in pre.items()}
        held = i != 2
        scores = {
            "db": 1.0 if held else 0.0,
            "dc": 0.8,
            "dbu": 0.9 - 0.1 * i if i < 3 else None,
            "dbu_se": 0.05 if i < 3 else None,
            "dcu": 0.7,
            "dcu_se": 0.02,
            "p_success": 0.85 if i < 3 else None,
            "p_success_lo": 0.6 if i < 3 else None,
            "p_success_hi": 0.95 if i < 3 else None,
            "trials_run": 11,
        }
        record = {
            "joint_names": list(spec.joint_names),
            "approach_distance_m": 0.05,
            "lift": {"direction": [0.0, 0.0, 1.0], "distance_m": 0.1},
            "pre_grasp_joints": pre,
            "nominal": {"final_joints": final if held else None},
        }
        grasps.append(ExportGrasp(i + 1, 10 + i, pose, joints, scores, record))
    return ExportSet(
        grasp_set_id=7,
        job_id="j",
        hand=hand,
        object_name="mug",
        object_file="mug.ply",
        object_mass_kg=0.08,
        grasps=grasps,
        object_mu_hand=0.47,
        object_com_m=[0.0, 0.0, 0.04],
        object_volume_m3=1e-4,
    )


def _poses(export: ExportSet) -> np.ndarray:
    return np.array([g.pose for g in export.grasps])


def test_qualities_intervals():
    q = qualities(_export("barrett").grasps)
    assert q["DbU_ci95"][0] == pytest.approx([0.9 - 1.96 * 0.05, 0.9 + 1.96 * 0.05], abs=1e-3)
    near_one = ExportGrasp(1, 0, np.eye(4), {}, {"dbu": 0.99, "dbu_se": 0.05}, None)
    assert qualities([near_one])["DbU_ci95"][0] == pytest.approx([0.99 - 1.96 * 0.05, 1.0], abs=1e-3)  # clipped
    assert q["p_ci95"][1].tolist() == [0.6, 0.95] and math.isnan(q["p"][3]) and math.isnan(q["DbU_ci95"][3][0])


@pytest.mark.parametrize("hand", ["parallel_jaw", "barrett"])
def test_acronym_round_trip(tmp_path, hand):
    export = _export(hand)
    path = tmp_path / "set.h5"
    write_acronym(path, export)
    assert acronym_bytes(export)[:8] == b"\x89HDF\r\n\x1a\n"
    back = read_acronym(path)
    assert back.gripper_type == ("panda" if hand == "parallel_jaw" else "barrett")
    assert back.object_file == "mug.ply" and back.object_scale == 1.0
    np.testing.assert_allclose([g.pose for g in back.grasps], _poses(export), atol=1e-12)
    assert [g.joints for g in back.grasps] == [g.joints for g in export.grasps]
    assert back.success.tolist() == [1, 1, 0, 1]
    expected = qualities(export.grasps)
    for name in ("DbU", "DcU", "p", "DbU_ci95", "DcU_ci95", "p_ci95", "Db", "Dc"):
        np.testing.assert_array_equal(back.qualities[f"graspset/{name}"], expected[name])
    with h5py.File(path) as fh:
        assert float(fh["object/mass"][()]) == 0.08 and fh["grasps/transforms"].shape == (4, 4, 4)
        assert fh["object/density"][()] == pytest.approx(800.0)
        T0 = fh["grasps/transforms"][0]
    if hand == "parallel_jaw":  # ACRONYM's frame is ours: the transforms are our poses as they are
        np.testing.assert_array_equal(T0, export.grasps[0].pose)
        with h5py.File(path) as fh:
            assert fh["gripper/configuration"][()].tolist() == [0.04]
    # In memory: the same file.
    assert len(read_acronym_bytes(acronym_bytes(export), tmp_path).grasps) == 4


def read_acronym_bytes(data: bytes, tmp_path):
    p = tmp_path / "mem.h5"
    p.write_bytes(data)
    return read_acronym(p)


@pytest.mark.parametrize("hand", ["parallel_jaw", "barrett"])
def test_graspgen_round_trip(hand):
    export = _export(hand)
    text = json.dumps(graspgen_dict(export))
    data = json.loads(text)
    assert set(data) >= {"object", "grasps"} and data["object"] == {"file": "mug.ply", "scale": 1.0, "mass": 0.08}
    assert data["grasps"]["object_in_gripper"] == [True, True, False, True]  # booleans, not 0/1
    assert '"object_in_gripper": [true, true, false, true]' in text
    poses, flags, q = read_graspgen(data, hand)
    np.testing.assert_allclose(poses, _poses(export), atol=1e-12)
    assert flags.tolist() == [True, True, False, True]
    expected = qualities(export.grasps)
    for name, values in expected.items():
        np.testing.assert_array_equal(q[name], values)
    with pytest.raises(Exception, match="booleans"):
        read_graspgen({"grasps": {"transforms": data["grasps"]["transforms"], "object_in_gripper": [1, 0, 1, 1]}}, hand)


@pytest.mark.parametrize("hand", ["parallel_jaw", "barrett"])
def test_moveit_round_trip(hand):
    export = _export(hand)
    pre = [g.record["pre_grasp_joints"] for g in export.grasps]
    msgs = json.loads(json.dumps(moveit_grasps(export, pre)))
    back = read_moveit(msgs, hand)
    np.testing.assert_allclose([T for T, _ in back], _poses(export), atol=1e-12)
    assert [q for _, q in back] == [0.85, 0.85, 0.85, 0.0]  # p where known (the fourth has neither p nor DbU)
    names = list(get_hand(hand).joint_names)
    m = msgs[0]
    assert set(m) == {
        "id",
        "pre_grasp_posture",
        "grasp_posture",
        "grasp_pose",
        "grasp_quality",
        "pre_grasp_approach",
        "post_grasp_retreat",
        "post_place_retreat",
        "max_contact_force",
        "allowed_touch_objects",
    }
    assert m["pre_grasp_posture"]["joint_names"] == names == m["grasp_posture"]["joint_names"]
    assert m["pre_grasp_posture"]["points"][0]["positions"] == [pre[0][n] for n in names]
    assert m["grasp_posture"]["points"][0]["positions"] == pytest.approx([pre[0][n] + 0.01 for n in names])
    assert msgs[2]["grasp_posture"]["points"] == []  # the nominal trial of rank 3 has no end state
    assert m["grasp_pose"]["header"]["frame_id"] == "object_mug"
    q = m["grasp_pose"]["pose"]["orientation"]
    assert math.isclose(sum(v * v for v in q.values()), 1.0) and q["w"] >= 0
    approach = m["pre_grasp_approach"]
    assert approach["direction"]["vector"] == {"x": 0.0, "y": 0.0, "z": 1.0}
    assert approach["desired_distance"] == 0.05 and m["post_grasp_retreat"]["desired_distance"] == 0.1
    assert approach["direction"]["header"]["frame_id"] == gripper_frame(hand, "moveit").name


def test_in_memory_hdf5_is_a_file():
    buf = io.BytesIO(acronym_bytes(_export("parallel_jaw", 2)))
    with h5py.File(buf, "r") as fh:
        assert fh["grasps/transforms"].shape == (2, 4, 4)


def test_an_empty_grasp_set_exports_in_every_layout(tmp_path):
    empty = ExportSet(7, "j", "barrett", "mug", "mug.ply", 0.08, [])
    write_acronym(tmp_path / "e.h5", empty)
    back = read_acronym(tmp_path / "e.h5")
    assert back.grasps == [] and back.qualities["graspset/DbU_ci95"].shape == (0, 2)
    poses, flags, _ = read_graspgen(json.loads(json.dumps(graspgen_dict(empty))), "barrett")
    assert poses.shape == (0, 4, 4) and flags.size == 0
    assert moveit_grasps(empty, []) == []

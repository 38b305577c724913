"""A small, complete two-finger hand package (URDF + hand file + one STL mesh) for the hand-loading tests: a palm
mesh and two prismatic box fingers coupled by a mimic joint, in the layout users upload."""

from __future__ import annotations

from pathlib import Path

import trimesh

TINY_URDF = """<?xml version="1.0"?>
<robot name="tiny_gripper">
  <link name="base">
    <inertial><mass value="0.3"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
    <visual><geometry><mesh filename="package://tiny_gripper/meshes/palm.stl"/></geometry></visual>
    <collision><geometry><mesh filename="package://tiny_gripper/meshes/palm.stl"/></geometry></collision>
  </link>
  <link name="tcp"/>
  <joint name="tcp_joint" type="fixed">
    <origin xyz="0 0 0.09" rpy="0 0 0"/><parent link="base"/><child link="tcp"/>
  </joint>
  <link name="left_pad">
    <collision><origin xyz="0 0 0.07" rpy="0 0 0"/><geometry><box size="0.02 0.01 0.04"/></geometry></collision>
  </link>
  <link name="right_pad">
    <collision><origin xyz="0 0 0.07" rpy="0 0 0"/><geometry><box size="0.02 0.01 0.04"/></geometry></collision>
  </link>
  <joint name="left_joint" type="prismatic">
    <origin xyz="0 0.005 0.0" rpy="0 0 0"/><parent link="base"/><child link="left_pad"/>
    <axis xyz="0 1 0"/><limit lower="0" upper="0.04" effort="50" velocity="0.1"/>
  </joint>
  <joint name="right_joint" type="prismatic">
    <origin xyz="0 -0.005 0.0" rpy="0 0 0"/><parent link="base"/><child link="right_pad"/>
    <axis xyz="0 -1 0"/><limit lower="0" upper="0.04" effort="50" velocity="0.1"/>
    <mimic joint="left_joint" multiplier="1" offset="0"/>
  </joint>
</robot>
"""

TINY_HAND_FILE = """# A tiny parallel gripper (test fixture).
format = 1
name = "tiny_gripper"
description = "two box pads on prismatic joints"
urdf = "tiny.urdf"
fingers = ["left", "right"]
palm_z_m = 0.05

[frame]
link = "base"
rpy = [0.0, 0.0, 1.5707963267948966]  # the pads slide along hand X

[tcp]
link = "tcp"

[[motors]]
name = "jaw"
finger = "jaw"
joints = { left_joint = -1.0 }
v0 = 0.05
tau_m = 40.0
source = "test fixture"

[preshape.opening]
joints = { left_joint = 0.5 }
lower = 0.0
upper = 0.08
default = 0.08
unit = "m"

[[default_preshapes]]
opening = 0.08

[hold_rule]
full_links = 2
half_links = 2
full_requires = ["left_pad", "right_pad"]
"""


def palm_stl() -> bytes:
    """A 6 × 4 × 5 cm palm block (base at z = 0), as binary STL."""
    box = trimesh.creation.box(extents=(0.06, 0.04, 0.05))
    box.apply_translation([0, 0, 0.025])
    return box.export(file_type="stl")


def tiny_hand_files(urdf: str = TINY_URDF, hand_file: str = TINY_HAND_FILE) -> dict[str, bytes]:
    """The package's files by relative path."""
    return {"tiny.hand.toml": hand_file.encode(), "tiny.urdf": urdf.encode(), "meshes/palm.stl": palm_stl()}


def write_tiny_hand(folder: Path, urdf: str = TINY_URDF, hand_file: str = TINY_HAND_FILE) -> Path:
    """Write the package into ``folder``; returns the hand file's path."""
    for rel, data in tiny_hand_files(urdf, hand_file).items():
        path = folder / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(data)
    return folder / "tiny.hand.toml"

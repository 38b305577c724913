"""The Franka Emika hand (parallel jaw), as an engine-neutral :class:`HandSpec`, rebuilt from the published
``franka_description``: the hand body's collision mesh, the four collision boxes of each finger (screw mount,
carriage sledge, diagonal finger, rubber tip), the finger joint origins, axes and limits.

Hand frame: the Franka ``panda_hand`` frame turned +90° about its +Z (hand +X = panda +Y) (:data:`T_PANDA_HAND`), so +Z
is the approach direction and the fingers close along ±X as in ACRONYM's gripper convention (ACRONYM's marker has the
fingertips at x = ±0.041 m). The origin is the hand's flange face. Each finger joint's value is that finger's inner-face
(pad) distance from the centre plane x = 0 (0–40 mm), so the preshape ``opening`` (the gap between the pads, m) is twice
the joint value. Planners that command ``panda_hand`` use ``T_obj_panda = T_obj_hand @ T_HAND_PANDA``.

Sources (see ``sim/hands/data/franka/SOURCE.md``):
[FRANKA]  frankaemika/franka_ros ``franka_description/robots/common/franka_hand.xacro`` and
          ``meshes/collision/hand.stl`` (commit c11f000).
[ACRONYM] the ACRONYM data set's gripper marker (fingertips at x = ±0.041 m, z 0.066–0.112 m).
[FRANKX]  frankx documentation / Franka ROS action definitions (grasp force 0–70 N, speed up to 0.1 m/s).
"""

from __future__ import annotations

import math
from functools import lru_cache
from pathlib import Path

import numpy as np
import trimesh

from sim.hands.spec import BoxGeom, HandSpec, JointSpec, LinkSpec, MeshGeom, MotorSpec, PreshapeDof, urdf_origin
from sim.measures import HoldRule

DATA_DIR = Path(__file__).resolve().parents[2] / "sim" / "hands" / "data" / "franka"

T_PANDA_HAND = urdf_origin((0.0, 0.0, 0.0), (0.0, 0.0, math.pi / 2))  # hand frame in panda_hand coordinates
T_HAND_PANDA = np.linalg.inv(T_PANDA_HAND)  # panda_hand in the hand frame

FINGER_JOINT_Z_M = 0.0584  # [FRANKA] finger_joint1/2 origin z = 0.0584 above panda_hand
FINGER_STROKE_M = 0.040  # [FRANKA] each finger 0–0.04 m (80 mm between the pads)
TCP_Z_M = 0.1034  # [FRANKA] panda_hand_tcp at z = 0.1034 (the middle of the rubber pads)
BODY_TOP_Z_M = 0.066  # [FRANKA] hand.stl reaches z = 0.066 (the finger guides): the palm face

# [FRANKA] left finger collision boxes in the finger frame: (centre xyz, rpy, size), metres; the right finger's
# are the same mirrored in y (centre y and roll negated).
FINGER_BOXES = (
    ((0.0, 18.5e-3, 11e-3), (0.0, 0.0, 0.0), (22e-3, 15e-3, 20e-3)),  # screw mount
    ((0.0, 6.8e-3, 2.2e-3), (0.0, 0.0, 0.0), (22e-3, 8.8e-3, 3.8e-3)),  # carriage sledge
    ((0.0, 15.9e-3, 28.35e-3), (math.pi / 6, 0.0, 0.0), (17.5e-3, 7e-3, 23.5e-3)),  # diagonal finger
    ((0.0, 7.58e-3, 45.25e-3), (0.0, 0.0, 0.0), (17.5e-3, 15.2e-3, 18.5e-3)),  # rubber tip (the pad)
)
FINGER_TIP_Z_M = FINGER_JOINT_Z_M + 45.25e-3 + 18.5e-3 / 2  # top of the rubber tip: 0.1129 m

# Measure B for a parallel jaw (sim.measures): both pads on the object → 1, one pad + body → 0.5.
JAW_HOLD_RULE = HoldRule(
    full_links=2,
    half_links=2,
    full_requires=("left_finger", "right_finger"),
    description="both pads touching, object held -> 1; one pad + body -> 0.5",
)

GRASP_FORCE_N = 70.0  # [FRANKX] continuous grasp force 70 N
CLOSING_SPEED_M_S = 0.05  # [FRANKX] speed up to 0.1 m/s; half of it per finger
MASS_HAND_KG, MASS_FINGER_KG = 0.73, 0.015  # [FRANKA] inertial values of hand and finger


@lru_cache(maxsize=1)
def body_mesh() -> trimesh.Trimesh:
    """The published hand body collision mesh (convex) in the hand frame."""
    m = trimesh.load_mesh(DATA_DIR / "hand.stl", file_type="stl")
    return m.apply_transform(T_HAND_PANDA)


def _preshape_to_joints(pre: dict[str, float]) -> dict[str, float]:
    half = pre["opening"] / 2.0
    return {"left_finger_joint": half, "right_finger_joint": half}


def franka_parallel_jaw() -> HandSpec:
    """Two prismatic fingers driven by one motor (mechanically coupled like the Franka hand), force-limited."""
    body = body_mesh()
    links = [LinkSpec("hand", MASS_HAND_KG, (MeshGeom(np.asarray(body.vertices), np.asarray(body.faces)),))]
    joints = []
    for side, sign in (("left", 1.0), ("right", -1.0)):
        boxes = tuple(
            BoxGeom(size, urdf_origin((x, sign * y, z), (sign * roll, p, yaw)))
            for (x, y, z), (roll, p, yaw), size in FINGER_BOXES
        )
        links.append(LinkSpec(f"{side}_finger", MASS_FINGER_KG, boxes))
        # The finger frame is panda_hand's at the joint origin; its joint axis is ±y there (= ±x of the hand frame).
        joints.append(
            JointSpec(
                f"{side}_finger_joint",
                "prismatic",
                "hand",
                f"{side}_finger",
                T_HAND_PANDA @ urdf_origin((0.0, 0.0, FINGER_JOINT_Z_M), (0.0, 0.0, 0.0)),
                (0.0, sign, 0.0),
                0.0,
                FINGER_STROKE_M,
                "finger",
            )
        )
    # Load τ = Σ ratio·τ_joint = F_left + F_right = 2 × squeeze, so τm = 2 × the 70 N grasp force.
    motor = MotorSpec(
        "gripper_motor",
        "gripper",
        (("left_finger_joint", -1.0), ("right_finger_joint", -1.0)),
        v0=CLOSING_SPEED_M_S,
        tau_m=2.0 * GRASP_FORCE_N,
    )
    return HandSpec(
        name="parallel_jaw",
        links=tuple(links),
        joints=tuple(joints),
        motors=(motor,),
        preshape_dofs={"opening": PreshapeDof(0.0, 2 * FINGER_STROKE_M, 2 * FINGER_STROKE_M, "m")},
        finger_names=("left", "right"),
        approach_depth_m=FINGER_TIP_Z_M,
        preshape_to_joints=_preshape_to_joints,
        palm_z_m=BODY_TOP_Z_M,
        tcp_z_m=TCP_Z_M,
        default_preshapes=({"opening": 2 * FINGER_STROKE_M},),
        description="Franka Emika hand (franka_description collision mesh and finger boxes)",
        hold_rule=JAW_HOLD_RULE,
    )

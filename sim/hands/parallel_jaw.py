"""A parallel-jaw gripper in the style of the Franka Emika hand, as an engine-neutral :class:`HandSpec`.

Hand frame: origin at the gripper base (the Franka hand base, ACRONYM convention), +Z the approach direction,
fingers close along ±X. Each finger joint's value is that finger's inner-face distance from the centre plane
x = 0 (0–40 mm), so the preshape ``opening`` (the gap between the pads, m) is twice the joint value.

Sources (see ``/work/shared/notes/hand-geometry-facts.md``):
[FRANKA]  frankaemika/franka_ros ``franka_description/robots/common/franka_hand.xacro``.
[ACRONYM] the ACRONYM data set's gripper marker (fingertips at x = ±0.041 m, z 0.066–0.112 m).
[FRANKX]  frankx documentation / Franka ROS action definitions (grasp force 0–70 N, speed up to 0.1 m/s).
"""

from __future__ import annotations

from ..measures import HoldRule
from .spec import BoxGeom, HandSpec, JointSpec, LinkSpec, MotorSpec, PreshapeDof, translation

# Measure B for a parallel jaw (issue 8; sim.measures): both pads on the object → 1, one pad + body → 0.5.
JAW_HOLD_RULE = HoldRule(full_links=2, half_links=2, full_requires=("left_finger", "right_finger"),
                         description="both pads touching, object held -> 1; one pad + body -> 0.5")

FINGER_JOINT_Z_M = 0.0584   # [FRANKA] finger joints 0.0584 m above the hand base
FINGER_TIP_Z_M = 0.1124     # [ACRONYM] fingertips reach z ≈ 0.112 m (TCP at 0.1034 [FRANKA])
FINGER_STROKE_M = 0.040     # [FRANKA] each finger 0–0.04 m
FINGER_THICKNESS_M = 0.012  # approximation of the Franka finger mesh (pad face to back)
FINGER_WIDTH_M = 0.020      # approximation of the Franka finger mesh ([FRANKA] pad box 18 mm wide)
BODY_EXTENTS_M = (0.204, 0.063, FINGER_JOINT_Z_M)  # approximate bounding box of the Franka hand body mesh
GRASP_FORCE_N = 70.0        # [FRANKX] continuous grasp force 70 N
CLOSING_SPEED_M_S = 0.05    # [FRANKX] speed up to 0.1 m/s; half of it per finger
MASS_HAND_KG, MASS_FINGER_KG = 0.73, 0.015   # [FRANKA] inertial values of hand and finger


def _preshape_to_joints(pre: dict[str, float]) -> dict[str, float]:
    half = pre["opening"] / 2.0
    return {"left_finger_joint": half, "right_finger_joint": half}


def franka_parallel_jaw() -> HandSpec:
    """Two prismatic fingers driven by one motor (mechanically coupled like the Franka hand), force-limited."""
    body = LinkSpec("hand", MASS_HAND_KG, (
        BoxGeom(BODY_EXTENTS_M, translation(0, 0, BODY_EXTENTS_M[2] / 2)),))
    length = FINGER_TIP_Z_M - FINGER_JOINT_Z_M
    links = [body]
    joints = []
    for side, sign in (("left", 1.0), ("right", -1.0)):
        # The finger's inner face lies on its joint frame's x = 0 plane; the finger extends outward (sign·x).
        links.append(LinkSpec(f"{side}_finger", MASS_FINGER_KG, (
            BoxGeom((FINGER_THICKNESS_M, FINGER_WIDTH_M, length),
                    translation(sign * FINGER_THICKNESS_M / 2, 0, length / 2)),)))
        joints.append(JointSpec(f"{side}_finger_joint", "prismatic", "hand", f"{side}_finger",
                                translation(0, 0, FINGER_JOINT_Z_M), (sign, 0.0, 0.0), 0.0, FINGER_STROKE_M, "finger"))
    # Load τ = Σ ratio·τ_joint = F_left + F_right = 2 × squeeze, so τm = 2 × the 70 N grasp force.
    motor = MotorSpec("gripper_motor", "gripper",
                      (("left_finger_joint", -1.0), ("right_finger_joint", -1.0)),
                      v0=CLOSING_SPEED_M_S, tau_m=2.0 * GRASP_FORCE_N)
    return HandSpec(
        name="parallel_jaw",
        links=tuple(links),
        joints=tuple(joints),
        motors=(motor,),
        preshape_dofs={"opening": PreshapeDof(0.0, 2 * FINGER_STROKE_M, 2 * FINGER_STROKE_M, "m")},
        finger_names=("left", "right"),
        approach_depth_m=FINGER_TIP_Z_M,
        preshape_to_joints=_preshape_to_joints,
        description="Franka Emika hand style parallel jaw (franka_description / ACRONYM dimensions)",
        hold_rule=JAW_HOLD_RULE,
    )

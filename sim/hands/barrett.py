"""The Barrett BH8-280 hand (the seed's hand, Section IV), as an engine-neutral :class:`HandSpec`.

Hand frame: origin at the centre of the palm surface, +Z the approach direction (out of the palm), F3 on +Y,
F1/F2 on −Y, so spread 0 puts F1/F2 opposite F3. Each finger's proximal joint frame has the link along its +Z,
closes about its +X, and "inward" (toward the palm centre) is its −Y.

Sources (see ``/work/shared/notes/hand-geometry-facts.md``):
[HERB]    personalrobotics/herb_description ``robots/bh280.urdf.xacro`` and its meshes.
[BWIKI]   Barrett support wiki, "Hand/280 Kinematics, Joint Ranges, Conversion Factors" and "TorqueSwitch".
[GRASPIT] GraspIt! ``models/robots/Barrett/Barrett.xml``.
[ORAVE]   OpenRAVE ``src/robots/barretthand.kinbody.xml``.
"""

from __future__ import annotations

import math

import numpy as np

from .spec import BoxGeom, HandSpec, JointSpec, LinkSpec, MotorSpec, PreshapeDof, rot_x, rot_z, translation

AW_M = 0.025              # [BWIKI] Aw: spread axis of F1/F2 at ±25 mm from the palm centre (HERB ±0.025)
A1_M = 0.050              # [BWIKI] A1 / [HERB]: spread axis → proximal joint, 50 mm
A2_M = 0.070              # [BWIKI] A2 (HERB 0.0699): proximal joint → distal joint
F3_Y_M = 0.050            # [HERB] F3 proximal joint at y = +0.05 (its −0.8 mm x offset dropped)
KNUCKLE_HEIGHT_M = 0.010  # proximal joints sit above the palm surface so a closed link lies on the palm
                          # (approximation read off the [HERB] palm/knuckle meshes)
DISTAL_BEND_RAD = math.radians(40.0)  # [GRASPIT]/[HERB] fixed fingertip bend (Barrett DH Φ3 = 42° [BWIKI])
PROXIMAL_REACH_M = 0.079  # [HERB] proximal link reaches 0.079 m from its joint
DISTAL_REACH_M = 0.059    # [HERB] distal link reaches 0.059 m from its joint
LINK_WIDTH_M = 0.023      # [HERB] links about 23 mm wide
PROXIMAL_THICKNESS_M = 0.020  # approximation of the [HERB] link meshes
DISTAL_THICKNESS_M = 0.016    # approximation of the [HERB] link meshes
PALM_WIDTH_M = 0.089      # [HERB] palm 89 mm across (x)
PALM_Y_MIN_M, PALM_Y_MAX_M = -0.060, 0.065  # [HERB] palm reaches 65 mm toward F3
PALM_HEIGHT_M = 0.090     # [HERB] palm 90 mm tall (below the palm surface)

SPREAD_MAX_RAD = math.pi                 # [BWIKI] spread 0–180°
PROXIMAL_MAX_RAD = math.radians(140.0)   # [BWIKI] proximal 0–140° (GraspIt 144°)
DISTAL_MAX_RAD = math.radians(48.0)      # [HERB] distal relative 0–48°
DISTAL_RATIO = 1.0 / 3.0                 # libbarrett hand.cpp / [GRASPIT]: distal = proximal / 3 before break-away

CLOSING_SPEED_RAD_S = 2.0   # [ORAVE] maxvel 2 rad/s ("140° in ~1.2 s")
TORQUE_LIMIT_NM = 1.0       # [BWIKI] fingertip torque sensor range ±1 N·m ("about 20 N at 5 cm")
BREAKAWAY_TORQUE_NM = 0.5   # [GRASPIT] break-away torque 0.5 (its units, taken as N·m)
BREAKAWAY_SPEEDUP = 4.0 / 3.0  # [BWIKI] TorqueSwitch: after break-away the distal closes at ~4/3 its earlier rate

MASS_PALM_KG, MASS_KNUCKLE_KG, MASS_PROXIMAL_KG, MASS_DISTAL_KG = 0.609, 0.141, 0.062, 0.042  # [HERB]


def _box(extents, centre) -> BoxGeom:
    return BoxGeom(tuple(float(e) for e in extents), translation(*centre))


def _finger_links_joints(f: str, parent: str, T_parent_prox: np.ndarray) -> tuple[list[LinkSpec], list[JointSpec]]:
    prox_box = _box((LINK_WIDTH_M, PROXIMAL_THICKNESS_M, PROXIMAL_REACH_M), (0, 0, PROXIMAL_REACH_M / 2))
    dist_box = _box((LINK_WIDTH_M * 0.9, DISTAL_THICKNESS_M, DISTAL_REACH_M), (0, 0, DISTAL_REACH_M / 2))
    links = [LinkSpec(f"{f}_proximal", MASS_PROXIMAL_KG, (prox_box,)),
             LinkSpec(f"{f}_distal", MASS_DISTAL_KG, (dist_box,))]
    joints = [
        JointSpec(f"{f}_proximal_joint", "revolute", parent, f"{f}_proximal", T_parent_prox, (1.0, 0.0, 0.0),
                  0.0, PROXIMAL_MAX_RAD, "finger"),
        JointSpec(f"{f}_distal_joint", "revolute", f"{f}_proximal", f"{f}_distal",
                  translation(0, 0, A2_M) @ rot_x(DISTAL_BEND_RAD), (1.0, 0.0, 0.0), 0.0, DISTAL_MAX_RAD, "finger"),
    ]
    return links, joints


def _preshape_to_joints(pre: dict[str, float]) -> dict[str, float]:
    q = {f"{f}_{p}_joint": 0.0 for f in ("f1", "f2", "f3") for p in ("proximal", "distal")}
    q["f1_spread_joint"] = pre["spread"]
    q["f2_spread_joint"] = pre["spread"]
    return q


def barrett_bh8_280() -> HandSpec:
    """The BH8-280: palm; F1/F2 on a shared, counter-rotating spread (0–180°); F3 fixed; each finger a proximal
    (0–140°) and a distal link coupled at 1/3 with the fixed fingertip bend; break-away per finger."""
    palm = LinkSpec("palm", MASS_PALM_KG, (
        _box((PALM_WIDTH_M, PALM_Y_MAX_M - PALM_Y_MIN_M, PALM_HEIGHT_M),
             (0, (PALM_Y_MAX_M + PALM_Y_MIN_M) / 2, -PALM_HEIGHT_M / 2)),))
    links = [palm]
    joints: list[JointSpec] = []
    # F1 at −x spreads with −s about +Z, F2 at +x with +s, so they counter-rotate away from each other.
    for f, x, axis_z in (("f1", -AW_M, -1.0), ("f2", AW_M, 1.0)):
        knuckle = f"{f}_knuckle"
        links.append(LinkSpec(knuckle, MASS_KNUCKLE_KG, (
            _box((0.026, 0.026, 0.018), (0, -A1_M, KNUCKLE_HEIGHT_M - 0.011)),)))
        joints.append(JointSpec(f"{f}_spread_joint", "revolute", "palm", knuckle, translation(x, 0, 0),
                                (0.0, 0.0, axis_z), 0.0, SPREAD_MAX_RAD, "preshape"))
        # rot_z(π): the finger's −Y (inward) points to hand +Y, toward F3.
        fl, fj = _finger_links_joints(f, knuckle, translation(0, -A1_M, KNUCKLE_HEIGHT_M) @ rot_z(math.pi))
        links += fl
        joints += fj
    fl, fj = _finger_links_joints("f3", "palm", translation(0, F3_Y_M, KNUCKLE_HEIGHT_M))
    links += fl
    joints += fj
    motors = tuple(
        MotorSpec(f"{f}_motor", f, ((f"{f}_proximal_joint", 1.0), (f"{f}_distal_joint", DISTAL_RATIO)),
                  v0=CLOSING_SPEED_RAD_S, tau_m=TORQUE_LIMIT_NM,
                  breakaway_joint=f"{f}_proximal_joint", breakaway_torque=BREAKAWAY_TORQUE_NM,
                  breakaway_speedup=BREAKAWAY_SPEEDUP)
        for f in ("f1", "f2", "f3"))
    return HandSpec(
        name="barrett",
        links=tuple(links),
        joints=tuple(joints),
        motors=motors,
        preshape_dofs={"spread": PreshapeDof(0.0, SPREAD_MAX_RAD, 0.0, "rad")},
        finger_names=("f1", "f2", "f3"),
        approach_depth_m=KNUCKLE_HEIGHT_M + A2_M + DISTAL_REACH_M * math.cos(DISTAL_BEND_RAD),
        preshape_to_joints=_preshape_to_joints,
        description="Barrett BH8-280 (HERB/Barrett published dimensions)",
    )

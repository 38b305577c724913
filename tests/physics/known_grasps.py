"""The physics tests' objects and hand-placed test grasps (mesh-frame poses, known to start collision-free).

The objects are the conftest generators (seed Table I masses); the grasps were placed by hand and checked for a
collision-free open hand with :class:`sim.engine.KinematicScene`.
"""

from __future__ import annotations

import math
from functools import cache

import numpy as np
from scipy.spatial.transform import Rotation

from sim.geometry import make_pose
from sim.grasp import Grasp
from sim.objects import prepare_object
from tests.conftest import make_box, make_cylinder, make_mug

MASS_KG = {"box": 0.175, "cylinder": 0.595, "mug": 0.08}  # seed Table I: Pop-Tarts box, Fuze bottle, plastic mug
# Seed Table II friction: fingertip 0.5 (mug 0.47), table 0.3 (mug 0.19).
MU = {"box": (0.5, 0.3), "cylinder": (0.5, 0.3), "mug": (0.47, 0.19)}
_MAKERS = {"box": make_box, "cylinder": make_cylinder, "mug": make_mug}


@cache
def physics_object(name: str):
    mu_hand, mu_table = MU[name]
    return prepare_object(_MAKERS[name](), mass_kg=MASS_KG[name], mu_hand=mu_hand, mu_table=mu_table, name=name)


def barrett_side_grasp(x: float, y: float, z: float, azimuth_deg: float, spread: float = 0.0) -> Grasp:
    """Palm centre at (x, y, z) in the mesh frame, approaching horizontally toward −(cos az, sin az, 0), hand +X
    along mesh +Z, so the fingers wrap horizontally around a vertical object."""
    d = np.array([math.cos(math.radians(azimuth_deg)), math.sin(math.radians(azimuth_deg)), 0.0])
    zh = -d
    xh = np.array([0.0, 0.0, 1.0])
    return Grasp(make_pose([x, y, z], np.column_stack([xh, np.cross(zh, xh), zh])), {"spread": spread})


# The BH8-280's knuckles and F3 post stand 11.4 mm proud of its palm face (HERB meshes): the side grasps put the
# palm face that much plus 3 mm off the surface.
OFF_M = 0.0114 + 0.003


def barrett_top_grasp(z: float, yaw_deg: float, spread: float) -> Grasp:
    """Palm centre at (0, 0, z) in the mesh frame, approaching straight down, turned ``yaw_deg`` about the vertical
    (90°: F3 closes along mesh ±X)."""
    return Grasp(
        make_pose([0.0, 0.0, z], Rotation.from_euler("x", math.pi) * Rotation.from_euler("z", math.radians(yaw_deg))),
        {"spread": spread},
    )


# Barrett from above the box (top face at z = +0.07), F3 closing across its 5 cm width against F1/F2 in the tripod
# preshape (spread 60°, OpenRAVE's first Barrett–mug preshape); the palm face 15.4 mm over the top, so the knuckles and
# the F3 post (11.4 mm proud of the palm face, HERB meshes) clear it by 4 mm. (Side grasps of the 5 cm-deep box are
# not test grasps: with the distal following its 0.3214 coupling the fingertips curl past its far edges and the
# outcome flips between controller rates.)
BARRETT_TOP_BOX = barrett_top_grasp(0.0854, 90.0, math.pi / 3)

# Barrett test grasps: the box from above; palm a few mm off the side (cylinder; mug: opposite the handle).
BARRETT_GRASPS = {
    "box": BARRETT_TOP_BOX,
    "cylinder": barrett_side_grasp(0.0365 + OFF_M, 0.0, 0.0, 0.0),
    # mug: the BH8-280's palm is 89 mm across and its base 13 cm behind the palm face at the 5 cm retreat, where a 5°
    # error about the mug's COM moves it ~11 mm: the palm centre stays 70 mm above the table (at mid-height, 47.5 mm,
    # 39 % of the perturbed retreat poses touched the table; at 60 mm, 11 %)
    "mug": barrett_side_grasp(-0.04 - OFF_M, 0.0, 0.07, 180.0),
}

# More collision-free Barrett grasps per object (the same clearance; other heights, yaws and azimuths), used by
# benchmarks/trial_speed.py.
BARRETT_GRASP_SETS = {
    "box": [
        BARRETT_TOP_BOX,
        barrett_top_grasp(0.0854, 100.0, math.pi / 3),
        barrett_top_grasp(0.09, 80.0, math.pi / 3),
        barrett_top_grasp(0.0854, 270.0, math.pi / 3),
        barrett_top_grasp(0.09, 270.0, math.pi / 4),
    ],
    "cylinder": [
        barrett_side_grasp(
            (0.0365 + OFF_M) * math.cos(math.radians(a)), (0.0365 + OFF_M) * math.sin(math.radians(a)), z, a
        )
        for a, z in ((0, 0.0), (72, 0.04), (144, -0.04), (216, 0.02), (288, -0.02))
    ],
    "mug": [
        BARRETT_GRASPS["mug"],
        barrett_side_grasp(-0.04 - OFF_M, 0.0, 0.075, 180.0),
        barrett_side_grasp(-0.04 - OFF_M, 0.0, 0.08, 180.0),
        barrett_side_grasp(
            -(0.061 + OFF_M) * math.cos(math.radians(30)), -(0.061 + OFF_M) * math.sin(math.radians(30)), 0.07, 210.0
        ),
        barrett_side_grasp(-0.04 - OFF_M, 0.0, 0.072, 180.0),
    ],
}

# Parallel jaw from above the box (top face at z = +0.07), fingertips 3 cm down its 5 cm sides: a two-link pinch.
JAW_TOP_PINCH_BOX = Grasp(
    make_pose([0.0, 0.0, 0.07 + 0.1124 - 0.03], Rotation.from_euler("x", math.pi)), {"opening": 0.08}
)

# Barrett 0.5 m above the box, open: the fingers close on air.
BARRETT_IN_AIR = Grasp(make_pose([0.0, 0.0, 0.5], Rotation.from_euler("x", math.pi)), {})

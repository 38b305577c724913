"""The Barrett BH8-280 hand (the seed's hand, Section IV), as an engine-neutral :class:`HandSpec`, rebuilt from the
published HERB description: joint frames, axes, limits and the distal mimic ratio transcribed from
``robots/bh280.urdf.xacro``, collision geometry from the convex hulls of its link meshes (vendored with their
licence in ``sim/hands/data/bh280/``).

Hand frame: the HERB ``hand_base`` frame shifted along its +Z to the palm surface (:data:`PALM_SURFACE_Z_M`), so
the origin is the centre of the palm face and +Z the approach direction; F3 on +Y, F1/F2 on −Y at spread 0.
Planners that command the HERB ``hand_base`` frame use ``T_obj_base = T_obj_hand @ T_HAND_BASE``.

Joint zero (the convention a model most easily gets wrong): at proximal = 0 a finger lies flat in the palm plane
pointing radially outward, at π/2 it points along the approach (+Z), at 140° it is curled 50° past it toward the
palm centre; the distal link carries a fixed 40° bend and turns 0–48° further, mimicking 0.3214 × proximal.

Sources:
[HERB]    personalrobotics/herb_description ``robots/bh280.urdf.xacro`` and ``meshes/bh280/*.STL`` (commit 2604b90).
[BWIKI]   Barrett support wiki, "Hand/280 Kinematics, Joint Ranges, Conversion Factors" and "TorqueSwitch".
[GRASPIT] GraspIt! ``models/robots/Barrett/Barrett.xml``.
[ORAVE]   OpenRAVE ``src/robots/barretthand.kinbody.xml`` and ``test_grasping`` (Barrett–mug preshapes).
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np
import trimesh

from sim.hands.spec import HandSpec, JointSpec, LinkSpec, MeshGeom, MotorSpec, PreshapeDof, translation, urdf_origin
from sim.hulls import reduce_hull

DATA_DIR = Path(__file__).resolve().parents[2] / "sim" / "hands" / "data" / "bh280"

# [HERB] the palm face at the palm centre lies 79.3 mm above hand_base (read off hand_base.STL by a ray along −Z
# at x = y = 0; the F3 post rises to 90.4 mm, recesses beside the centre drop to 71.3 mm).
PALM_SURFACE_Z_M = 0.0793
T_HAND_BASE = translation(0.0, 0.0, -PALM_SURFACE_Z_M)  # pose of HERB hand_base in the hand frame

# [HERB] joint origins (xyz m, rpy rad) and axes, parent → child, exactly as in bh280.urdf.xacro.
J00_ORIGIN = ((-0.025, 0.0, 0.0754000000000003), (-9.27906974436996e-30, -2.56739074444568e-16, -1.5707963267949))
J00_AXIS = (0.0, 0.0, -1.0)
J01_ORIGIN = ((0.0500000000000007, 0.000799999999999971, 0.0), (1.5707963267949, 0.0, 0.0))
J02_ORIGIN = (
    (0.069935684739622, 0.00300000000000003, 0.000200000000006934),
    (-3.77533479986348e-14, -4.45260733378639e-14, 0.698131700822416),
)
J10_ORIGIN = ((0.025, 0.0, 0.0754), (-9.2871e-30, -0.0058448, -1.5708))
J10_AXIS = tuple(np.array([0.0058448, 0.0, 0.99998]) / np.linalg.norm([0.0058448, 0.0, 0.99998]))  # unit
J11_ORIGIN = (
    (0.0499991459461259, 0.000799999999999367, -0.000292240753933679),
    (1.5707963267949, 0.0, -4.93038065763132e-32),
)
J12_ORIGIN = (
    (0.0699356847396015, 0.00300000000003377, 0.000199999999999378),
    (1.95799899548702e-16, 2.29686057908074e-16, 0.700079983587682),
)
J21_ORIGIN = (
    (-0.000799999999999992, 0.05, 0.0754000000000003),
    (1.5707963267949, 2.77555756156289e-17, 1.5707963267949),
)
J22_ORIGIN = (
    (0.0699356847396236, 0.00300000000000011, 0.000199999999999993),
    (5.6276902721421e-16, 5.75421399737176e-16, 0.698131700797743),
)
FINGER_AXIS = (0.0, 0.0, 1.0)  # [HERB] every proximal and distal joint turns about its frame's +Z

SPREAD_MAX_RAD = 3.14159265359  # [HERB] j00/j10 0–π (Barrett: spread 0–180° [BWIKI])
PROXIMAL_MAX_RAD = 2.44346095279  # [HERB] j01/j11/j21 0–140° (GraspIt 144°)
DISTAL_MAX_RAD = 0.837758040957  # [HERB] j02/j12/j22 0–48°
DISTAL_REACH_M = 0.059  # [HERB] finger*_2.STL reaches 59 mm from the distal joint
DISTAL_RATIO = 0.321428571429  # [HERB] mimic j02 = 0.3214 × j01 (= 45/140; libbarrett uses 1/3)

CLOSING_SPEED_RAD_S = 2.0  # [HERB] velocity 2.0 rad/s, [ORAVE] maxvel 2 rad/s ("140° in ~1.2 s")
TORQUE_LIMIT_NM = 1.0  # [BWIKI] fingertip torque sensor range ±1 N·m ("about 20 N at 5 cm")
BREAKAWAY_TORQUE_NM = 0.5  # [GRASPIT] break-away torque 0.5 (its units, taken as N·m)
BREAKAWAY_SPEEDUP = 4.0 / 3.0  # [BWIKI] TorqueSwitch: after break-away the distal closes at ~4/3 its earlier rate

# [HERB] link masses (inertial blocks of bh280.urdf.xacro).
MASS_PALM_KG, MASS_KNUCKLE_KG, MASS_PROXIMAL_KG, MASS_DISTAL_KG = 0.60858, 0.14109, 0.062139, 0.04166

HULL_TOL_M = 0.001  # each link hull is reduced to the vertices that keep every mesh vertex within 1 mm of it
# The palm is three hulls: the body below the palm plate, the plate, and the F3 post above the palm face
# (one hull over plate and post would raise the palm face by up to 11 mm beside the post).
PALM_BODY_TOP_Z_M = 0.066  # [HERB] hand_base.STL: the cylindrical body ends and the palm plate begins
PALM_POST_Z_M = 0.0795  # [HERB] hand_base.STL: above the palm face only the F3 post remains

# The sampler's defaults (f1, f2, f3, spread): spread 0 with the fingers at 0.5 rad (OpenRAVE test_grasping's second
# Barrett–mug preshape [ORAVE]), 0.8 rad and flat, chosen by the held share measured in docs/prefilter.md.
DEFAULT_PRESHAPES = ((0.5, 0.5, 0.5, 0.0), (0.8, 0.8, 0.8, 0.0), (0.0, 0.0, 0.0, 0.0))

# Published pairs that overlap at their joints: the F1/F2 proximal links turn inside the palm's knuckle slots.
SELF_COLLISION_IGNORE = (("palm", "f1_proximal"), ("palm", "f2_proximal"))


def _load(name: str) -> trimesh.Trimesh:
    return trimesh.load_mesh(DATA_DIR / f"{name}.stl", file_type="stl")


def _hull_geom(points: np.ndarray, T: np.ndarray) -> MeshGeom:
    hull = reduce_hull(points, HULL_TOL_M)
    return MeshGeom(np.asarray(hull.vertices), np.asarray(hull.faces), T)


def _surface_points(mesh: trimesh.Trimesh, n: int = 20000) -> np.ndarray:
    """Mesh vertices plus an even, seeded surface sample, so cells cut by planes keep points along the cuts."""
    pts, _ = trimesh.sample.sample_surface_even(mesh, n, seed=0)
    return np.vstack([mesh.vertices, pts])


#: The HERB mesh file (``sim/hands/data/bh280/<name>.stl``) of each link.
LINK_MESH_FILES = {
    "palm": "hand_base",
    "f1_knuckle": "finger0_0",
    "f1_proximal": "finger0_1",
    "f1_distal": "finger0_2",
    "f2_knuckle": "finger1_0",
    "f2_proximal": "finger1_1",
    "f2_distal": "finger1_2",
    "f3_proximal": "finger2_1",
    "f3_distal": "finger2_2",
}


@lru_cache(maxsize=1)
def link_geometry() -> dict[str, tuple[MeshGeom, ...]]:
    """Collision geometry per link name, in that link's frame (the palm in the hand frame)."""
    palm = _surface_points(_load("hand_base"))
    z = palm[:, 2]
    cells = (z < PALM_BODY_TOP_Z_M, (z >= PALM_BODY_TOP_Z_M) & (z <= PALM_POST_Z_M), z > PALM_POST_Z_M)
    geoms = {"palm": tuple(_hull_geom(palm[c], T_HAND_BASE) for c in cells)}
    for link, f in LINK_MESH_FILES.items():
        if link == "palm":
            continue
        geoms[link] = (_hull_geom(_load(f).vertices, np.eye(4)),)
    return geoms


def link_mesh(link: str) -> trimesh.Trimesh:
    """The published (fine, non-convex) mesh of a link in its frame (the palm in the hand frame), for drawings and
    for tests against the collision hulls."""
    name = LINK_MESH_FILES[link]
    m = _load(name)
    return m.apply_transform(T_HAND_BASE) if link == "palm" else m


def _from_base(origin) -> np.ndarray:
    """A joint origin given in hand_base coordinates, re-expressed in the hand frame."""
    return T_HAND_BASE @ urdf_origin(*origin)


def _preshape_to_joints(pre: dict[str, float]) -> dict[str, float]:
    q = {"f1_spread_joint": pre["spread"], "f2_spread_joint": pre["spread"]}
    for f in ("f1", "f2", "f3"):
        q[f"{f}_proximal_joint"] = pre[f]
        q[f"{f}_distal_joint"] = min(DISTAL_RATIO * pre[f], DISTAL_MAX_RAD)
    return q


def barrett_bh8_280() -> HandSpec:
    """The BH8-280: palm; F1/F2 on a shared, counter-rotating spread (0–180°); F3 fixed; each finger a proximal
    (0–140° from flat) and a distal link (fixed 40° bend, 0–48° more, coupled 0.3214 × proximal) with break-away.
    Preshape DOFs: ``spread`` and the start angles ``f1``, ``f2``, ``f3`` of the proximal joints (rad)."""
    g = link_geometry()
    links = [LinkSpec("palm", MASS_PALM_KG, g["palm"])]
    joints: list[JointSpec] = []
    for f, spread_origin, spread_axis, prox_origin, dist_origin in (
        ("f1", J00_ORIGIN, J00_AXIS, J01_ORIGIN, J02_ORIGIN),
        ("f2", J10_ORIGIN, J10_AXIS, J11_ORIGIN, J12_ORIGIN),
    ):
        links.append(LinkSpec(f"{f}_knuckle", MASS_KNUCKLE_KG, g[f"{f}_knuckle"]))
        joints.append(
            JointSpec(
                f"{f}_spread_joint",
                "revolute",
                "palm",
                f"{f}_knuckle",
                _from_base(spread_origin),
                spread_axis,
                0.0,
                SPREAD_MAX_RAD,
                "preshape",
            )
        )
        joints += _finger_joints(f, f"{f}_knuckle", urdf_origin(*prox_origin), urdf_origin(*dist_origin))
    joints += _finger_joints("f3", "palm", _from_base(J21_ORIGIN), urdf_origin(*J22_ORIGIN))
    for f in ("f1", "f2", "f3"):
        links.append(LinkSpec(f"{f}_proximal", MASS_PROXIMAL_KG, g[f"{f}_proximal"]))
        links.append(LinkSpec(f"{f}_distal", MASS_DISTAL_KG, g[f"{f}_distal"]))
    # Parent links before children, as HandSpec requires for forward kinematics.
    order = {"palm": 0, "f1_knuckle": 1, "f2_knuckle": 2}
    links.sort(key=lambda link: order.get(link.name, 3))
    motors = tuple(
        MotorSpec(
            f"{f}_motor",
            f,
            ((f"{f}_proximal_joint", 1.0), (f"{f}_distal_joint", DISTAL_RATIO)),
            v0=CLOSING_SPEED_RAD_S,
            tau_m=TORQUE_LIMIT_NM,
            breakaway_joint=f"{f}_proximal_joint",
            breakaway_torque=BREAKAWAY_TORQUE_NM,
            breakaway_speedup=BREAKAWAY_SPEEDUP,
            torque_split="load",
        )
        for f in ("f1", "f2", "f3")
    )
    proximal = PreshapeDof(0.0, PROXIMAL_MAX_RAD, 0.0, "rad")
    return HandSpec(
        name="barrett",
        links=tuple(links),
        joints=tuple(joints),
        motors=motors,
        preshape_dofs={
            "spread": PreshapeDof(0.0, SPREAD_MAX_RAD, 0.0, "rad"),
            "f1": proximal,
            "f2": proximal,
            "f3": proximal,
        },
        finger_names=("f1", "f2", "f3"),
        # Farthest reach along +Z over all preshapes: a finger pointing along the approach.
        approach_depth_m=J21_ORIGIN[0][2] - PALM_SURFACE_Z_M + J22_ORIGIN[0][0] + DISTAL_REACH_M,
        preshape_to_joints=_preshape_to_joints,
        description="Barrett BH8-280 (HERB bh280.urdf.xacro joint frames and link meshes)",
        self_collision_ignore=SELF_COLLISION_IGNORE,
        palm_z_m=0.0,
        default_preshapes=tuple({"f1": a, "f2": b, "f3": c, "spread": s} for a, b, c, s in DEFAULT_PRESHAPES),
    )


def _finger_joints(f: str, parent: str, T_parent_prox: np.ndarray, T_prox_dist: np.ndarray) -> list[JointSpec]:
    return [
        JointSpec(
            f"{f}_proximal_joint",
            "revolute",
            parent,
            f"{f}_proximal",
            T_parent_prox,
            FINGER_AXIS,
            0.0,
            PROXIMAL_MAX_RAD,
            "finger",
        ),
        JointSpec(
            f"{f}_distal_joint",
            "revolute",
            f"{f}_proximal",
            f"{f}_distal",
            T_prox_dist,
            FINGER_AXIS,
            0.0,
            DISTAL_MAX_RAD,
            "finger",
        ),
    ]

"""The dartpy seam: the only module of graspset that imports ``dartpy``.

It builds DART worlds from an :class:`~sim.objects.ObjectModel` and an engine-neutral
:class:`~sim.hands.spec.HandSpec`, and exposes two scenes:

* :class:`KinematicScene` — object fixed at its resting pose, the table, the hand posed kinematically; collision
  queries only (static grasping, candidate filtering, pictures).
* :class:`DynamicScene` — the dynamic trial's world: the object a free rigid body under gravity on a fixed table,
  the hand's wrist a velocity-controlled free joint, finger joints SERVO actuators (velocity command, force limit),
  preshape joints velocity-locked. The closing law itself lives in :mod:`sim.trial`.

Frames: world has the table top at z = 0 and +Z up; the hand skeleton's root body has the hand frame; the object
body's frame is the object mesh frame. The measured dartpy behaviour this module relies on (the "field notes" cited
below) is checked by ``tests/physics/test_engine_facts.py``.
"""

from __future__ import annotations

import hashlib
import math
import os
import threading
from dataclasses import dataclass
from typing import Any, cast

import dartpy as dart
import numpy as np
import trimesh

from .contact import Contact
from .errors import InvalidSettings
from .geometry import invert
from .hands.spec import BoxGeom, CylinderGeom, HandSpec, SphereGeom
from .hulls import reduce_hull, shape_dir, support_hull

TABLE_EXTENTS_M = (2.0, 2.0, 0.1)  # the fixed table box; its top face is the plane z = 0
GRAVITY_M_S2 = 9.81  # standard gravity
DETECTORS = ("ode", "fcl", "bullet", "dart")
FRICTION_MODELS = ("cone", "pyramid")  # see "Friction cone" below and docs/friction.md

_shape_lock = threading.Lock()
_mesh_shape_cache: dict[str, list] = {}


def _pieces_key(pieces: tuple[trimesh.Trimesh, ...]) -> str:
    h = hashlib.sha256()
    for p in pieces:
        h.update(np.ascontiguousarray(p.vertices, dtype=np.float64).tobytes())
        h.update(np.ascontiguousarray(p.faces, dtype=np.int64).tobytes())
    return h.hexdigest()[:24]


def mesh_shapes(pieces: tuple[trimesh.Trimesh, ...]) -> list:
    """DART mesh shapes for convex (or any) trimesh pieces in metres, cached by content.

    dartpy cannot build a MeshShape from arrays, so each piece is written once as STL and loaded through a tiny
    URDF by ``DartLoader``; the shape objects are reused by every world of the process.
    """
    key = _pieces_key(pieces)
    with _shape_lock:
        if key in _mesh_shape_cache:
            return _mesh_shape_cache[key]
        d = shape_dir() / key
        d.mkdir(exist_ok=True)
        parts = []
        for i, p in enumerate(pieces):
            path = d / f"piece_{i}.stl"
            if not path.exists():
                tmp = d / f".piece_{i}.{os.getpid()}.stl"
                p.export(tmp, file_type="stl")
                os.replace(tmp, path)
            parts.append(f'<collision><geometry><mesh filename="{path.as_uri()}"/></geometry></collision>')
        urdf = f'<robot name="pieces"><link name="body">{"".join(parts)}</link></robot>'
        skel = dart.utils.DartLoader().parseSkeletonString(urdf, dart.common.Uri("file:///"))
        if skel is None:
            raise InvalidSettings("DART could not load the object's collision pieces")
        bn = skel.getBodyNode(0)
        shapes = [bn.getShapeNode(i).getShape() for i in range(bn.getNumShapeNodes())]
        _mesh_shape_cache[key] = shapes
        return shapes


def dart_urdf_link_poses(
    urdf_path: str, q: dict[str, float], package_dirs: dict[str, str] | None = None
) -> dict[str, np.ndarray]:
    """``T_root_link`` (4×4, m) of every link of the URDF at ``urdf_path`` with joints at ``q`` (rad or m; missing
    joints 0), as DART's own URDF loader (urdfdom) builds the model: an independent check of the URDF reader
    :mod:`sim.hands.urdf`, which the hands are built from. ``package_dirs`` maps ``package://`` names to folders."""
    loader = dart.utils.DartLoader()
    for name, folder in (package_dirs or {}).items():
        loader.addPackageDirectory(name, os.path.abspath(folder))
    skel = loader.parseSkeleton(dart.common.Uri.createFromPath(os.path.abspath(urdf_path)))
    if skel is None:
        raise InvalidSettings(f"DART could not load {urdf_path}")
    for i in range(skel.getNumJoints()):
        joint = skel.getJoint(i)
        if joint.getNumDofs() == 1:
            joint.setPosition(0, float(q.get(joint.getName(), 0.0)))
    root = skel.getRootBodyNode().getWorldTransform().matrix()
    T_root_world = invert(root)
    return {
        skel.getBodyNode(i).getName(): T_root_world @ skel.getBodyNode(i).getWorldTransform().matrix()
        for i in range(skel.getNumBodyNodes())
    }


def _detector(name: str):
    if name == "ode":
        return dart.collision.OdeCollisionDetector()
    if name == "fcl":
        return dart.collision.FCLCollisionDetector()
    if name == "bullet":
        return dart.collision.BulletCollisionDetector()
    if name == "dart":
        return dart.collision.DARTCollisionDetector()
    raise InvalidSettings(f"unknown collision detector {name!r}; one of {DETECTORS}")


def _add_shape(bn, shape, name: str, mu: float, restitution: float = 0.0, T: np.ndarray | None = None):
    sn = bn.createShapeNode(shape)
    sn.setName(name)
    sn.createCollisionAspect()
    sn.createVisualAspect()
    dyn = sn.createDynamicsAspect()
    dyn.setFrictionCoeff(float(mu))
    dyn.setRestitutionCoeff(float(restitution))
    if T is not None:
        sn.setRelativeTransform(dart.math.Isometry3(np.asarray(T, float)))
    return sn


def _iso(T: np.ndarray):
    return dart.math.Isometry3(np.asarray(T, dtype=float))


def _build_table(mu: float):
    skel = dart.dynamics.Skeleton("table")
    _, bn = skel.createWeldJointAndBodyNodePair()
    bn.setName("table")
    T = np.eye(4)
    T[2, 3] = -TABLE_EXTENTS_M[2] / 2
    _add_shape(bn, dart.dynamics.BoxShape(np.array(TABLE_EXTENTS_M)), "table#0", mu, T=T)
    return skel


_reduced_cache: dict[tuple[Any, ...], tuple[Any, ...]] = {}


def reduced_pieces(obj, tol_m: float | None) -> tuple[trimesh.Trimesh, ...]:
    """``obj.collision_pieces`` with each convex piece's hull reduced to within ``tol_m`` (None: as is)."""
    pieces = tuple(obj.collision_pieces)
    if not tol_m:
        return pieces
    key = (obj.sha256, len(pieces), tol_m)
    if key not in _reduced_cache:
        if len(_reduced_cache) > 32:
            _reduced_cache.clear()
        _reduced_cache[key] = (obj.collision_pieces, tuple(reduce_hull(p.vertices, tol_m) for p in pieces))
    return _reduced_cache[key][1]


def _build_object(obj, mu: float, mobile: bool, support_tol_m: float | None = None, piece_tol_m: float | None = None):
    """The object skeleton: body ``object`` (frame = mesh frame) carries the collision pieces (hulls reduced within
    ``piece_tol_m``); with ``support_tol_m`` a welded body ``object_support`` carries the object's reduced convex
    hull, used against the table instead of the pieces."""
    skel = dart.dynamics.Skeleton("object")
    joint, bn = skel.createFreeJointAndBodyNodePair()
    bn.setName("object")
    bn.setInertia(dart.dynamics.Inertia(float(obj.mass_kg), np.asarray(obj.com, float), np.asarray(obj.inertia, float)))
    for i, shape in enumerate(mesh_shapes(reduced_pieces(obj, piece_tol_m))):
        _add_shape(bn, shape, f"object#{i}", mu)
    support = None
    if support_tol_m is not None:
        _, support = skel.createWeldJointAndBodyNodePair(bn)
        support.setName("object_support")
        support.setInertia(dart.dynamics.Inertia(1e-6, np.asarray(obj.com, float), np.eye(3) * 1e-12))
        key = (obj.sha256, "support", support_tol_m)
        if key not in _reduced_cache:
            _reduced_cache[key] = (obj.mesh, (support_hull(obj.mesh, support_tol_m),))
        shape = mesh_shapes(_reduced_cache[key][1])[0]
        _add_shape(support, shape, "object#support", mu)
    joint.setPositions(dart.dynamics.FreeJoint.convertToPositions(_iso(obj.T_world_obj)))
    skel.setMobile(mobile)
    return skel, joint, bn, support


def _link_inertia(link) -> object:
    """Mass properties of a hand link: its mass spread uniformly over its boxes (the default BodyNode inertia is
    1 kg·m², which makes a 1 N·m finger motor accelerate at 1 rad/s²)."""
    mass = max(link.mass_kg, 1e-3)
    if not link.geoms:
        return dart.dynamics.Inertia(mass, np.zeros(3), np.eye(3) * 1e-6)
    meshes = [g.mesh() for g in link.geoms]
    vol = np.array([m.volume for m in meshes])
    com = sum(v * m.center_mass for v, m in zip(vol, meshes)) / vol.sum()
    inertia = np.zeros((3, 3))
    for v, m in zip(vol, meshes):
        mi = mass * v / vol.sum()
        d = m.center_mass - com
        inertia += m.moment_inertia / m.mass * mi + mi * (np.dot(d, d) * np.eye(3) - np.outer(d, d))
    return dart.dynamics.Inertia(mass, com, inertia)


@dataclass
class _HandModel:
    """The dartpy handles of a built hand (dartpy ships no type information, hence ``Any``)."""

    skel: Any
    root_joint: Any
    bodies: dict[str, Any]
    joints: dict[str, Any]


def _build_hand(hand: HandSpec, mu: float, T_world_hand: np.ndarray, q: dict[str, float]) -> _HandModel:
    skel = dart.dynamics.Skeleton(f"hand_{hand.name}")
    root_joint, root = skel.createFreeJointAndBodyNodePair()
    root.setName(hand.links[0].name)
    bodies = {hand.links[0].name: root}
    joints = {}
    links = {link.name: link for link in hand.links}
    for js in hand.joints:
        parent = bodies[js.parent]
        if js.kind == "revolute":
            props = dart.dynamics.RevoluteJointProperties()
            joint, bn = skel.createRevoluteJointAndBodyNodePair(parent, props)
        elif js.kind == "prismatic":
            props = dart.dynamics.PrismaticJointProperties()
            joint, bn = skel.createPrismaticJointAndBodyNodePair(parent, props)
        else:
            raise InvalidSettings(f"joint kind {js.kind!r} is not supported")
        joint.setName(js.name)
        joint.setAxis(np.asarray(js.axis, float))
        joint.setTransformFromParentBodyNode(_iso(js.T_parent_joint))
        joint.setPositionLowerLimit(0, js.lower)
        joint.setPositionUpperLimit(0, js.upper)
        joint.setLimitEnforcement(True)
        bn.setName(js.child)
        bodies[js.child] = bn
        joints[js.name] = joint
    for name, bn in bodies.items():
        link = links[name]
        bn.setInertia(_link_inertia(link))
        bn.setGravityMode(False)  # the hand is kinematic in the seed's model (III-A): no hand dynamics
        for i, g in enumerate(link.geoms):
            if isinstance(g, BoxGeom):
                _add_shape(bn, dart.dynamics.BoxShape(np.asarray(g.extents, float)), f"{name}#{i}", mu, T=g.T_link_geom)
            elif isinstance(g, CylinderGeom):  # DART's cylinder is along its z, like URDF's
                _add_shape(bn, dart.dynamics.CylinderShape(g.radius, g.length), f"{name}#{i}", mu, T=g.T_link_geom)
            elif isinstance(g, SphereGeom):
                _add_shape(bn, dart.dynamics.SphereShape(g.radius), f"{name}#{i}", mu, T=g.T_link_geom)
            else:  # a convex mesh, already posed in the link frame
                _add_shape(bn, mesh_shapes((g.mesh(),))[0], f"{name}#{i}", mu)
    # Finger–finger and finger–palm contacts are real (a finger stops at the palm or another finger); parent–child
    # pairs and the hand's declared overlapping pairs are left out.
    skel.setSelfCollisionCheck(True)
    skel.setAdjacentBodyCheck(False)
    root_joint.setPositions(dart.dynamics.FreeJoint.convertToPositions(_iso(T_world_hand)))
    for name, value in q.items():
        if name in joints:
            joints[name].setPosition(0, float(value))
    return _HandModel(skel, root_joint, bodies, joints)


def _ignore_hand_pairs(flt, hand: HandSpec, model: _HandModel) -> None:
    """Blacklist the hand's declared overlapping link pairs (:attr:`HandSpec.self_collision_ignore`) in ``flt``."""
    for a, b in hand.self_collision_ignore:
        flt.addBodyNodePairToBlackList(model.bodies[a], model.bodies[b])


# --- Friction cone -------------------------------------------------------------------------------------------------
# DART's boxed LCP (Dantzig, PGS fallback) bounds each contact's friction impulse in two tangent directions
# separately, |f1| ≤ μ fn and |f2| ≤ μ fn: a pyramid whose capacity along a direction at angle θ to its edges is
# μ fn / max(|cos θ|, |sin θ|) — √2·μ fn on the diagonals (measured: a block resists 1.00 μmg along x, 1.42 μmg at
# 45°). dartpy 6.20 binds neither the per-ShapeNode first friction direction nor separate μ1/μ2, and the NSGS
# solver's true cone made our trials 5–120× slower and changed their outcomes (docs/friction.md). So the "cone"
# model keeps the pyramid and rescales it: every few steps each ShapeNode whose μ we own (the table, every hand
# link) gets μ' = μ · mean_k max(|u_k·t1_k|, |u_k·t2_k|), u_k being the direction of contact k's tangential force
# in the last step and (t1_k, t2_k) DART's tangent basis of that contact (ContactConstraint::getTangentBasisMatrixODE,
# dart/constraint/ContactConstraint.cpp), the mean weighted by |f_t,k|. The box's capacity along u_k is then exactly
# μ fn: slip starts at μ fn in every direction, and while sliding |f_t| settles at μ fn (a fixed point of the
# update). Not modelled: the friction force's direction while sliding (a box corner, not −v̂) and torsion within one
# ShapeNode's contact patch beyond the weighted mean.

#: Steps between two updates of the compensated coefficients (5 ms at the trial's default dt of 0.5 ms; its controller
#: runs every 20 steps). Updating every step gave the same slide onsets and sliding forces at ~2x the trial time.
FRICTION_UPDATE_EVERY = 10
#: Tangential force (N) below which a contact carries no direction information and is ignored by the update.
FRICTION_MIN_TANGENTIAL_N = 1e-6
_TANGENT_EPS2 = 1e-12  # DART_CONTACT_CONSTRAINT_EPSILON_SQUARED in ContactConstraint.cpp
_SQRT_HALF = math.sqrt(0.5)


def dart_tangent_basis(normal: tuple[float, float, float]) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """DART's two friction directions ``(t1, t2)`` (world frame, unit) for one contact ``normal``, as
    ``ContactConstraint::getTangentBasisMatrixODE`` builds them with the default first friction direction (world
    +Z): t2 = unit(n × Z) (falling back to n × X, then n × Y), t1 = t2 rotated +90° about n, i.e. n × t2.

    Plain floats, not numpy: it runs for every contact every few steps, on a handful of contacts at a time."""
    x, y, z = normal
    if x * x + y * y >= _TANGENT_EPS2:
        a, b, c = y, -x, 0.0  # n × Z
    elif y * y + z * z >= _TANGENT_EPS2:
        a, b, c = 0.0, z, -y  # n × X
    else:
        a, b, c = -z, 0.0, x  # n × Y
    r = math.sqrt(a * a + b * b + c * c)
    a, b, c = a / r, b / r, c / r
    return (y * c - z * b, z * a - x * c, x * b - y * a), (a, b, c)


def pyramid_capacity_ratio(
    normal: tuple[float, float, float], force: tuple[float, float, float]
) -> tuple[float, float]:
    """For one contact with world ``normal`` and contact ``force`` (N): ``(max(|u·t1|, |u·t2|), |f_t|)`` — the ratio
    is 1 along a pyramid edge and 1/√2 on a diagonal, u = the tangential force's direction, |f_t| its magnitude
    (N). μ·ratio is the coefficient whose pyramid holds exactly μ fn along u."""
    nx, ny, nz = normal
    fx, fy, fz = force
    fn = fx * nx + fy * ny + fz * nz
    tx, ty, tz = fx - fn * nx, fy - fn * ny, fz - fn * nz
    mag = math.sqrt(tx * tx + ty * ty + tz * tz)
    if mag <= 0.0:
        return 1.0, mag
    t1, t2 = dart_tangent_basis(normal)
    comp = max(abs(tx * t1[0] + ty * t1[1] + tz * t1[2]), abs(tx * t2[0] + ty * t2[1] + tz * t2[2]))
    return min(1.0, max(_SQRT_HALF, comp / mag)), mag


_ENV = {"object", "table"}


_LIMIT_SNAP = 1e-9  # rad or m: a position error this small is rounding, not a load (see set_finger_servo)


def _shape_owner(contact_object) -> str:
    """The ``link#i`` name of the ShapeNode behind a collision object → the link (or "object"/"table") name."""
    return contact_object.getShapeFrame().getName().split("#", 1)[0]


class KinematicScene:
    """Object fixed at its resting pose, table, and the hand as a kinematic skeleton. Collision queries only.

    Poses given to and returned by this class are in the object mesh frame.
    """

    def __init__(self, obj, hand: HandSpec, detector: str = "ode"):
        self.obj = obj
        self.hand = hand
        self._detector = _detector(detector)
        self.T_world_obj = np.asarray(obj.T_world_obj, float)
        self._T_obj_world = invert(self.T_world_obj)
        self._table = _build_table(obj.mu_table)
        self._object, _, _, _ = _build_object(obj, obj.mu_hand, mobile=False)
        self._q = hand.initial_joint_positions({})
        self._T_obj_hand = np.eye(4)
        self._hand = _build_hand(hand, obj.mu_hand, self.T_world_obj, self._q)
        self._hand_group = self._detector.createCollisionGroup()
        self._hand_group.addShapeFramesOf(self._hand.skel)
        self._obj_group = self._detector.createCollisionGroup()
        self._obj_group.addShapeFramesOf(self._object)
        self._env_group = self._detector.createCollisionGroup()
        self._env_group.addShapeFramesOf(self._object)
        self._env_group.addShapeFramesOf(self._table)
        self._option = dart.collision.CollisionOption()
        self._self_filter = dart.collision.BodyNodeCollisionFilter()
        _ignore_hand_pairs(self._self_filter, hand, self._hand)
        self._self_option = dart.collision.CollisionOption(True, 1000, self._self_filter)

    def set_hand(self, T_obj_hand: np.ndarray, joints: dict[str, float] | None = None) -> None:
        """Pose the hand (``T_obj_hand``, object mesh frame) with a preshape (preshape DOF names) or a full joint
        vector (joint names); unnamed joints keep the hand's open defaults."""
        joints = dict(joints or {})
        pre = {k: v for k, v in joints.items() if k in self.hand.preshape_dofs}
        q = self.hand.initial_joint_positions(pre)
        for k, v in joints.items():
            if k not in self.hand.preshape_dofs:
                if k not in self._hand.joints:
                    from .errors import InvalidGrasp

                    raise InvalidGrasp(f"hand {self.hand.name!r} has no joint or preshape DOF {k!r}")
                q[k] = float(v)
        self._T_obj_hand = np.asarray(T_obj_hand, float)
        self._hand.root_joint.setPositions(
            dart.dynamics.FreeJoint.convertToPositions(_iso(self.T_world_obj @ self._T_obj_hand))
        )
        self.set_joint_positions(q)

    def finger_joint_names(self) -> list[str]:
        """The closing joints (proximal/distal or prismatic)."""
        return self.hand.finger_joint_names()

    def joint_positions(self) -> dict[str, float]:
        return dict(self._q)

    def set_joint_positions(self, q: dict[str, float]) -> None:
        """Set joints by name (rad or m); values are clipped to the joint limits."""
        for name, value in q.items():
            lo, hi = self.joint_limits(name)
            v = min(max(float(value), lo), hi)
            self._hand.joints[name].setPosition(0, v)
            self._q[name] = v

    def joint_limits(self, name: str) -> tuple[float, float]:
        js = self.hand.joint(name)
        return js.lower, js.upper

    def _collide(self, other_group) -> list:
        result = dart.collision.CollisionResult()
        self._hand_group.collide(other_group, self._option, result)
        return list(result.getContacts())

    def contacts(self, with_table: bool = True) -> list[Contact]:
        """Current hand–object (and hand–table) contacts; point and normal (out of the object / table, toward the
        hand) in the object mesh frame."""
        raw = self._collide(self._env_group if with_table else self._obj_group)
        R = self._T_obj_world[:3, :3]
        out = []
        for c in raw:
            a, b = _shape_owner(c.collisionObject1), _shape_owner(c.collisionObject2)
            n = np.asarray(c.normal, float)
            # DART's contact normal points from collisionObject2 toward collisionObject1.
            if a in ("object", "table"):
                link, other, n = b, a, -n
            else:
                link, other = a, b
            p = self._T_obj_world @ np.append(np.asarray(c.point, float), 1.0)
            out.append(Contact(link=link, other=other, point=p[:3], normal=R @ n, depth=float(c.penetrationDepth)))
        return out

    def self_collisions(self) -> list[tuple[str, str, float]]:
        """Pairs of hand links that touch or interpenetrate at the current configuration, as (link, link, deepest
        penetration m), excluding parent–child pairs and :attr:`HandSpec.self_collision_ignore`."""
        result = dart.collision.CollisionResult()
        self._hand_group.collide(self._self_option, result)
        deepest: dict[tuple[str, str], float] = {}
        for c in result.getContacts():
            a, b = sorted((_shape_owner(c.collisionObject1), _shape_owner(c.collisionObject2)))
            deepest[(a, b)] = max(deepest.get((a, b), 0.0), float(c.penetrationDepth))
        return [(a, b, d) for (a, b), d in sorted(deepest.items())]

    def in_collision(self) -> bool:
        """True if the hand at its current configuration touches or penetrates the object or the table."""
        return bool(self._hand_group.collide(self._env_group, self._option, None))

    def in_self_collision(self) -> bool:
        """True if two hand links touch (parent–child pairs and :attr:`HandSpec.self_collision_ignore` excepted)."""
        return bool(self._hand_group.collide(self._self_option, dart.collision.CollisionResult()))

    def link_meshes(self, visual: bool = False) -> list[tuple[str, trimesh.Trimesh]]:
        """Each hand link's geometry posed in the object mesh frame at the current configuration; with ``visual``
        its visual meshes where it has any (:attr:`LinkSpec.visuals`), else its collision geometry."""
        out = []
        for link in self.hand.links:
            bn = self._hand.bodies[link.name]
            T = self._T_obj_world @ bn.getWorldTransform().matrix()
            parts = [g.mesh() for g in (link.visuals if visual and link.visuals else link.geoms)]
            if not parts:
                continue
            m = cast(trimesh.Trimesh, trimesh.util.concatenate(parts)) if len(parts) > 1 else parts[0]
            m.apply_transform(T)
            out.append((link.name, m))
        return out

    def link_poses(self) -> dict[str, np.ndarray]:
        """``T_obj_link`` of every hand link at the current configuration."""
        return {name: self._T_obj_world @ bn.getWorldTransform().matrix() for name, bn in self._hand.bodies.items()}


@dataclass(frozen=True)
class ContactReading:
    """One contact of a dynamic step in the world frame: ``force`` (N) is the force *on* ``a`` (by ``b``)."""

    a: str
    b: str
    point: np.ndarray
    normal: np.ndarray
    depth: float
    force: np.ndarray


class DynamicScene:
    """The dynamic trial's DART world (see the module docstring). All poses and vectors are in the world frame.

    ``dt`` (s) is the integration step. ``support_tol_m`` (None: off) makes the object touch the table through its
    convex hull reduced within that tolerance (:func:`support_hull`) instead of its collision pieces; ``piece_tol_m``
    reduces each collision piece's hull the same way for the hand contacts. ``matrix_free`` turns on the constraint
    solver's matrix-free contact option (field notes: much faster with many contacts, at the price of slow creep at
    rest). ``friction`` is ``"cone"`` (Coulomb's cone: DART's friction pyramid with the compensated coefficients of the
    "Friction cone" block above, updated by :meth:`step`) or ``"pyramid"`` (DART's box as is: up to √2·μ along the
    diagonals)."""

    def __init__(
        self,
        obj,
        hand: HandSpec,
        T_obj_hand: np.ndarray,
        q0: dict[str, float],
        *,
        dt: float,
        detector: str = "ode",
        matrix_free: bool = False,
        mu_hand: float | None = None,
        mu_table: float | None = None,
        support_tol_m: float | None = 0.001,
        piece_tol_m: float | None = None,
        friction: str = "cone",
    ):
        if not (1e-5 <= dt <= 0.05):
            raise InvalidSettings(f"dt={dt} s is outside [1e-5, 0.05]")
        if friction not in FRICTION_MODELS:
            raise InvalidSettings(f"unknown friction model {friction!r}; one of {FRICTION_MODELS}")
        mu_hand = obj.mu_hand if mu_hand is None else mu_hand
        mu_table = obj.mu_table if mu_table is None else mu_table
        self.hand = hand
        self.dt = dt
        w = dart.simulation.World()
        w.setCollisionDetector(_detector(detector))  # before adding skeletons (field notes)
        w.setTimeStep(dt)
        w.setGravity(np.array([0.0, 0.0, -GRAVITY_M_S2]))
        deact = w.getDeactivationOptions()
        deact.mEnabled = False  # a sleeping body reports zero contact force (field notes)
        w.setDeactivationOptions(deact)
        solver = w.getConstraintSolver()
        if matrix_free:
            opts = solver.getMatrixFreeContactSolverOptions()
            opts.mEnabled = True
            opts.mMinRows = 0  # the default (193 rows) leaves small contact sets to the dense solver
            solver.setMatrixFreeContactSolverOptions(opts)
        # Pairs combine friction by min(μ): object shapes get max(μ_hand, μ_table) so that hand–object pairs see
        # μ_hand and object–table pairs μ_table.
        self._table = _build_table(mu_table)
        self._object, self._obj_joint, self._obj_body, support = _build_object(
            obj, max(mu_hand, mu_table), mobile=True, support_tol_m=support_tol_m, piece_tol_m=piece_tol_m
        )
        T_world_obj = np.asarray(obj.T_world_obj, float)
        self._hand = _build_hand(hand, mu_hand, T_world_obj @ np.asarray(T_obj_hand, float), q0)
        for skel in (self._table, self._object, self._hand.skel):
            w.addSkeleton(skel)
        self.world = w
        flt = solver.getCollisionOption().collisionFilter  # shared with the solver
        _ignore_hand_pairs(flt, hand, self._hand)
        if support is not None:
            # Table ↔ reduced hull only; hand ↔ collision pieces only.
            table_body = self._table.getBodyNode(0)
            flt.addBodyNodePairToBlackList(self._obj_body, table_body)
            for hb in self._hand.bodies.values():
                flt.addBodyNodePairToBlackList(support, hb)
        # ShapeNode wrappers kept alive here, so the wrappers DART hands back for contacts are these very objects.
        self._shape_nodes = []
        self._owner: dict[int, str] = {}
        for skel in (self._table, self._object, self._hand.skel):
            for i in range(skel.getNumBodyNodes()):
                for sn in skel.getBodyNode(i).getShapeNodes():
                    self._shape_nodes.append(sn)
                    self._owner[id(sn)] = sn.getName().split("#", 1)[0]
        A = dart.dynamics.ActuatorType
        self._hand.root_joint.setActuatorType(A.VELOCITY)
        self.finger_joints = hand.finger_joint_names()
        self._finger = [self._hand.joints[n] for n in self.finger_joints]
        for name, joint in self._hand.joints.items():
            joint.setActuatorType(A.SERVO if name in self.finger_joints else A.VELOCITY)
            joint.setCommand(0, 0.0)
        self._twist = np.zeros(6)
        self._hand.root_joint.setCommands(self._twist)
        # Which finger joints lie between each link and the palm (for the Jacobian transpose).
        self._chain: dict[str, list[int]] = {}
        parent_joint = {j.child: j for j in hand.joints}
        for link in hand.links:
            idx, name = [], link.name
            while name in parent_joint:
                j = parent_joint[name]
                if j.name in self.finger_joints:
                    idx.append(self.finger_joints.index(j.name))
                name = j.parent
            self._chain[link.name] = idx
        self._prismatic = [hand.joint(n).kind == "prismatic" for n in self.finger_joints]
        self._axes_local = np.array([hand.joint(n).axis for n in self.finger_joints], float)
        self._init_friction_cone(friction, mu_hand, mu_table)

    # --- state ---------------------------------------------------------------------------------------------------
    @property
    def time(self) -> float:
        return float(self.world.getTime())

    def set_time(self, t: float) -> None:
        """Set the simulation clock (s), e.g. to where a kinematically swept phase ended."""
        self.world.setTime(float(t))

    def object_pose(self) -> np.ndarray:
        """``T_world_obj`` (the object body frame is the mesh frame)."""
        return self._obj_body.getWorldTransform().matrix()

    def object_com(self) -> np.ndarray:
        return np.asarray(self._obj_body.getCOM(), float)

    def object_velocity(self) -> np.ndarray:
        """The object's generalized velocity [ω; v] (rad/s, m/s)."""
        return np.asarray(self._obj_joint.getVelocities(), float)

    def hand_pose(self) -> np.ndarray:
        """``T_world_hand``."""
        return self._hand.bodies[self.hand.links[0].name].getWorldTransform().matrix()

    def finger_positions(self) -> np.ndarray:
        return np.array([j.getPosition(0) for j in self._finger])

    def finger_velocities(self) -> np.ndarray:
        return np.array([j.getVelocity(0) for j in self._finger])

    def joint_positions(self) -> dict[str, float]:
        return {n: float(j.getPosition(0)) for n, j in self._hand.joints.items()}

    def finger_joint_frames(self) -> tuple[np.ndarray, np.ndarray]:
        """World origins (n, 3) and unit axes (n, 3) of the finger joints."""
        origins = np.empty((len(self._finger), 3))
        axes = np.empty((len(self._finger), 3))
        for i, j in enumerate(self._finger):
            T = j.getChildBodyNode().getWorldTransform().matrix()  # link frame = joint frame
            origins[i] = T[:3, 3]
            axes[i] = T[:3, :3] @ self._axes_local[i]
        return origins, axes

    def joint_loads(self, links: list[str], points: np.ndarray, forces: np.ndarray) -> np.ndarray:
        """Generalized forces (N·m or N, along each finger joint's +axis) of contact ``forces`` (world, on the links)
        applied at ``points`` — the Jacobian transpose, one column per finger joint."""
        n = len(self.finger_joints)
        if len(links) == 0:
            return np.zeros(n)
        loads = [0.0] * n
        origins, axes = self.finger_joint_frames()
        o, a = origins.tolist(), axes.tolist()
        prismatic = self._prismatic
        # Plain floats: a handful of contacts × joints per control step, where numpy's per-call cost dominated.
        for link, (px, py, pz), (fx, fy, fz) in zip(links, points.tolist(), forces.tolist()):
            for i in self._chain[link]:
                ax, ay, az = a[i]
                if prismatic[i]:
                    loads[i] += fx * ax + fy * ay + fz * az
                else:
                    rx, ry, rz = px - o[i][0], py - o[i][1], pz - o[i][2]
                    loads[i] += (ry * fz - rz * fy) * ax + (rz * fx - rx * fz) * ay + (rx * fy - ry * fx) * az
        return np.array(loads)

    def link_chain(self, link: str) -> list[int]:
        """Indices (into :attr:`finger_joints`) of the finger joints that move ``link``."""
        return self._chain.get(link, [])

    # --- commands ------------------------------------------------------------------------------------------------
    def set_finger_servo(self, velocities: np.ndarray, force_limits: np.ndarray) -> None:
        """Servo command per finger joint: target velocity (rad/s or m/s) and symmetric force limit (N·m or N).

        A joint that rounding has left a hair (< ``_LIMIT_SNAP``) beyond the position limit it is commanded away
        from is put back on the limit first: DART's joint constraint replaces the servo row by the limit row while
        the position is past the limit, so a joint at −2e-15 rad below a lower limit of 0 never follows a positive
        command (measured: a Barrett distal starting at 0 stayed there while its proximal closed 140°)."""
        for j, v, f in zip(self._finger, velocities, force_limits):
            if v != 0.0:
                q = j.getPosition(0)
                lo, hi = j.getPositionLowerLimit(0), j.getPositionUpperLimit(0)
                if v > 0.0 and lo - _LIMIT_SNAP < q < lo:
                    j.setPosition(0, lo)
                elif v < 0.0 and hi < q < hi + _LIMIT_SNAP:
                    j.setPosition(0, hi)
            j.setForceUpperLimit(0, float(f))
            j.setForceLowerLimit(0, -float(f))
            j.setCommand(0, float(v))

    def set_finger_limits(self, lower: np.ndarray, upper: np.ndarray) -> None:
        """Position limits per finger joint (rad or m), enforced as hard constraints (ratchet, targets, locks)."""
        for j, lo, hi in zip(self._finger, lower, upper):
            j.setPositionLowerLimit(0, float(lo))
            j.setPositionUpperLimit(0, float(hi))

    def set_hand_velocity(self, linear_world: np.ndarray) -> None:
        """Command the wrist's linear velocity (m/s, world frame) with zero angular velocity."""
        self._twist[3:] = linear_world
        self._hand.root_joint.setCommands(self._twist)

    def apply_object_force(self, force_world: np.ndarray, point_world: np.ndarray | None = None) -> None:
        """A constant external force (N, world frame) on the object, applied at the body point now at ``point_world``
        (m, world; default the centre of mass) and kept over the following steps until set again (zero removes it).
        The trial never pushes the object this way; the friction tests do (tests/physics/test_friction_cone.py)."""
        T = self.object_pose()
        p_local = (
            np.asarray(self._obj_body.getLocalCOM(), float)
            if point_world is None
            else invert(T) @ np.append(np.asarray(point_world, float), 1.0)
        )[:3]
        self._obj_body.setExtForce(np.asarray(force_world, float), p_local, False, True)

    def step(self, n: int = 1) -> None:
        """Advance ``n`` steps keeping the actuator commands (``step(False)``: field notes); with the ``"cone"``
        friction model the compensated coefficients are updated every :data:`FRICTION_UPDATE_EVERY` steps."""
        for _ in range(n):
            self.world.step(False)
            if self._cone:
                self._steps_since_friction += 1
                if self._steps_since_friction >= FRICTION_UPDATE_EVERY:
                    self._update_friction_cone()

    # --- friction cone (see the "Friction cone" block above DynamicScene) ------------------------------------------
    def _init_friction_cone(self, friction: str, mu_hand: float, mu_table: float) -> None:
        """The ShapeNodes whose coefficient the cone model rescales, with their nominal μ: the table's (it sets
        every object–table pair: object shapes carry max(μ_hand, μ_table) and pairs take the min) and every hand
        link's (hand–object pairs)."""
        self.friction = friction
        self._cone = friction == "cone"
        self._steps_since_friction = 0
        self._fr_index: dict[int, int] = {}
        nodes: list[Any] = []
        mus: list[float] = []
        for skel, mu in ((self._table, mu_table), (self._hand.skel, mu_hand)):
            for i in range(skel.getNumBodyNodes()):
                for sn in skel.getBodyNode(i).getShapeNodes():
                    self._fr_index[id(sn)] = len(nodes)
                    nodes.append(sn)
                    mus.append(float(mu))
        self._fr_nodes = nodes
        self._fr_mu = np.array(mus)
        self._fr_scale = np.ones(len(nodes))

    def _update_friction_cone(self) -> None:
        """Rescale each owned ShapeNode's μ from the last step's contact forces (``pyramid_capacity_ratio``); a node
        without tangentially loaded contacts keeps its last coefficient."""
        self._steps_since_friction = 0
        contacts = self.world.getLastCollisionResult().getContacts()
        if not contacts:
            return
        get = self._fr_index.get
        wsum: dict[int, float] = {}
        wratio: dict[int, float] = {}
        for c in contacts:
            # Only object–table and object–link contacts: exactly one side is a ShapeNode we own.
            g1 = get(id(c.collisionObject1.getShapeFrame()))
            g2 = get(id(c.collisionObject2.getShapeFrame()))
            k = g2 if g1 is None else g1 if g2 is None else None
            if k is None:
                continue
            ratio, mag = pyramid_capacity_ratio(c.normal.tolist(), c.force.tolist())
            if mag > FRICTION_MIN_TANGENTIAL_N:
                wsum[k] = wsum.get(k, 0.0) + mag
                wratio[k] = wratio.get(k, 0.0) + mag * ratio
        for k, w in wsum.items():
            s = wratio[k] / w
            if s != self._fr_scale[k]:
                self._fr_scale[k] = s
                self._fr_nodes[k].getDynamicsAspect().setFrictionCoeff(float(self._fr_mu[k] * s))

    def friction_coefficients(self) -> dict[str, float]:
        """The coefficient each owned ShapeNode (``"table#0"``, ``"<link>#<i>"``) has now (see ``friction``)."""
        return {sn.getName(): float(mu * s) for sn, mu, s in zip(self._fr_nodes, self._fr_mu, self._fr_scale)}

    # --- contacts ------------------------------------------------------------------------------------------------
    def hand_contacts(self) -> tuple[list[str], list[str], np.ndarray, np.ndarray, np.ndarray, np.ndarray, bool]:
        """Contacts of the last step that involve a hand link, as arrays in the world frame:
        (links, others, points (k,3), normals (k,3), forces on the links (k,3), depths (k,), object_on_table).

        ``others`` are ``"object"`` or ``"table"``; normals point out of the other body toward the link;
        ``object_on_table`` says whether the object touched the table. DART applies ``contact.force`` to
        collisionObject1's body and its normal points from collisionObject2 toward collisionObject1 (both checked by
        tests/physics/test_engine_facts.py).
        """
        owner = self._owner
        links, others, pts, nrm, frc, dep = [], [], [], [], [], []
        on_table = False
        for c in self.world.getLastCollisionResult().getContacts():
            a = owner.get(id(c.collisionObject1.getShapeFrame()))
            b = owner.get(id(c.collisionObject2.getShapeFrame()))
            if a is None or b is None:
                a = _shape_owner(c.collisionObject1)
                b = _shape_owner(c.collisionObject2)
            if a in _ENV:
                if b in _ENV:
                    on_table = True
                    continue
                links.append(b)
                others.append(a)
                nrm.append(-c.normal)
                frc.append(-c.force)
            else:
                links.append(a)
                others.append(b)
                nrm.append(c.normal)
                frc.append(c.force)
            pts.append(c.point)
            dep.append(c.penetrationDepth)
        if not links:
            z = np.zeros((0, 3))
            return [], [], z, z, z, np.zeros(0), on_table
        return links, others, np.array(pts), np.array(nrm), np.array(frc), np.array(dep), on_table

    def contacts(self) -> list[ContactReading]:
        """The contacts of the last step. ``force`` acts on ``a`` (DART applies it to collisionObject1's body)."""
        out = []
        for c in self.world.getLastCollisionResult().getContacts():
            out.append(
                ContactReading(
                    _shape_owner(c.collisionObject1),
                    _shape_owner(c.collisionObject2),
                    np.asarray(c.point, float),
                    np.asarray(c.normal, float),
                    float(c.penetrationDepth),
                    np.asarray(c.force, float),
                )
            )
        return out

"""The dartpy seam: the only module of graspset that imports ``dartpy``.

It builds DART worlds from an :class:`~sim.objects.ObjectModel` and an engine-neutral
:class:`~sim.hands.spec.HandSpec`, and exposes two scenes:

* :class:`KinematicScene` — object fixed at its resting pose, the table, the hand posed kinematically; collision
  queries only (static grasping, candidate filtering, pictures).
* :class:`DynamicScene` — the dynamic trial's world: the object a free rigid body under gravity on a fixed table,
  the hand's wrist a velocity-controlled free joint, finger joints SERVO actuators (velocity command, force limit),
  preshape joints velocity-locked. The closing law itself lives in :mod:`sim.trial`.

Frames: world has the table top at z = 0 and +Z up; the hand skeleton's root body has the hand frame; the object
body's frame is the object mesh frame. Facts relied on are in ``/work/shared/notes/dartpy-field-notes.md`` and are
checked by ``tests/physics/test_engine_facts.py``.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
import threading
from dataclasses import dataclass
from pathlib import Path

import dartpy as dart
import numpy as np
import trimesh

from .contact import Contact
from .errors import InvalidSettings
from .geometry import invert
from .hands.spec import HandSpec

TABLE_EXTENTS_M = (2.0, 2.0, 0.1)  # the fixed table box; its top face is the plane z = 0
GRAVITY_M_S2 = 9.81                # standard gravity
DETECTORS = ("ode", "fcl", "bullet", "dart")

_shape_lock = threading.Lock()
_mesh_shape_cache: dict[str, list] = {}


def _shape_dir() -> Path:
    d = Path(os.environ.get("TMPDIR", tempfile.gettempdir())) / f"graspset-dart-shapes-{os.getuid()}"
    d.mkdir(parents=True, exist_ok=True)
    return d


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
        d = _shape_dir() / key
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


def _build_object(obj, mu: float, mobile: bool):
    skel = dart.dynamics.Skeleton("object")
    joint, bn = skel.createFreeJointAndBodyNodePair()
    bn.setName("object")
    bn.setInertia(dart.dynamics.Inertia(float(obj.mass_kg), np.asarray(obj.com, float), np.asarray(obj.inertia, float)))
    for i, shape in enumerate(mesh_shapes(tuple(obj.collision_pieces))):
        _add_shape(bn, shape, f"object#{i}", mu)
    joint.setPositions(dart.dynamics.FreeJoint.convertToPositions(_iso(obj.T_world_obj)))
    skel.setMobile(mobile)
    return skel, joint, bn


@dataclass
class _HandModel:
    skel: object
    root_joint: object
    bodies: dict[str, object]
    joints: dict[str, object]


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
        bn.setMass(max(link.mass_kg, 1e-3))
        bn.setGravityMode(False)  # the hand is kinematic in the seed's model (III-A): no hand dynamics
        for i, g in enumerate(link.geoms):
            _add_shape(bn, dart.dynamics.BoxShape(np.asarray(g.extents, float)), f"{name}#{i}", mu, T=g.T_link_geom)
    root_joint.setPositions(dart.dynamics.FreeJoint.convertToPositions(_iso(T_world_hand)))
    for name, value in q.items():
        if name in joints:
            joints[name].setPosition(0, float(value))
    return _HandModel(skel, root_joint, bodies, joints)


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
        self._object, _, _ = _build_object(obj, obj.mu_hand, mobile=False)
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
            dart.dynamics.FreeJoint.convertToPositions(_iso(self.T_world_obj @ self._T_obj_hand)))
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

    def in_collision(self) -> bool:
        """True if the hand at its current configuration touches or penetrates the object or the table."""
        return bool(self._hand_group.collide(self._env_group, self._option, None))

    def link_meshes(self) -> list[tuple[str, trimesh.Trimesh]]:
        """Each hand link's geometry posed in the object mesh frame at the current configuration."""
        out = []
        for link in self.hand.links:
            bn = self._hand.bodies[link.name]
            T = self._T_obj_world @ bn.getWorldTransform().matrix()
            parts = [g.mesh() for g in link.geoms]
            if not parts:
                continue
            m = trimesh.util.concatenate(parts) if len(parts) > 1 else parts[0]
            m.apply_transform(T)
            out.append((link.name, m))
        return out

    def link_poses(self) -> dict[str, np.ndarray]:
        """``T_obj_link`` of every hand link at the current configuration."""
        return {name: self._T_obj_world @ bn.getWorldTransform().matrix() for name, bn in self._hand.bodies.items()}

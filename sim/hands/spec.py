"""Engine-neutral hand descriptions: links with box or convex-mesh geometry, joints, motors and preshape DOFs.

Every pose is a 4×4 transform in metres. A link's frame coincides with the frame of the joint that moves it
(``T_parent_joint`` places that frame in the parent link's frame at joint value 0); the joint's axis is given in
its own frame. The root link ``palm`` has the *hand frame* (+Z = approach direction, out of the palm toward the
object). :mod:`sim.engine` turns a :class:`HandSpec` into a DART skeleton; nothing here imports dartpy.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import cast

import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

from ..errors import InvalidGrasp
from ..measures import SEED_HOLD_RULE, HoldRule


@dataclass(frozen=True)
class BoxGeom:
    """A box of ``extents`` (m, along its own x, y, z) whose centre and axes are ``T_link_geom`` in the link frame."""

    extents: tuple[float, float, float]
    T_link_geom: np.ndarray

    def mesh(self) -> trimesh.Trimesh:
        """The box as a trimesh in the link frame."""
        return trimesh.creation.box(extents=self.extents, transform=self.T_link_geom)


@dataclass(frozen=True, eq=False)
class MeshGeom:
    """A convex mesh (``vertices`` in m, triangle ``faces``) posed by ``T_link_geom`` in the link frame; the engine
    collides it as a mesh. Built-in hands use the convex hulls of their published link meshes."""

    vertices: np.ndarray
    faces: np.ndarray
    T_link_geom: np.ndarray = field(default_factory=lambda: np.eye(4))

    def mesh(self) -> trimesh.Trimesh:
        """The mesh as a trimesh in the link frame."""
        m = trimesh.Trimesh(np.asarray(self.vertices, float), np.asarray(self.faces, np.int64), process=False)
        return m.apply_transform(self.T_link_geom)


@dataclass(frozen=True)
class CylinderGeom:
    """A cylinder of ``radius`` and ``length`` (m) along its own z, centred at ``T_link_geom`` (URDF ``<cylinder>``)."""

    radius: float
    length: float
    T_link_geom: np.ndarray

    def mesh(self) -> trimesh.Trimesh:
        """The cylinder as a 32-sided trimesh in the link frame (drawings and inertia; the engine collides the
        primitive)."""
        return trimesh.creation.cylinder(
            radius=self.radius, height=self.length, sections=32, transform=self.T_link_geom
        )


@dataclass(frozen=True)
class SphereGeom:
    """A sphere of ``radius`` (m) centred at ``T_link_geom`` (URDF ``<sphere>``)."""

    radius: float
    T_link_geom: np.ndarray

    def mesh(self) -> trimesh.Trimesh:
        """The sphere as an icosphere in the link frame (drawings and inertia; the engine collides the primitive)."""
        return trimesh.creation.icosphere(subdivisions=2, radius=self.radius).apply_transform(self.T_link_geom)


Geom = BoxGeom | MeshGeom | CylinderGeom | SphereGeom


@dataclass(frozen=True)
class JointSpec:
    """A one-DOF joint moving ``child`` relative to ``parent``.

    ``kind`` is ``"revolute"`` (value in rad) or ``"prismatic"`` (value in m); ``axis`` is a unit vector in the joint
    frame; ``lower``/``upper`` are the position limits; ``role`` is ``"preshape"`` (set before closing and held) or
    ``"finger"`` (driven by a closing motor).
    """

    name: str
    kind: str
    parent: str
    child: str
    T_parent_joint: np.ndarray
    axis: tuple[float, float, float]
    lower: float
    upper: float
    role: str


@dataclass(frozen=True)
class LinkSpec:
    """A rigid hand link: a name, a mass (kg; the hand is kinematic so it only matters for the engine's
    bookkeeping) and its collision/visual geometry in the link frame."""

    name: str
    mass_kg: float
    geoms: tuple[Geom, ...]
    visuals: tuple[MeshGeom, ...] = ()  # the published visual meshes (the 3-D view); empty: draw ``geoms``


@dataclass(frozen=True)
class MotorSpec:
    """One closing motor (seed III-A: v = v0 (1 − τ/τm)).

    The motor's coordinate θ ≥ 0 increases while closing. ``couplings`` gives, per driven joint, the ratio
    dq_joint/dθ (e.g. Barrett distal = proximal/3, a parallel-jaw finger −1 because its value is the opening).
    The motor torque is τ = Σ ratio·τ_joint (virtual work), with τ_joint the load torque (N·m) or force (N) of the
    contact forces on the joint's subtree through the Jacobian transpose. ``v0`` (rad/s or m/s of θ) and ``tau_m``
    (N·m or N) are the hand's nominal values; ``breakaway_joint`` names the joint that a TorqueSwitch-style clutch
    stops once its own load has stayed at the break-away torque for the trial's ``breakaway_hold_s``; the other
    joints then keep closing alone with their ratios multiplied by ``breakaway_speedup``. ``torque_split`` says how
    τm reaches the driven joints in the dynamic trial (each joint's servo limit is τm·share/|ratio|, Σ shares = 1):
    ``"load"``, by the load each carries (one motor through a rigid gear train: its torque goes where the resistance
    is); ``"even"``, the same share each (a linkage whose joints the URDF lists as mimics, where per-joint loads of
    the open tree do not say where the mechanism's torque goes).
    """

    name: str
    finger: str
    couplings: tuple[tuple[str, float], ...]
    v0: float
    tau_m: float
    breakaway_joint: str | None = None
    breakaway_torque: float | None = None
    breakaway_speedup: float = 1.0
    torque_split: str = "even"


@dataclass(frozen=True)
class PreshapeDof:
    """A preshape value a grasp may set (``unit`` is ``"rad"`` or ``"m"``)."""

    lower: float
    upper: float
    default: float
    unit: str


@dataclass(frozen=True)
class HandSpec:
    """An engine-neutral robot hand. See the module docstring for the frame conventions."""

    name: str
    links: tuple[LinkSpec, ...]
    joints: tuple[JointSpec, ...]
    motors: tuple[MotorSpec, ...]
    preshape_dofs: dict[str, PreshapeDof]
    finger_names: tuple[str, ...]
    approach_depth_m: float
    preshape_to_joints: Callable[[dict[str, float]], dict[str, float]] = field(repr=False)
    description: str = ""
    # Link pairs never collided with each other: they overlap at their joints by design (e.g. a proximal link and
    # the palm slot it turns in). Every other pair of hand links collides, so a finger stops at the palm or at
    # another finger. Parent–child pairs are always ignored.
    self_collision_ignore: tuple[tuple[str, str], ...] = ()
    palm_z_m: float = 0.0  # height (m, along hand +Z) of the palm face an object can rest against
    tcp_z_m: float = 0.0  # height (m, along hand +Z) of the grasp centre between the fingertips (parallel jaws)
    default_preshapes: tuple[dict[str, float], ...] = ()  # the sampler's preshapes (empty: the default joints)
    hold_rule: HoldRule = SEED_HOLD_RULE  # which contact links make a secure hold (Measure B, sim.measures)
    source: str = ""  # where the hand came from: "built-in", or the content hash of its URDF + hand file + meshes

    @property
    def link_names(self) -> tuple[str, ...]:
        return tuple(link.name for link in self.links)

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(j.name for j in self.joints)

    def joint(self, name: str) -> JointSpec:
        for j in self.joints:
            if j.name == name:
                return j
        raise KeyError(name)

    def link(self, name: str) -> LinkSpec:
        for link in self.links:
            if link.name == name:
                return link
        raise KeyError(name)

    @property
    def is_parallel_jaw(self) -> bool:
        """One motor driving prismatic fingers only: a parallel gripper (the antipodal sampler's hands)."""
        return len(self.motors) == 1 and all(self.joint(j).kind == "prismatic" for j, _ in self.motors[0].couplings)

    def finger_of(self, link: str) -> str:
        """The finger a link belongs to: the innermost finger joint on its path to the root (e.g.
        ``f1_proximal_joint``), or ``"palm"`` for links no finger joint moves (palm, Barrett knuckles)."""
        parent = {j.child: j for j in self.joints}
        finger = "palm"
        while link in parent:
            j = parent[link]
            if j.role == "finger":
                finger = j.name
            link = j.parent
        return finger

    def finger_joint_names(self) -> list[str]:
        """The joints the closing motors drive (proximal/distal or prismatic), in spec order."""
        return [j.name for j in self.joints if j.role == "finger"]

    def default_joints(self) -> dict[str, float]:
        """The preshape DOFs at their defaults."""
        return {k: d.default for k, d in self.preshape_dofs.items()}

    def resolve_joints(self, joints: dict[str, float] | None) -> dict[str, float]:
        """Preshape values with defaults filled in; raises :class:`InvalidGrasp` on unknown names or values out of
        range."""
        out = self.default_joints()
        for k, v in (joints or {}).items():
            if k not in self.preshape_dofs:
                raise InvalidGrasp(
                    f"hand {self.name!r} has no preshape DOF {k!r} (known: {sorted(self.preshape_dofs)})"
                )
            d = self.preshape_dofs[k]
            v = float(v)
            if not np.isfinite(v) or v < d.lower - 1e-9 or v > d.upper + 1e-9:
                raise InvalidGrasp(f"{k}={v} is outside [{d.lower}, {d.upper}] {d.unit} for hand {self.name!r}")
            out[k] = min(max(v, d.lower), d.upper)
        return out

    def initial_joint_positions(self, joints: dict[str, float] | None) -> dict[str, float]:
        """The full joint vector (every joint by name) for a preshape: preshape joints set, finger joints open."""
        return self.preshape_to_joints(self.resolve_joints(joints))

    def closed_joint_positions(self, joints: dict[str, float] | None = None) -> dict[str, float]:
        """The joint vector with every motor run from the preshape to where its first driven joint reaches its
        closing limit (no contacts): the fully closed hand, for drawings and checks."""
        q = self.initial_joint_positions(joints)
        for m in self.motors:
            theta = min(((self.joint(j).upper if r > 0 else self.joint(j).lower) - q[j]) / r for j, r in m.couplings)
            for j, r in m.couplings:
                q[j] += r * max(theta, 0.0)
        return q

    def forward_kinematics(self, q: dict[str, float]) -> dict[str, np.ndarray]:
        """``T_hand_link`` for every link at joint values ``q`` (missing joints at 0)."""
        T = {self.links[0].name: np.eye(4)}
        for j in self.joints:  # joints are listed parent-before-child
            value = float(q.get(j.name, 0.0))
            axis = np.asarray(j.axis, float)
            M = np.eye(4)
            if j.kind == "revolute":
                M[:3, :3] = Rotation.from_rotvec(axis * value).as_matrix()
            else:
                M[:3, 3] = axis * value
            T[j.child] = T[j.parent] @ j.T_parent_joint @ M
        return T

    def link_meshes(
        self, q: dict[str, float], T_frame_hand: np.ndarray | None = None, visual: bool = False
    ) -> list[tuple[str, trimesh.Trimesh]]:
        """Each link's geometry posed in the frame of ``T_frame_hand`` (the hand frame if None); with ``visual`` its
        visual meshes where it has any."""
        T0 = np.eye(4) if T_frame_hand is None else np.asarray(T_frame_hand, float)
        poses = self.forward_kinematics(q)
        out = []
        for link in self.links:
            parts = [g.mesh() for g in (link.visuals if visual and link.visuals else link.geoms)]
            if not parts:
                continue
            m = cast(trimesh.Trimesh, trimesh.util.concatenate(parts)) if len(parts) > 1 else parts[0]
            m.apply_transform(T0 @ poses[link.name])
            out.append((link.name, m))
        return out


def translation(x: float, y: float, z: float) -> np.ndarray:
    """A pure translation (m)."""
    T = np.eye(4)
    T[:3, 3] = (x, y, z)
    return T


def urdf_origin(xyz: tuple[float, float, float], rpy: tuple[float, float, float]) -> np.ndarray:
    """A URDF ``<origin xyz rpy>`` as a 4×4 transform: R = Rz(yaw) Ry(pitch) Rx(roll) (fixed axes), then xyz (m)."""
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("xyz", rpy).as_matrix()
    T[:3, 3] = xyz
    return T


def rot_z(angle: float) -> np.ndarray:
    """A pure rotation about +Z (rad)."""
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("z", angle).as_matrix()
    return T


def rot_x(angle: float) -> np.ndarray:
    """A pure rotation about +X (rad)."""
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("x", angle).as_matrix()
    return T

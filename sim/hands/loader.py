"""A hand from a URDF plus a hand file (:mod:`.handfile`), as an engine-neutral :class:`HandSpec`.

What happens to the URDF:

* Links joined by ``fixed`` joints are merged into the body they hang from (their geometry and mass move with it);
  each movable joint's child becomes one hand link, named like that URDF link. The root body's frame becomes the
  hand frame of the hand file (``[frame]``), so every pose below the root is re-expressed in it.
* Collision geometry: ``<box>``, ``<cylinder>`` and ``<sphere>`` stay primitives; ``<mesh>`` files are loaded
  (STL, OBJ, PLY, COLLADA) and made convex as the hand file says (``[collision]``: reduced hull by default). Hulls
  are cached on disk by the mesh's content (:func:`sim.hulls.reduce_hull`) and the engine caches the shapes by
  content too. ``<visual>`` meshes are kept for drawings.
* Joints driven by a motor (and the joints that ``<mimic>`` them) are the finger joints; joints set by a preshape
  DOF (and their mimics) are held during the closing. Every movable joint must be one or the other.

Errors are :class:`~sim.errors.InvalidHand` naming the file, the element and the defect.
"""

from __future__ import annotations

import hashlib
import itertools
import threading
from collections.abc import Iterable
from dataclasses import dataclass, replace
from pathlib import Path, PurePosixPath

import numpy as np
import trimesh

from ..errors import InvalidHand
from ..hulls import reduce_hull
from ..measures import HoldRule
from .handfile import HandFile, LinkCollisionSpec, parse_hand_file
from .spec import (
    BoxGeom,
    CylinderGeom,
    Geom,
    HandSpec,
    JointSpec,
    LinkSpec,
    MeshGeom,
    MotorSpec,
    PreshapeDof,
    SphereGeom,
    urdf_origin,
)
from .urdf import UrdfGeometry, UrdfJoint, UrdfModel, parse_urdf, resolve_mesh_path

MESH_SUFFIXES = (".stl", ".obj", ".ply", ".dae", ".off", ".glb", ".gltf")
#: Surface points sampled (evenly, seed 0) besides the vertices of a mesh cut by ``split`` planes, so cells keep
#: points along the cuts.
SPLIT_SURFACE_SAMPLES = 20000
DEFAULT_LINK_MASS_KG = 0.01  # a link without <inertial> or masses_kg entry (the hand is kinematic: bookkeeping only)
MAX_MESH_FACES = 200_000  # per mesh file: a hand's link meshes are a few thousand faces


@dataclass(frozen=True)
class _Body:
    """A hand link: a movable joint's child (or the root) with the fixed-joint links merged into it."""

    name: str
    members: tuple[tuple[str, np.ndarray], ...]  # (URDF link, T_body_link)


def _lump(model: UrdfModel) -> tuple[dict[str, _Body], dict[str, tuple[str, np.ndarray]]]:
    """Bodies by name and, per URDF link, (body, T_body_link)."""
    where: dict[str, tuple[str, np.ndarray]] = {model.root: (model.root, np.eye(4))}
    for j in model.joints:  # parent before child
        if j.kind == "fixed":
            body, T = where[j.parent]
            where[j.child] = (body, T @ j.T_parent_joint)
        else:
            where[j.child] = (j.child, np.eye(4))
    bodies: dict[str, list[tuple[str, np.ndarray]]] = {}
    for link in [model.root] + [j.child for j in model.joints]:
        body, T = where[link]
        bodies.setdefault(body, []).append((link, T))
    return {b: _Body(b, tuple(m)) for b, m in bodies.items()}, where


_mesh_lock = threading.Lock()
_mesh_cache: dict[tuple, tuple[trimesh.Trimesh, ...]] = {}


def _load_mesh(path: Path, file: str, element: str) -> trimesh.Trimesh:
    if path.suffix.lower() not in MESH_SUFFIXES:
        raise InvalidHand(f"{file}: {element}: mesh {path.name!r} is not one of {', '.join(MESH_SUFFIXES)}")
    try:
        if path.suffix.lower() == ".stl":
            m: object = trimesh.load_mesh(path, file_type="stl")
        else:
            m = trimesh.load(path, force="mesh")
    except Exception as e:  # trimesh raises many kinds for a bad file
        raise InvalidHand(f"{file}: {element}: mesh {path.name!r} is unreadable ({type(e).__name__}: {e})") from None
    if not isinstance(m, trimesh.Trimesh) or len(m.faces) == 0:
        raise InvalidHand(f"{file}: {element}: mesh {path.name!r} has no triangles")
    if len(m.faces) > MAX_MESH_FACES:
        raise InvalidHand(f"{file}: {element}: mesh {path.name!r} has {len(m.faces)} faces (at most {MAX_MESH_FACES})")
    if not np.all(np.isfinite(m.vertices)):
        raise InvalidHand(f"{file}: {element}: mesh {path.name!r} has non-finite vertices")
    return m


def _scaled(m: trimesh.Trimesh, scale: tuple[float, float, float]) -> trimesh.Trimesh:
    if scale == (1.0, 1.0, 1.0):
        return m
    S = np.diag([*scale, 1.0])
    return m.copy().apply_transform(S)


def _convex_pieces(
    path: Path, g: UrdfGeometry, how: LinkCollisionSpec, tol: float, file: str, element: str
) -> tuple[trimesh.Trimesh, ...]:
    """The convex pieces (link-geometry frame, m) of one collision mesh, cached per process by file content."""
    data = path.read_bytes()
    key = (hashlib.sha256(data).hexdigest(), g.scale, how.mode, tol, how.split_z_m)
    with _mesh_lock:
        if key in _mesh_cache:
            return _mesh_cache[key]
    mesh = _scaled(_load_mesh(path, file, element), g.scale)
    if how.mode == "as_is":
        pieces: tuple[trimesh.Trimesh, ...] = (mesh,)
    elif how.mode == "split":
        pts, _ = trimesh.sample.sample_surface_even(mesh, SPLIT_SURFACE_SAMPLES, seed=0)
        pts = np.vstack([mesh.vertices, pts])
        z = pts[:, 2]
        cuts = (-np.inf, *sorted(how.split_z_m), np.inf)
        cells = []
        for k, (lo, hi) in enumerate(itertools.pairwise(cuts)):
            # Cells are closed on the inside cuts: [-inf, c0), [c0, c1], (c1, inf) for two cuts.
            if k == 0:
                c = z < hi
            elif k == len(cuts) - 2:
                c = z > lo
            else:
                c = (z >= lo) & (z <= hi)
            if c.sum() < 4:
                raise InvalidHand(f"{file}: {element}: split cell {k} of {path.name!r} has fewer than 4 points")
            cells.append(reduce_hull(pts[c], tol))
        pieces = tuple(cells)
    else:
        pieces = (reduce_hull(mesh.vertices, tol),)
    with _mesh_lock:
        _mesh_cache[key] = pieces
    return pieces


def _geoms(
    g: UrdfGeometry, T: np.ndarray, base_dir: Path, how: LinkCollisionSpec, tol: float, file: str, element: str
) -> list[Geom]:
    """Collision geometry of one URDF element posed by ``T`` (body frame ← geometry frame)."""
    if g.kind == "box":
        return [BoxGeom((g.size[0], g.size[1], g.size[2]), T)]
    if g.kind == "cylinder":
        return [CylinderGeom(g.size[0], g.size[1], T)]
    if g.kind == "sphere":
        return [SphereGeom(g.size[0], T)]
    path = resolve_mesh_path(g.filename, base_dir, file, element)
    return [
        MeshGeom(np.asarray(p.vertices), np.asarray(p.faces), T)
        for p in _convex_pieces(path, g, how, tol, file, element)
    ]


def _visuals(g: UrdfGeometry, T: np.ndarray, base_dir: Path, file: str, element: str) -> list[MeshGeom]:
    if g.kind != "mesh":
        m = {
            "box": lambda: trimesh.creation.box(extents=g.size),
            "cylinder": lambda: trimesh.creation.cylinder(radius=g.size[0], height=g.size[1], sections=32),
            "sphere": lambda: trimesh.creation.icosphere(subdivisions=2, radius=g.size[0]),
        }[g.kind]()
    else:
        m = _scaled(_load_mesh(resolve_mesh_path(g.filename, base_dir, file, element), file, element), g.scale)
    return [MeshGeom(np.asarray(m.vertices), np.asarray(m.faces), T)]


def _closure(followers: dict[str, list[tuple[str, float, float]]], start: Iterable[str]) -> list[str]:
    """Joints that mimic any of ``start``, transitively, in discovery order."""
    out, todo = [], list(start)
    while todo:
        j = todo.pop(0)
        for f, _, _ in followers.get(j, []):
            if f not in out:
                out.append(f)
                todo.append(f)
    return out


Followers = dict[str, list[tuple[str, float, float]]]  # leader joint -> [(follower, multiplier, offset)]


def _mimics(hf: HandFile, movable: dict[str, UrdfJoint], bad) -> tuple[dict[str, tuple[str, float, float]], Followers]:
    """Mimic relations: URDF ``<mimic>``, overridden or extended by the hand file's ``[mimic]``; checked for loops."""
    mimic = {j.name: (j.mimic.joint, j.mimic.multiplier, j.mimic.offset) for j in movable.values() if j.mimic}
    for name, ms in hf.mimic.items():
        if name not in movable:
            raise bad(f"mimic.{name}", "names no movable joint of the URDF")
        mimic[name] = (ms.joint, ms.multiplier, ms.offset)
    followers: Followers = {}
    for name in movable:  # URDF order
        if name in mimic:
            leader, mult, off = mimic[name]
            if leader not in movable:
                raise bad(f"mimic.{name}", f"mimics {leader!r}, which is not a movable joint")
            followers.setdefault(leader, []).append((name, mult, off))
    for name in mimic:
        seen, leader = {name}, mimic[name][0]
        while leader in mimic:
            if leader in seen:
                raise bad(f"mimic.{name}", "mimic joints form a loop")
            seen.add(leader)
            leader = mimic[leader][0]
    return mimic, followers


def _motors(hf: HandFile, movable, mimic, followers: Followers, bad) -> list[MotorSpec]:
    """The closing motors: each driven joint and, through their followers, the ratios of the mimic joints."""
    motors: list[MotorSpec] = []
    driven: set[str] = set()
    for i, mf in enumerate(hf.motors):
        couplings: list[tuple[str, float]] = []
        for jn, r in mf.joints.items():
            if jn not in movable:
                raise bad(f"motors[{i}].joints.{jn}", "names no movable joint of the URDF")
            if jn in mimic:
                raise bad(f"motors[{i}].joints.{jn}", f"mimics {mimic[jn][0]!r}; drive that joint instead")
            ratio = {jn: float(r)}
            couplings.append((jn, float(r)))
            for f in _closure(followers, [jn]):
                leader, mult, _ = mimic[f]
                ratio[f] = ratio[leader] * mult
                couplings.append((f, ratio[f]))
        for jn, _ in couplings:
            if jn in driven:
                raise bad(f"motors[{i}]", f"joint {jn!r} is driven by two motors")
            driven.add(jn)
        if mf.breakaway_joint is not None and mf.breakaway_joint not in dict(couplings):
            raise bad(f"motors[{i}].breakaway_joint", f"{mf.breakaway_joint!r} is not driven by this motor")
        motors.append(
            MotorSpec(
                mf.name,
                mf.finger,
                tuple(couplings),
                v0=mf.v0,
                tau_m=mf.tau_m,
                breakaway_joint=mf.breakaway_joint,
                breakaway_torque=mf.breakaway_torque,
                breakaway_speedup=mf.breakaway_speedup,
                torque_split=mf.torque_split,
            )
        )
    return motors


def _check_preshapes(hf: HandFile, movable, mimic, followers: Followers, finger_joints: set[str], bad) -> None:
    """Preshape DOFs set movable, non-mimic joints; every movable joint is driven or set by a preshape (or mimics)."""
    preshaped: set[str] = set()
    for dof, p in hf.preshape.items():
        for jn in p.joints:
            if jn not in movable:
                raise bad(f"preshape.{dof}.joints.{jn}", "names no movable joint of the URDF")
            if jn in mimic:
                raise bad(f"preshape.{dof}.joints.{jn}", f"mimics {mimic[jn][0]!r}; set that joint instead")
        preshaped |= {*p.joints, *_closure(followers, p.joints)}
    loose = [n for n in movable if n not in finger_joints and n not in preshaped]
    if loose:
        raise bad("motors", f"joint {loose[0]!r} is neither driven by a motor nor set by a preshape DOF")


def _links(hf: HandFile, model: UrdfModel, bodies: dict[str, _Body], T_hand_root: np.ndarray, base_dir: Path,
           urdf_file: str, bad) -> list[LinkSpec]:  # fmt: skip
    """Each hand link's collision geometry (convexified), visual meshes and mass, from its merged URDF links."""
    names = list(bodies)
    for key, table in (("collision.links", hf.collision.links), ("masses_kg", hf.masses_kg)):
        for body in table:
            if body not in bodies:
                raise bad(f"{key}.{body}", f"is no hand link (links: {names})")
    links = []
    for body in names:
        geoms: list[Geom] = []
        visuals: list[MeshGeom] = []
        masses = []
        how = hf.collision.links.get(body, LinkCollisionSpec())
        tol = how.tolerance_m if how.tolerance_m is not None else hf.collision.hull_tolerance_m
        for link_name, T_body_link in bodies[body].members:
            link = model.links[link_name]
            T_frame = (T_hand_root @ T_body_link) if body == model.root else T_body_link
            element = f'<link name="{link_name}">'
            for k, g in enumerate(link.collisions):
                geoms += _geoms(g, T_frame @ g.T_link_geom, base_dir, how, tol, urdf_file, f"{element} <collision> {k}")
            for k, g in enumerate(link.visuals):
                visuals += _visuals(g, T_frame @ g.T_link_geom, base_dir, urdf_file, f"{element} <visual> {k}")
            if link.mass_kg is not None:
                masses.append(link.mass_kg)
        mass = hf.masses_kg.get(body, sum(masses) if masses else DEFAULT_LINK_MASS_KG)
        links.append(LinkSpec(body, mass, tuple(geoms), tuple(visuals)))
    if not any(link.geoms for link in links):
        raise bad("urdf", f"no link of {urdf_file} has collision geometry")
    return links


def build_hand(hf: HandFile, model: UrdfModel, base_dir: Path, hand_file: str, urdf_file: str, source: str) -> HandSpec:
    """The :class:`HandSpec` of hand file ``hf`` over URDF ``model`` whose meshes lie under ``base_dir``."""
    bodies, where = _lump(model)
    movable = {j.name: j for j in model.joints if j.kind != "fixed"}

    def bad(element: str, defect: str) -> InvalidHand:
        return InvalidHand(f"{hand_file}: {element}: {defect.replace('the URDF', urdf_file)}")

    def body_of(key: str, link: str) -> str:
        if link not in where:
            raise bad(key, f"{link!r} is no link of {urdf_file}")
        return where[link][0]

    # The hand frame, fixed to the root link.
    if body_of("frame.link", hf.frame.link) != model.root:
        raise bad("frame.link", f"{hf.frame.link!r} moves with joint {where[hf.frame.link][0]!r}; it must be fixed "
                  "to the root link")  # fmt: skip
    T_hand_root = np.linalg.inv(where[hf.frame.link][1] @ urdf_origin(hf.frame.xyz, hf.frame.rpy))

    mimic, followers = _mimics(hf, movable, bad)
    motors = _motors(hf, movable, mimic, followers, bad)
    finger_joints = {jn for m in motors for jn, _ in m.couplings}
    _check_preshapes(hf, movable, mimic, followers, finger_joints, bad)
    joints = []
    for j in model.joints:
        if j.kind == "fixed":
            continue
        parent, T_pb_link = where[j.parent]
        T = T_pb_link @ j.T_parent_joint
        if parent == model.root:
            T = T_hand_root @ T
        role = "finger" if j.name in finger_joints else "preshape"
        joints.append(JointSpec(j.name, j.kind, parent, j.child, T, j.axis, j.lower, j.upper, role))
    links = _links(hf, model, bodies, T_hand_root, base_dir, urdf_file, bad)
    ignore = tuple(
        (body_of("collision.ignore_pairs", a), body_of("collision.ignore_pairs", b))
        for a, b in hf.collision.ignore_pairs
    )
    requires = tuple(body_of("hold_rule.full_requires", x) for x in hf.hold_rule.full_requires)

    limits = {j.name: (j.lower, j.upper) for j in joints}
    opening = {jn: (limits[jn][0] if r > 0 else limits[jn][1]) for m in motors for jn, r in m.couplings}
    dof_joints = {dof: dict(p.joints) for dof, p in hf.preshape.items()}
    leaders = [*(jn for js in dof_joints.values() for jn in js), *(jn for m in hf.motors for jn in m.joints)]
    follow_order = _closure(followers, leaders)

    def preshape_to_joints(pre: dict[str, float]) -> dict[str, float]:
        q = dict(opening)  # finger joints open unless a preshape DOF sets them
        for dof, js in dof_joints.items():
            for jn, r in js.items():
                q[jn] = r * pre[dof]
        for jn in follow_order:
            leader, mult, off = mimic[jn]
            lo, hi = limits[jn]
            q[jn] = min(max(mult * q[leader] + off, lo), hi)
        return q

    hand = HandSpec(
        name=hf.name,
        links=tuple(links),
        joints=tuple(joints),
        motors=tuple(motors),
        preshape_dofs={k: PreshapeDof(p.lower, p.upper, p.default, p.unit) for k, p in hf.preshape.items()},
        finger_names=tuple(hf.fingers),
        approach_depth_m=hf.approach_depth_m or 1.0,
        preshape_to_joints=preshape_to_joints,
        description=hf.description,
        self_collision_ignore=ignore,
        palm_z_m=hf.palm_z_m,
        default_preshapes=tuple(dict(p) for p in hf.default_preshapes),
        hold_rule=HoldRule(hf.hold_rule.full_links, hf.hold_rule.half_links, requires, hf.hold_rule.description),
        source=source,
    )
    tcp_z = 0.0
    if hf.tcp is not None and hf.tcp.z_m is not None:
        tcp_z = hf.tcp.z_m
    elif hf.tcp is not None and hf.tcp.link is not None:
        body = body_of("tcp.link", hf.tcp.link)
        T_hand_body = hand.forward_kinematics(hand.initial_joint_positions({}))[body]
        tcp_z = float((T_hand_body @ where[hf.tcp.link][1])[2, 3])
    if hand.is_parallel_jaw:
        _check_jaw_closes_along_x(hand, bad)
    depth = hf.approach_depth_m if hf.approach_depth_m is not None else _reach(hand)
    return replace(hand, tcp_z_m=tcp_z, approach_depth_m=depth)


def _check_jaw_closes_along_x(hand: HandSpec, bad) -> None:
    """A parallel jaw's fingers must slide along ±X of the hand frame: the antipodal sampler puts the contact axis
    there (ACRONYM's gripper convention, the Franka hand's frame)."""
    T = hand.forward_kinematics(hand.initial_joint_positions({}))
    for jn, _ in hand.motors[0].couplings:
        j = hand.joint(jn)
        axis = (T[j.parent] @ j.T_parent_joint)[:3, :3] @ np.asarray(j.axis, float)
        if abs(axis[0]) < 0.999:
            raise bad(
                "frame",
                f"the jaw joint {jn!r} slides along {np.round(axis, 3).tolist()} of the hand frame; parallel-jaw "
                "fingers must move along ±X (turn the frame, e.g. rpy = [0, 0, 1.5707963267948966])",
            )


def _reach(hand: HandSpec) -> float:
    """The farthest point of the hand's collision geometry along +Z (m) over a grid of preshapes (each DOF at 5
    values, at most 625 combinations) and the default preshapes: the sampler's approach depth."""
    grids = [np.linspace(d.lower, d.upper, 5) for d in hand.preshape_dofs.values()]
    combos = list(itertools.islice(itertools.product(*grids), 625))
    pres = [dict(zip(hand.preshape_dofs, c)) for c in combos] + list(hand.default_preshapes)
    best = 0.0
    for pre in pres:
        for _, m in hand.link_meshes(hand.initial_joint_positions(pre)):
            best = max(best, float(m.vertices[:, 2].max()))
    return best


def content_hash(files: dict[str, bytes]) -> str:
    """SHA-256 over the relative paths and contents of a hand's files (what an uploaded hand is stored under)."""
    h = hashlib.sha256()
    for path in sorted(files):
        h.update(path.encode() + b"\0" + hashlib.sha256(files[path]).digest())
    return h.hexdigest()


def load_hand_file(path: str | Path, source: str | None = None) -> HandSpec:
    """The hand described by the hand file at ``path`` (its URDF and meshes beside it)."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as e:
        raise InvalidHand(f"{path.name}: file: cannot be read ({e.strerror})") from None
    hf = parse_hand_file(data, path.name)
    urdf_rel = PurePosixPath(hf.urdf)
    if urdf_rel.is_absolute() or ".." in urdf_rel.parts:
        raise InvalidHand(f"{path.name}: urdf: {hf.urdf!r} must be a relative path inside the hand's folder")
    urdf_path = path.parent / Path(*urdf_rel.parts)
    try:
        urdf_data = urdf_path.read_bytes()
    except OSError:
        raise InvalidHand(f"{path.name}: urdf: {hf.urdf!r} not found beside the hand file") from None
    model = parse_urdf(urdf_data, urdf_rel.name)
    if source is None:
        source = "sha256:" + hashlib.sha256(data + b"\0" + urdf_data).hexdigest()
    return build_hand(hf, model, urdf_path.parent, path.name, urdf_rel.name, source)

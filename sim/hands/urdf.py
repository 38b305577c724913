"""A URDF reader for hands: links (inertial mass, collision and visual elements), joints (origin, axis, limits,
mimic), parsed without external entities, DTDs or network access.

Only what a hand needs is read; anything else in the file is ignored. Units are the URDF's: metres, radians,
kilograms. Every error is an :class:`~sim.errors.InvalidHand` whose message names the file, the element and the
defect, e.g. ``hand.urdf: <joint name="j1">: <axis xyz> has 2 numbers, needs 3``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath

import numpy as np
from lxml import etree

from ..errors import InvalidHand
from .spec import urdf_origin

JOINT_TYPES = ("revolute", "continuous", "prismatic", "fixed")
#: Largest URDF accepted (bytes): a hand description is a few hundred kB at most.
MAX_URDF_BYTES = 4_000_000


@dataclass(frozen=True)
class UrdfGeometry:
    """One ``<collision>`` or ``<visual>`` element: ``kind`` is box/cylinder/sphere/mesh; ``size`` the box extents,
    (radius, length) of a cylinder (along its z) or (radius,) of a sphere; ``filename`` and ``scale`` a mesh's;
    ``T_link_geom`` its ``<origin>``."""

    kind: str
    T_link_geom: np.ndarray
    size: tuple[float, ...] = ()
    filename: str = ""
    scale: tuple[float, float, float] = (1.0, 1.0, 1.0)


@dataclass(frozen=True)
class UrdfLink:
    name: str
    mass_kg: float | None
    collisions: tuple[UrdfGeometry, ...]
    visuals: tuple[UrdfGeometry, ...]


@dataclass(frozen=True)
class UrdfMimic:
    joint: str
    multiplier: float = 1.0
    offset: float = 0.0


@dataclass(frozen=True)
class UrdfJoint:
    name: str
    kind: str
    parent: str
    child: str
    T_parent_joint: np.ndarray
    axis: tuple[float, float, float]
    lower: float
    upper: float
    mimic: UrdfMimic | None = None


@dataclass(frozen=True)
class UrdfModel:
    """A parsed URDF: ``joints`` ordered parent before child (a stable topological order of the file's order)."""

    name: str
    root: str
    links: dict[str, UrdfLink]
    joints: tuple[UrdfJoint, ...] = field(default=())

    def joint(self, name: str) -> UrdfJoint:
        for j in self.joints:
            if j.name == name:
                return j
        raise KeyError(name)


def _bad(file: str, element: str, defect: str) -> InvalidHand:
    return InvalidHand(f"{file}: {element}: {defect}")


def parse_xml(data: bytes, file: str) -> etree._Element:
    """Parse XML safely: no entity expansion, no DTD loading, no network; a DOCTYPE with declarations is refused."""
    if len(data) > MAX_URDF_BYTES:
        raise _bad(file, "file", f"{len(data)} bytes is larger than the {MAX_URDF_BYTES} accepted")
    parser = etree.XMLParser(
        resolve_entities=False, no_network=True, load_dtd=False, dtd_validation=False, huge_tree=False
    )
    try:
        root = etree.fromstring(data, parser)
    except etree.XMLSyntaxError as e:
        raise _bad(file, "XML", f"not well-formed ({e})") from None
    doc = root.getroottree().docinfo
    if doc.internalDTD is not None or b"<!ENTITY" in data:
        raise _bad(file, "<!DOCTYPE>", "DTDs and entity declarations are not accepted")
    return root


def _floats(text: str | None, n: int, file: str, element: str, attr: str, default: str | None = None) -> list[float]:
    if text is None:
        if default is None:
            raise _bad(file, element, f"missing attribute {attr}")
        text = default
    try:
        values = [float(v) for v in text.split()]
    except ValueError:
        raise _bad(file, element, f"{attr}={text!r} is not a list of numbers") from None
    if len(values) != n:
        raise _bad(file, element, f"{attr} has {len(values)} numbers, needs {n}")
    if not all(np.isfinite(values)):
        raise _bad(file, element, f"{attr}={text!r} is not finite")
    return values


def _origin(el, file: str, element: str) -> np.ndarray:
    o = el.find("origin")
    if o is None:
        return np.eye(4)
    xyz = _floats(o.get("xyz"), 3, file, element, "<origin xyz>", "0 0 0")
    rpy = _floats(o.get("rpy"), 3, file, element, "<origin rpy>", "0 0 0")
    return urdf_origin((xyz[0], xyz[1], xyz[2]), (rpy[0], rpy[1], rpy[2]))


def _geometry(el, file: str, element: str) -> UrdfGeometry:
    g = el.find("geometry")
    if g is None or len(g) == 0:
        raise _bad(file, element, "has no <geometry>")
    shape = g[0]
    T = _origin(el, file, element)
    tag = shape.tag
    if tag == "box":
        size = _floats(shape.get("size"), 3, file, element, "<box size>")
        if min(size) <= 0:
            raise _bad(file, element, f"<box size> {size} must be positive")
        return UrdfGeometry("box", T, tuple(size))
    if tag == "cylinder":
        r = _floats(shape.get("radius"), 1, file, element, "<cylinder radius>")[0]
        h = _floats(shape.get("length"), 1, file, element, "<cylinder length>")[0]
        if r <= 0 or h <= 0:
            raise _bad(file, element, "<cylinder> radius and length must be positive")
        return UrdfGeometry("cylinder", T, (r, h))
    if tag == "sphere":
        r = _floats(shape.get("radius"), 1, file, element, "<sphere radius>")[0]
        if r <= 0:
            raise _bad(file, element, "<sphere radius> must be positive")
        return UrdfGeometry("sphere", T, (r,))
    if tag == "mesh":
        name = shape.get("filename")
        if not name:
            raise _bad(file, element, "<mesh> has no filename")
        s = _floats(shape.get("scale"), 3, file, element, "<mesh scale>", "1 1 1")
        if min(s) <= 0:
            raise _bad(file, element, f"<mesh scale> {s} must be positive")
        return UrdfGeometry("mesh", T, filename=name, scale=(s[0], s[1], s[2]))
    raise _bad(file, element, f"geometry <{tag}> is not supported (box, cylinder, sphere, mesh)")


def _named(el, tag: str, seen, file: str) -> tuple[str, str]:
    """An element's name and its description for messages (``<joint name="j1">``); unnamed or repeated: an error."""
    name = el.get("name")
    if not name:
        raise _bad(file, f"<{tag}>", "has no name")
    element = f'<{tag} name="{name}">'
    if name in seen:
        raise _bad(file, element, "is defined twice")
    return str(name), element


def parse_urdf(data: bytes, file: str = "hand.urdf") -> UrdfModel:
    """The links and joints of URDF text ``data`` (``file`` names it in errors)."""
    root = parse_xml(data, file)
    if root.tag != "robot":
        raise _bad(file, f"<{root.tag}>", "the root element must be <robot>")
    links: dict[str, UrdfLink] = {}
    for el in root.findall("link"):
        name, element = _named(el, "link", links, file)
        mass = None
        m = el.find("inertial/mass")
        if m is not None:
            mass = _floats(m.get("value"), 1, file, element, "<mass value>")[0]
            if mass < 0:
                raise _bad(file, element, f"<mass value> {mass} is negative")
        links[name] = UrdfLink(
            name,
            mass,
            tuple(_geometry(c, file, f"{element} <collision>") for c in el.findall("collision")),
            tuple(_geometry(v, file, f"{element} <visual>") for v in el.findall("visual")),
        )
    if not links:
        raise _bad(file, "<robot>", "has no <link>")
    joints: list[UrdfJoint] = []
    names: set[str] = set()
    children: set[str] = set()
    for el in root.findall("joint"):
        name, element = _named(el, "joint", names, file)
        names.add(name)
        kind = el.get("type")
        if kind not in JOINT_TYPES:
            raise _bad(file, element, f"type {kind!r} is not supported ({', '.join(JOINT_TYPES)})")
        parent_el, child_el = el.find("parent"), el.find("child")
        if parent_el is None or child_el is None:
            raise _bad(file, element, "needs <parent link> and <child link>")
        parent, child = parent_el.get("link"), child_el.get("link")
        for role, link in (("parent", parent), ("child", child)):
            if link not in links:
                raise _bad(file, element, f"<{role} link={link!r}> names no <link>")
        assert parent is not None and child is not None
        if child in children:
            raise _bad(file, element, f"link {child!r} is the child of two joints (URDF is a tree)")
        children.add(child)
        axis = np.array(_floats(el.find("axis").get("xyz") if el.find("axis") is not None else None, 3, file,
                                element, "<axis xyz>", "1 0 0"))  # fmt: skip
        if kind != "fixed":
            norm = float(np.linalg.norm(axis))
            if norm < 1e-9:
                raise _bad(file, element, "<axis xyz> is zero")
            axis = axis / norm
        lower, upper = -np.inf, np.inf
        lim = el.find("limit")
        if kind in ("revolute", "prismatic"):
            if lim is None:
                raise _bad(file, element, f"a {kind} joint needs <limit lower upper>")
            lower = _floats(lim.get("lower"), 1, file, element, "<limit lower>", "0")[0]
            upper = _floats(lim.get("upper"), 1, file, element, "<limit upper>", "0")[0]
            if upper < lower:
                raise _bad(file, element, f"<limit> upper {upper} is below lower {lower}")
        elif kind == "continuous":
            kind, lower, upper = "revolute", -2 * np.pi, 2 * np.pi
        mimic = None
        mi = el.find("mimic")
        if mi is not None:
            if not mi.get("joint"):
                raise _bad(file, element, "<mimic> has no joint")
            mimic = UrdfMimic(
                str(mi.get("joint")),
                _floats(mi.get("multiplier"), 1, file, element, "<mimic multiplier>", "1")[0],
                _floats(mi.get("offset"), 1, file, element, "<mimic offset>", "0")[0],
            )
        joints.append(
            UrdfJoint(
                name,
                kind,
                parent,
                child,
                _origin(el, file, element),
                (float(axis[0]), float(axis[1]), float(axis[2])),
                float(lower),
                float(upper),
                mimic,
            )
        )
    roots = [n for n in links if n not in children]
    if len(roots) != 1:
        raise _bad(file, "<robot>", f"needs exactly one root link, has {len(roots)}: {roots[:5]}")
    ordered: list[UrdfJoint] = []
    known = {roots[0]}
    pending = list(joints)
    while pending:  # file order, each joint as soon as its parent link is placed
        ready = next((j for j in pending if j.parent in known), None)
        if ready is None:
            raise _bad(file, f'<joint name="{pending[0].name}">', "is not connected to the root link (a loop?)")
        ordered.append(ready)
        known.add(ready.child)
        pending.remove(ready)
    for j in ordered:
        if j.mimic is not None and j.mimic.joint not in names:
            raise _bad(file, f'<joint name="{j.name}">', f"<mimic joint={j.mimic.joint!r}> names no joint")
    unused = sorted(set(links) - known)
    if unused:
        raise _bad(file, f'<link name="{unused[0]}">', "is not connected to the root link")
    return UrdfModel(str(root.get("name") or "hand"), roots[0], links, tuple(ordered))


def resolve_mesh_path(filename: str, base_dir: Path, file: str, element: str) -> Path:
    """The local path of a ``<mesh filename>``: relative to the URDF's directory, ``package://<pkg>/x`` as ``x``
    relative to it, or a ``file://`` URI below it. Absolute paths, ``..`` and anything that leaves ``base_dir`` are
    refused (an uploaded hand must bring its meshes)."""
    name = filename
    if name.startswith("package://"):
        name = name[len("package://") :].split("/", 1)[1] if "/" in name[len("package://") :] else ""
    elif name.startswith("file://"):
        name = name[len("file://") :]
    p = PurePosixPath(name)
    if not name or p.is_absolute() or ".." in p.parts or "\\" in name or ":" in p.parts[0]:
        raise _bad(file, element, f"mesh filename {filename!r} must be a relative path inside the hand's folder")
    path = (base_dir / Path(*p.parts)).resolve()
    base = base_dir.resolve()
    if base not in path.parents:
        raise _bad(file, element, f"mesh filename {filename!r} leaves the hand's folder")
    if not path.is_file():
        raise _bad(file, element, f"mesh file {filename!r} not found beside the URDF")
    return path

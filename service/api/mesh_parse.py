"""Parsing an uploaded mesh without letting it hurt the API process (issue 10, item 5).

Two layers, both before trimesh builds any array in the API process:

1. :func:`precheck` — bytes-only, cheap: refuse ZIP and gzip containers (no accepted format needs one; pycollada
   opens a ``.dae`` that is a ZIP, a zip bomb), refuse XML with a DTD or entities (XXE, billion laughs), and count
   the faces the file *declares* (binary STL header, PLY/OFF headers, OBJ ``f`` lines, ASCII STL facets, glTF/GLB
   accessors multiplied by how often the node graph instances each mesh) against the face limit.
2. :func:`parse_bounded` — :func:`sim.objects.load_mesh` in a bounded child process
   (:func:`service.api.bounded_child.run_bounded`: an address-space limit (``RLIMIT_AS``) and a wall-clock limit;
   the child is killed on breach). Only the validated vertex and face arrays come back.

Errors are :class:`sim.errors.InvalidMesh` with a named defect (422 problem+json), except a parse that needs more
memory than allowed, which is :class:`MeshTooComplex` (413, defect ``parse-memory-limit``).
"""

from __future__ import annotations

import json
import re
import struct
from typing import Any

import numpy as np

from sim.errors import InvalidMesh

from .bounded_child import ChildDied, ChildOutOfMemory, ChildRaised, ChildTimeout, run_bounded

#: Defaults (the API passes its settings): the child may grow by this much address space, and run this long.
PARSE_MEMORY_BYTES = 1024 * 1024 * 1024
PARSE_TIMEOUT_S = 30.0
MAX_FACES = 500_000


class MeshTooComplex(InvalidMesh):
    """Parsing the upload needed more memory than the limit (HTTP 413)."""

    http_status = 413


# ------------------------------------------------------------------------------------------------- pre-checks
def _refuse(defect: str, message: str) -> None:
    raise InvalidMesh(defect, message)


def _declared_faces(data: bytes, file_type: str) -> int | None:
    """The number of triangles the file says it holds (an upper bound where polygons are triangulated), or None
    when it cannot be told cheaply."""
    if file_type == "stl":
        head = data[:512].lstrip().lower()
        if head.startswith(b"solid") and b"facet" in data[:4096]:
            return data.count(b"facet normal") or data.count(b"facet")
        if len(data) >= 84:
            (n,) = struct.unpack("<I", data[80:84])
            if 84 + 50 * n != len(data) and n > MAX_FACES:
                return n  # a lying header is refused by the size check below anyway
            return n
        return None
    if file_type == "ply":
        end = data.find(b"end_header")
        header = data[: end if end >= 0 else 4096][:65536]
        m = re.search(rb"element\s+face\s+(\d+)", header)
        return int(m.group(1)) if m else None
    if file_type == "off":
        lines = [ln for ln in data[:4096].splitlines() if ln.strip() and not ln.strip().startswith(b"#")]
        if not lines:
            return None
        first = lines[0].split()
        nums = first[1:] if first and first[0].upper().endswith(b"OFF") else first
        if len(nums) < 2 and len(lines) > 1:
            nums = lines[1].split()
        try:
            return int(nums[1])
        except (IndexError, ValueError):
            return None
    if file_type == "obj":
        count = data.count(b"\nf ") + (1 if data.startswith(b"f ") else 0)
        return count
    if file_type in ("glb", "gltf"):
        return _gltf_faces(data, file_type)
    if file_type == "dae":
        counts = re.findall(rb"<(?:triangles|polylist|polygons)[^>]*\bcount\s*=\s*[\"'](\d+)", data)
        return sum(int(c) for c in counts) if counts else None
    return None


def _gltf_json(data: bytes, file_type: str) -> dict[str, Any]:
    if file_type == "glb":
        if len(data) < 20 or data[:4] != b"glTF":
            _refuse("unreadable", "not a GLB file (no glTF magic)")
        length, kind = struct.unpack("<I4s", data[12:20])
        if kind != b"JSON" or 20 + length > len(data):
            _refuse("unreadable", "GLB JSON chunk missing or truncated")
        raw = data[20 : 20 + length]
    else:
        raw = data
    try:
        doc = json.loads(raw)
    except (ValueError, UnicodeDecodeError) as exc:
        raise InvalidMesh("unreadable", f"glTF JSON is not valid: {exc}") from exc
    if not isinstance(doc, dict):
        _refuse("unreadable", "glTF JSON is not an object")
    return doc


def _gltf_faces(data: bytes, file_type: str) -> int:
    """Triangles after instancing: each mesh's triangle count × the number of node paths that reach it."""
    doc = _gltf_json(data, file_type)
    accessors = doc.get("accessors") or []
    meshes = doc.get("meshes") or []
    nodes = doc.get("nodes") or []

    def acc_count(i) -> int:
        try:
            return int(accessors[int(i)].get("count", 0))
        except (IndexError, ValueError, TypeError, AttributeError):
            return 0

    per_mesh = []
    for m in meshes:
        tri = 0
        for p in (m.get("primitives") or []) if isinstance(m, dict) else []:
            if not isinstance(p, dict):
                continue
            if p.get("indices") is not None:
                tri += acc_count(p["indices"]) // 3
            else:
                tri += acc_count((p.get("attributes") or {}).get("POSITION", -1)) // 3
        per_mesh.append(tri)
    # How many times each node is instanced: walk from the scene roots, multiplying along children.
    total = 0
    scenes = doc.get("scenes") or [{"nodes": list(range(len(nodes)))}]
    scene = scenes[int(doc.get("scene", 0) or 0)] if scenes else {}
    stack = [(int(n), 0) for n in (scene.get("nodes") or []) if isinstance(n, int)]
    visits = 0
    while stack:
        n, depth = stack.pop()
        visits += 1
        if visits > 1_000_000 or depth > 64:  # an instancing bomb: the graph alone explodes
            _refuse("too-many-faces", "the glTF node graph instances its meshes more than a million times")
        if not 0 <= n < len(nodes) or not isinstance(nodes[n], dict):
            continue
        mi = nodes[n].get("mesh")
        if isinstance(mi, int) and 0 <= mi < len(per_mesh):
            total += per_mesh[mi]
            if total > 10 * MAX_FACES:
                break
        stack.extend((int(c), depth + 1) for c in (nodes[n].get("children") or []) if isinstance(c, int))
    return total


def precheck(data: bytes, file_type: str, *, max_faces: int = MAX_FACES) -> None:
    """Refuse containers, XML entity tricks and declared face counts above ``max_faces`` (bytes only)."""
    if data[:4] in (b"PK\x03\x04", b"PK\x05\x06", b"PK\x07\x08"):
        _refuse(
            "zip-container",
            "ZIP archives are not accepted (no supported mesh format needs one); upload the mesh file itself",
        )
    if data[:2] == b"\x1f\x8b":
        _refuse("compressed", "compressed (gzip) files are not accepted; upload the mesh file itself")
    if file_type == "dae" or data.lstrip()[:5] == b"<?xml":
        head = data[:65536]
        if re.search(rb"<!DOCTYPE|<!ENTITY", head, re.IGNORECASE):
            _refuse("xml-entities", "XML with a DTD or entity declarations is not accepted")
    n = _declared_faces(data, file_type)
    if n is not None and n > max_faces:
        _refuse("too-many-faces", f"the file declares {n} faces; the limit is {max_faces}")
    if file_type == "stl" and n is not None and not data[:512].lstrip().lower().startswith(b"solid"):
        if len(data) != 84 + 50 * n and len(data) >= 84:
            _refuse(
                "unreadable",
                f"binary STL header says {n} triangles ({84 + 50 * n} bytes) but the file has {len(data)} bytes",
            )


# ------------------------------------------------------------------------------------------- bounded child
def _load_arrays(
    data: bytes, file_type: str, units: str, max_faces: int, allow_multiple_bodies: bool
) -> tuple[str, Any, Any]:
    """In the child: ``("ok", vertices, faces)`` of the validated mesh, or ``("invalid", defect, message)``."""
    from sim.objects import load_mesh

    try:
        mesh = load_mesh(
            data, file_type=file_type, units=units, max_faces=max_faces, allow_multiple_bodies=allow_multiple_bodies
        )
    except InvalidMesh as exc:
        return ("invalid", exc.defect, exc.message)
    return (
        "ok",
        np.ascontiguousarray(mesh.vertices, dtype=np.float64),
        np.ascontiguousarray(mesh.faces, dtype=np.int64),
    )


def parse_bounded(
    data: bytes,
    *,
    file_type: str,
    units: str,
    max_faces: int = MAX_FACES,
    memory_bytes: int = PARSE_MEMORY_BYTES,
    timeout_s: float = PARSE_TIMEOUT_S,
    allow_multiple_bodies: bool = False,
):
    """:func:`sim.objects.load_mesh` in a bounded child process; returns the validated ``trimesh.Trimesh``."""
    import trimesh

    precheck(data, file_type, max_faces=max_faces)
    try:
        out = run_bounded(
            _load_arrays,
            (data, file_type, units, max_faces, allow_multiple_bodies),
            memory_bytes=memory_bytes,
            timeout_s=timeout_s,
            name="graspset-mesh-parse",
        )
    except ChildTimeout:
        raise InvalidMesh("parse-timeout", f"parsing the mesh took longer than {timeout_s:g} s; simplify it") from None
    except ChildOutOfMemory:
        raise MeshTooComplex(
            "parse-memory-limit",
            f"parsing the mesh needs more than {memory_bytes >> 20} MiB; upload a smaller or simpler mesh",
        ) from None
    except ChildDied as exc:
        raise MeshTooComplex(
            "parse-memory-limit",
            "the mesh parser died (memory or resource limit, exit "
            f"code {exc.exitcode}); upload a smaller or simpler mesh",
        ) from None
    except ChildRaised as exc:
        raise InvalidMesh("unreadable", f"could not parse the {file_type.upper()} file: {exc.message}") from None
    if out[0] == "invalid":
        raise InvalidMesh(out[1], out[2])
    mesh = trimesh.Trimesh(vertices=out[1], faces=out[2], process=False, validate=False)
    mesh.units = "m"
    return mesh

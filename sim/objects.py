"""Object ingest: a mesh file → a validated rigid object resting on the table (:class:`ObjectModel`).

Frames (see docs/CONTRACTS.md): the *object mesh frame* is the file's frame scaled to metres; grasp poses live in it.
The *world* has the table top at z = 0, +Z up. ``ObjectModel.T_world_obj`` is the resting pose of the mesh frame in
the world.

Friction is per object (``mu_hand`` hand–object, ``mu_table`` object–table; one Coulomb coefficient per pair, the
static value). The defaults 0.5 / 0.3 are the seed's Table II (Kim et al., IEEE T-RO 2013) static coefficients of the
Pop-Tarts box (finger tip 0.50, table 0.30; the Fuze bottle got the same, chosen rather than measured: footnote 9).
They are not every object's: Table II's plastic mug is 0.47 / 0.39 (finger, static / dynamic) and 0.19 / 0.14
(table), the watering can 0.40 / 0.30 and 0.23 / 0.14, the long box 1.53 / 0.45 and 0.36 / 0.19. Give an object's
own values at ingest (``--mu-hand`` / ``--mu-table``, ``mu_hand`` / ``mu_table`` form fields).
"""

from __future__ import annotations

import hashlib
import io
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast

import numpy as np
import trimesh

from .cache import write_atomic
from .errors import InvalidMesh, InvalidSettings

#: Default hand–object / object–table Coulomb coefficients: seed Table II, static, Pop-Tarts box (finger tip 0.50,
#: table 0.30). Not the mug's (0.47 / 0.19): see the module docstring.
MU_HAND_DEFAULT = 0.5
MU_TABLE_DEFAULT = 0.3

#: Seed Table II in full (object: ((finger tip μ_s, μ_d), (table μ_s, μ_d))), for reference and tests.
SEED_TABLE_II_MU = {
    "pop-tarts": ((0.50, 0.30), (0.30, 0.20)),
    "fuze bottle": ((0.50, 0.30), (0.30, 0.20)),
    "mug": ((0.47, 0.39), (0.19, 0.14)),
    "watering can": ((0.40, 0.30), (0.23, 0.14)),
    "long box": ((1.53, 0.45), (0.36, 0.19)),
}

#: Length of one unit of each accepted input unit, in metres (1 in = 0.0254 m exactly, NIST SP 811).
UNIT_SCALE_M = {"m": 1.0, "cm": 0.01, "mm": 0.001, "in": 0.0254}

#: Accepted range of the largest bounding-box extent after scaling (graspable by the Barrett/parallel-jaw hands).
MIN_EXTENT_M = 0.005
MAX_EXTENT_M = 1.5

#: File types we load (trimesh names). GLTF is only accepted with embedded (data-URI) buffers: no resolver is given.
MESH_FILE_TYPES = ("stl", "obj", "ply", "off", "glb", "gltf", "dae")

REST_MODES = ("as-is", "stable")

#: Vertices closer than this (m) are one vertex before bodies are counted: UV/normal seams and float32 round-off
#: split a surface into pieces that share positions only up to ~1e-7 m (1 µm is far below any simulated feature).
MERGE_TOL_M = 1e-6

#: Pieces (connected components) closer than this (m) — touching or overlapping, e.g. the convex pieces of a
#: decomposition — are one rigid body. Pieces farther apart are refused unless ``allow_multiple_bodies``.
BODY_GAP_TOL_M = 0.5e-3

#: Surface points sampled per piece (besides its vertices) when testing whether two pieces touch or overlap.
_GAP_SAMPLES = 256

#: ``mesh.metadata`` key of the convex pieces a mesh was assembled from (used as its collision geometry).
PIECES_KEY = "graspset_convex_pieces"

#: CoACD parameters used for non-convex objects (threshold = concavity tolerance, CoACD paper default 0.05).
COACD_PARAMS = {
    "threshold": 0.05,
    "max_convex_hull": 32,
    "preprocess_mode": "auto",
    "resolution": 2000,
    "mcts_iterations": 150,
    "seed": 0,
}

#: Meshes with more faces than this (scans: YCB's 025 mug has 16 372) are decomposed with
#: :data:`COACD_LARGE_MESH_PARAMS`.
LARGE_MESH_FACES = 4000

#: A smaller tree search for large meshes (CoACD's defaults: 150 iterations × 20 nodes). Measured by
#: ``benchmarks/decomposition.py`` (``results/decomposition.json``): the YCB 025 mug took 58 s instead of 131 s with the
#: same surface error (95th percentile distance from the mesh to the pieces 3.1 mm, against 3.5 mm; 32 pieces either
#: way; 48 or 64 pieces gave 2.4 / 2.1 mm in the same time, but its parallel-jaw trials then cost 1.57× / 1.41× the
#: generated mug's instead of 0.95×, benchmarks/scanned_objects.py with the cap raised). On the 1324-face
#: generated mug the same budget saves 3.5 of 7.5 s but costs accuracy (2.1 mm against 1.4 mm), so small meshes keep
#: :data:`COACD_PARAMS`.
COACD_LARGE_MESH_PARAMS = {**COACD_PARAMS, "mcts_iterations": 50, "mcts_nodes": 10}


def coacd_params(n_faces: int) -> dict:
    """The CoACD parameters for a mesh of ``n_faces`` triangles (:data:`COACD_PARAMS` or, above
    :data:`LARGE_MESH_FACES`, :data:`COACD_LARGE_MESH_PARAMS`)."""
    return COACD_LARGE_MESH_PARAMS if n_faces > LARGE_MESH_FACES else COACD_PARAMS


_DECOMPOSITION_MEMO: dict[str, tuple[trimesh.Trimesh, ...]] = {}  # per-process, most recent last
_DECOMPOSITION_MEMO_SIZE = 16


# ----------------------------------------------------------------------------------------------------------- loading
def _read_source(source: str | Path | bytes, file_type: str | None) -> tuple[bytes, str]:
    if isinstance(source, (bytes, bytearray, memoryview)):
        if not file_type:
            raise InvalidMesh("unreadable", "file_type is required when the mesh is given as bytes")
        data = bytes(source)
    else:
        path = Path(source)
        if not file_type:
            file_type = path.suffix.lstrip(".")
        try:
            data = path.read_bytes()
        except OSError as exc:
            raise InvalidMesh("unreadable", f"cannot read mesh file {path}: {exc.strerror or exc}") from exc
    file_type = file_type.lower().lstrip(".")
    if file_type not in MESH_FILE_TYPES:
        raise InvalidMesh(
            "unreadable", f"unsupported mesh file type {file_type!r}; expected one of {', '.join(MESH_FILE_TYPES)}"
        )
    return data, file_type


def _raw_arrays(data: bytes, file_type: str) -> tuple[np.ndarray, np.ndarray]:
    """Vertices and faces of every triangle geometry in the file, node transforms applied, *unprocessed*.

    Loaded from memory with no resolver, so OBJ ``mtllib``, texture and external-buffer references are never followed.
    """
    try:
        scene = trimesh.load_scene(io.BytesIO(data), file_type=file_type, resolver=None, process=False)
    except Exception as exc:  # trimesh raises many unrelated types for garbage input
        raise InvalidMesh("unreadable", f"could not parse the {file_type.upper()} file: {exc}") from exc
    vertices, faces, offset = [], [], 0
    for node in scene.graph.nodes_geometry:
        T, geom_name = scene.graph[node]
        geom = scene.geometry[geom_name]
        if not isinstance(geom, trimesh.Trimesh) or len(geom.faces) == 0:
            continue  # point clouds, paths: no surface
        v = np.asarray(geom.vertices, dtype=np.float64)
        with np.errstate(invalid="ignore"):
            v = v @ np.asarray(T, float)[:3, :3].T + np.asarray(T, float)[:3, 3]
        vertices.append(v)
        faces.append(np.asarray(geom.faces, dtype=np.int64) + offset)
        offset += len(v)
    if not faces:
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64)
    return np.vstack(vertices), np.vstack(faces)


def merge_close_vertices(vertices: np.ndarray, faces: np.ndarray, tol_m: float = MERGE_TOL_M) -> np.ndarray:
    """``faces`` re-indexed so that vertices within ``tol_m`` (m) of each other are one vertex (the lowest index of
    each cluster). Positions only: UV, normal and material seams — which OBJ/GLB loaders split into duplicate
    vertices — are ignored. Unreferenced duplicates are left for trimesh's processing to drop."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    pairs = cKDTree(vertices).query_pairs(tol_m, output_type="ndarray")
    if len(pairs) == 0:
        return faces
    n = len(vertices)
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    _, labels = connected_components(graph, directed=False)
    first = np.full(labels.max() + 1, n, dtype=np.int64)
    np.minimum.at(first, labels, np.arange(n))
    return first[labels][faces]


def _aabb_gap(a: trimesh.Trimesh, b: trimesh.Trimesh) -> float:
    """Distance (m) between the axis-aligned bounding boxes of two meshes (0 if they overlap)."""
    lo = np.maximum(a.bounds[0], b.bounds[0])
    hi = np.minimum(a.bounds[1], b.bounds[1])
    return float(np.linalg.norm(np.maximum(lo - hi, 0.0)))


def _surface_points(mesh: trimesh.Trimesh) -> np.ndarray:
    """The vertices, face centroids and a fixed-seed area-weighted sample of the surface (m)."""
    sample, _ = trimesh.sample.sample_surface(mesh, _GAP_SAMPLES, seed=0)
    return np.vstack([mesh.vertices, mesh.triangles_center, sample])


def piece_gap(a: trimesh.Trimesh, b: trimesh.Trimesh, tol_m: float = BODY_GAP_TOL_M) -> float:
    """An upper bound of the distance (m) between two closed pieces: 0 if one's surface points lie inside the
    other (they overlap), else the smallest distance from sampled surface points of each to the other's surface.
    Exact when it matters: pieces whose bounding boxes are more than ``tol_m`` apart return that box gap."""
    box = _aabb_gap(a, b)
    if box > tol_m:
        return box
    best = math.inf
    for p, q in ((a, b), (b, a)):
        pts = _surface_points(p)
        near = pts[np.all((pts >= q.bounds[0] - tol_m) & (pts <= q.bounds[1] + tol_m), axis=1)]
        if len(near) == 0:
            continue
        if q.is_watertight and np.any(q.contains(near)):
            return 0.0
        _, dist, _ = trimesh.proximity.closest_point(q, near)
        best = min(best, float(np.min(dist)))
    return best if math.isfinite(best) else box


def touching_groups(pieces: list[trimesh.Trimesh], tol_m: float = BODY_GAP_TOL_M) -> tuple[list[list[int]], float]:
    """Pieces grouped by contact: two pieces closer than ``tol_m`` (m) are in one group (transitively).

    Returns ``(groups of piece indices, the smallest gap (m) between two groups)`` (gap ``inf`` for one group).
    """
    n = len(pieces)
    parent = list(range(n))

    def find(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    gaps: dict[tuple[int, int], float] = {}
    for i in range(n):
        for j in range(i + 1, n):
            g = piece_gap(pieces[i], pieces[j], tol_m)
            gaps[(i, j)] = g
            if g <= tol_m:
                parent[find(i)] = find(j)
    roots: dict[int, list[int]] = {}
    for i in range(n):
        roots.setdefault(find(i), []).append(i)
    groups = sorted(roots.values())
    between = [g for (i, j), g in gaps.items() if find(i) != find(j)]
    return groups, (min(between) if between else math.inf)


def _union(pieces: list[trimesh.Trimesh]) -> trimesh.Trimesh | None:
    """The boolean union of closed pieces (manifold3d), or None if it fails or is not a volume."""
    try:
        union = trimesh.boolean.union(pieces, engine="manifold")
    except Exception:  # noqa: BLE001 - manifold3d rejects non-manifold input in several ways
        return None
    return union if isinstance(union, trimesh.Trimesh) and _is_volume(union) else None


def _one_rigid_body(pieces: list[trimesh.Trimesh], *, allow_multiple_bodies: bool) -> trimesh.Trimesh:
    """A mesh of several pieces as one rigid body: pieces that touch or overlap (within ``BODY_GAP_TOL_M``) are
    accepted, pieces farther apart only with ``allow_multiple_bodies``. The result is the pieces' union (so an
    overlap is not counted twice in the mass properties); when every piece is convex they are kept in
    ``metadata[PIECES_KEY]`` as the collision geometry (no decomposition needed)."""
    if len(pieces) > 200:
        if not allow_multiple_bodies:
            raise InvalidMesh(
                "several-bodies",
                f"the mesh has {len(pieces)} separate pieces (more than 200 are not "
                "checked for contact); pass --allow-multiple-bodies (API: "
                "allow_multiple_bodies=true) to simulate them as one rigid object",
            )
        groups, gap = [list(range(len(pieces)))], math.inf
    else:
        groups, gap = touching_groups(pieces)
    if len(groups) > 1 and not allow_multiple_bodies:
        raise InvalidMesh(
            "several-bodies",
            f"the mesh has {len(pieces)} pieces forming {len(groups)} separate bodies (the closest two are "
            f"{gap * 1e3:.3g} mm apart; pieces within {BODY_GAP_TOL_M * 1e3:g} mm of each other count as one body); "
            "pass --allow-multiple-bodies (API: allow_multiple_bodies=true) to simulate them as one rigid object",
        )
    union = _union(pieces)
    out = union if union is not None else cast(trimesh.Trimesh, trimesh.util.concatenate(pieces))
    out.metadata = {}
    if all(p.is_convex for p in pieces):
        out.metadata[PIECES_KEY] = tuple(pieces)
    return out


def _try_repair(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """Cheap, safe repairs: merge vertices, consistent outward winding, fill single triangle/quad holes."""
    mesh = mesh.copy()
    mesh.merge_vertices()
    mesh.update_faces(mesh.nondegenerate_faces())
    mesh.update_faces(mesh.unique_faces())
    mesh.remove_unreferenced_vertices()
    mesh.fill_holes()
    mesh.fix_normals()
    return mesh


def _is_volume(mesh: trimesh.Trimesh) -> bool:
    return bool(mesh.is_volume and mesh.volume > 0 and np.all(np.isfinite(mesh.center_mass)))


def _check_extent(extent: float) -> None:
    if not (math.isfinite(extent) and MIN_EXTENT_M <= extent <= MAX_EXTENT_M):
        raise InvalidMesh(
            "absurd-size",
            f"the object's largest extent is {extent:.4g} m, outside {MIN_EXTENT_M * 1e3:g} mm–{MAX_EXTENT_M:g} m; "
            "check the units",
        )


def validate_mesh(
    vertices: np.ndarray, faces: np.ndarray, *, allow_multiple_bodies: bool = False, max_faces: int = 500_000
) -> trimesh.Trimesh:
    """A validated, processed mesh from raw arrays (metres). Raises :class:`InvalidMesh` naming the defect.

    The raw arrays are checked *before* trimesh processing, which would silently drop non-finite vertices and
    their faces. Vertices within ``MERGE_TOL_M`` are merged by position (UV/normal seams ignored) before bodies are
    counted; a mesh of several pieces that touch or overlap (a convex decomposition, a scan in parts) is one rigid
    body — its union, with the pieces kept as collision geometry when all are convex. Pieces more than
    ``BODY_GAP_TOL_M`` apart raise ``several-bodies`` unless ``allow_multiple_bodies``.
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces)
    if vertices.size == 0 or faces.size == 0:
        raise InvalidMesh("empty", "the mesh has no triangles (empty, truncated, or a point cloud)")
    if vertices.ndim != 2 or vertices.shape[1] != 3 or faces.ndim != 2 or faces.shape[1] != 3:
        raise InvalidMesh("unreadable", "the mesh is not a triangle mesh (vertices (n,3), faces (m,3))")
    if not np.all(np.isfinite(vertices)):
        bad = int(np.count_nonzero(~np.all(np.isfinite(vertices), axis=1)))
        raise InvalidMesh("non-finite", f"the mesh has {bad} vertices with NaN or infinite coordinates")
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise InvalidMesh("unreadable", "the mesh has faces referencing vertices that do not exist")
    if len(faces) > max_faces:
        raise InvalidMesh("too-many-faces", f"the mesh has {len(faces)} faces; the limit is {max_faces}")

    # Pieces as the file stores them (faces sharing vertex indices), e.g. the convex hulls of a decomposition, each
    # closed by itself. Merging positions across them first would fuse their shared cut-plane vertices into
    # non-manifold edges, so they are checked one by one.
    # Size first, on the raw referenced vertices: trimesh's vertex merging (tolerance 1e-8 m) collapses a mesh
    # scaled ×1e-9 to nothing (extents None) and overflows on ×1e30, so checking after processing misreports both.
    used = vertices[np.unique(faces)]
    _check_extent(float(np.max(np.ptp(used, axis=0))))

    pieces = _file_pieces(vertices, faces)
    if pieces is not None:
        return _one_rigid_body(pieces, allow_multiple_bodies=allow_multiple_bodies)

    faces = merge_close_vertices(vertices, faces)
    mesh = trimesh.Trimesh(vertices=vertices, faces=faces, process=True, validate=True)
    if mesh.is_empty or mesh.extents is None:
        raise InvalidMesh("empty", "the mesh has no non-degenerate triangles")
    _check_extent(float(np.max(mesh.extents)))

    if not _is_volume(mesh):
        repaired = _try_repair(mesh)
        if not _is_volume(repaired):
            # closed pieces glued face to face with the same triangles (a decomposition saved as STL): the shared
            # faces, once per piece with opposite orientations, are inside the object — dropping both gives the union
            glued = _cancel_shared_faces(faces)
            if len(glued) < len(faces):
                candidate = trimesh.Trimesh(vertices=vertices, faces=glued, process=True, validate=True)
                if _is_volume(candidate):
                    repaired = candidate
        parts = [] if _is_volume(repaired) else list(mesh.split(only_watertight=False))
        if len(parts) > 1 and all(_is_volume(p) for p in parts):
            # closed pieces that share vertices (e.g. a decomposition saved as STL): non-manifold where they meet
            return _one_rigid_body(parts, allow_multiple_bodies=allow_multiple_bodies)
        if not _is_volume(repaired):
            why = (
                "not watertight"
                if not repaired.is_watertight
                else ("inconsistent winding" if not repaired.is_winding_consistent else "zero or negative volume")
            )
            raise InvalidMesh("not-a-volume", f"the mesh does not enclose a volume ({why}) and could not be repaired")
        mesh = repaired

    if int(mesh.body_count) > 1:
        mesh = _one_rigid_body(list(mesh.split(only_watertight=False)), allow_multiple_bodies=allow_multiple_bodies)
    return mesh


def _cancel_shared_faces(faces: np.ndarray) -> np.ndarray:
    """``faces`` without the pairs of coincident triangles of opposite orientation (same three vertex indices, one
    an odd permutation of the other)."""
    key = np.sort(faces, axis=1)
    # orientation: the cyclic order starting at the smallest index is either (lo, mid, hi) or (lo, hi, mid)
    lo = np.argmin(faces, axis=1)
    nxt = faces[np.arange(len(faces)), (lo + 1) % 3]
    positive = nxt == key[:, 1]
    _, inverse, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.reshape(-1)
    keep = np.ones(len(faces), dtype=bool)
    for g in np.flatnonzero(counts >= 2):
        members = np.flatnonzero(inverse == g)
        pos, neg = members[positive[members]], members[~positive[members]]
        n = min(len(pos), len(neg))
        keep[pos[:n]] = False
        keep[neg[:n]] = False
    return faces[keep]


def _file_pieces(vertices: np.ndarray, faces: np.ndarray, max_pieces: int = 1000) -> list[trimesh.Trimesh] | None:
    """The file's own pieces (connected by shared vertex *indices*) if there are several and each one, with its
    vertices merged by position, encloses a volume; else None (one piece, or open pieces such as the halves of a
    UV-seam split or the loose triangles of an STL — those are merged by position as a whole)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    n = len(vertices)
    rows = np.repeat(faces[:, 0], 2)
    cols = faces[:, 1:].reshape(-1)
    n_comp, labels = connected_components(coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n)), directed=False)
    face_labels = labels[faces[:, 0]]
    used = np.unique(face_labels)
    if len(used) < 2 or len(used) > max_pieces or np.bincount(face_labels)[used].min() < 4:
        return None
    pieces = []
    for k in used:
        f = faces[face_labels == k]
        piece = trimesh.Trimesh(vertices=vertices, faces=merge_close_vertices(vertices, f), process=True, validate=True)
        if not _is_volume(piece):
            return None
        pieces.append(piece)
    return pieces


def load_mesh(
    source: str | Path | bytes,
    *,
    file_type: str | None = None,
    units: str = "m",
    allow_multiple_bodies: bool = False,
    max_faces: int = 500_000,
    scale: float = 1.0,
) -> trimesh.Trimesh:
    """Load and validate a mesh file (STL, OBJ, PLY, OFF, GLB, GLTF with embedded buffers, DAE).

    ``units`` is the unit of the file's coordinates (``m``, ``cm``, ``mm``, ``in``); it is never guessed, and unit
    and up-axis metadata inside the file are ignored (trimesh does not apply them either). ``scale`` further
    multiplies the coordinates (e.g. ACRONYM's ``object/scale``: its grasp poses are in the scaled mesh frame).
    The result is in metres, in the object mesh frame, and encloses a volume.
    Raises :class:`~sim.errors.InvalidMesh` with ``defect`` in ``unreadable``, ``bad-units``, ``empty``,
    ``non-finite``, ``too-many-faces``, ``absurd-size``, ``not-a-volume``, ``several-bodies``.
    """
    if units not in UNIT_SCALE_M:
        raise InvalidMesh("bad-units", f"unknown units {units!r}; expected one of {', '.join(UNIT_SCALE_M)}")
    if not (math.isfinite(scale) and scale > 0):
        raise InvalidMesh("bad-units", f"scale must be a positive number, not {scale}")
    data, file_type = _read_source(source, file_type)
    vertices, faces = _raw_arrays(data, file_type)
    if vertices.size and np.all(np.isfinite(vertices)):
        vertices = vertices * (UNIT_SCALE_M[units] * float(scale))
    mesh = validate_mesh(vertices, faces, allow_multiple_bodies=allow_multiple_bodies, max_faces=max_faces)
    mesh.units = "m"
    return mesh


# ------------------------------------------------------------------------------------------------------ the model
@dataclass(frozen=True, eq=False)
class ObjectModel:
    """A rigid object ready for simulation. SI units; arrays in the object mesh frame unless named otherwise."""

    name: str
    mesh: trimesh.Trimesh  # metres, object mesh frame
    sha256: str  # of the canonical mesh (float64 vertices + int64 faces after validation, metres)
    mass_kg: float
    com: np.ndarray  # (3,) centre of mass, object mesh frame, m
    inertia: np.ndarray  # (3,3) about the COM, axes of the mesh frame, kg·m²
    mu_hand: float  # hand–object Coulomb friction (default MU_HAND_DEFAULT: Table II Pop-Tarts, not the mug's 0.47)
    mu_table: float  # object–table Coulomb friction (default MU_TABLE_DEFAULT: Table II Pop-Tarts, not the mug's 0.19)
    T_world_obj: np.ndarray  # resting pose of the mesh frame on the table (top at z = 0)
    collision_pieces: tuple[trimesh.Trimesh, ...] = field(repr=False)  # convex pieces, object mesh frame
    is_convex: bool = True

    def T_world_hand(self, grasp_pose: np.ndarray) -> np.ndarray:
        """World pose of the hand for a grasp pose ``T_obj_hand`` (4×4) at the object's resting pose."""
        return self.T_world_obj @ np.asarray(grasp_pose, dtype=float)


def mesh_sha256(mesh: trimesh.Trimesh) -> str:
    """SHA-256 of the canonical mesh: little-endian float64 vertices then int64 faces."""
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(mesh.vertices, dtype="<f8").tobytes())
    h.update(np.ascontiguousarray(mesh.faces, dtype="<i8").tobytes())
    return h.hexdigest()


def canonical_mesh_bytes(mesh: trimesh.Trimesh) -> bytes:
    """The mesh as OFF text with 17 significant digits: ``load_mesh(b, file_type="off")`` gives back the same
    vertices and faces bit for bit (hence the same :func:`mesh_sha256` and decomposition-cache key).

    trimesh's own PLY/STL/GLB exports store float32 and its OFF export 10 digits, so they do not round-trip.
    """
    out = io.StringIO()
    out.write(f"OFF\n{len(mesh.vertices)} {len(mesh.faces)} 0\n")
    np.savetxt(out, np.asarray(mesh.vertices, dtype=np.float64), fmt="%.17g")
    np.savetxt(out, np.column_stack([np.full(len(mesh.faces), 3), np.asarray(mesh.faces, dtype=np.int64)]), fmt="%d")
    return out.getvalue().encode("ascii")


def _rest_rotation(mesh: trimesh.Trimesh, com: np.ndarray, rest: str) -> np.ndarray:
    """Rotation part (4×4) of the resting pose: identity for ``as-is``; the most probable stable pose otherwise."""
    if rest == "as-is":
        return np.eye(4)
    transforms, probs = trimesh.poses.compute_stable_poses(mesh, center_mass=com, sigma=0.0, n_samples=1)
    if len(transforms) == 0:
        raise InvalidMesh("not-a-volume", "no stable resting pose found for the mesh")
    R = np.eye(4)
    R[:3, :3] = np.asarray(transforms[int(np.argmax(probs))], float)[:3, :3]
    return R


def resting_pose(mesh: trimesh.Trimesh, com: np.ndarray, rest: str = "as-is") -> np.ndarray:
    """``T_world_obj``: the mesh rotated for ``rest``, lowered until its lowest vertex touches z = 0, COM over x=y=0."""
    if rest not in REST_MODES:
        raise InvalidSettings(f"rest must be one of {REST_MODES}, not {rest!r}")
    T = _rest_rotation(mesh, com, rest)
    v = mesh.vertices @ T[:3, :3].T
    c = T[:3, :3] @ com
    T[:3, 3] = [-c[0], -c[1], -float(v[:, 2].min())]
    return T


def _decomposition_key(sha256: str, params: dict) -> str:
    text = json.dumps({"method": "coacd", **params}, sort_keys=True)
    return f"{sha256}-{hashlib.sha256(text.encode()).hexdigest()[:16]}"


def run_coacd(mesh: trimesh.Trimesh, params: dict) -> tuple[trimesh.Trimesh, ...]:
    """CoACD's convex pieces (the mesh's frame, m) of ``mesh`` with ``params``, uncached (see
    :func:`convex_decomposition` for the service's cached call)."""
    import coacd

    coacd.set_log_level("error")
    parts = coacd.run_coacd(coacd.Mesh(np.asarray(mesh.vertices), np.asarray(mesh.faces)), **params)
    return tuple(trimesh.Trimesh(np.asarray(v, float), np.asarray(f, np.int64), process=False) for v, f in parts)


def convex_decomposition(
    mesh: trimesh.Trimesh, sha256: str, cache_dir: Path | None = None
) -> tuple[trimesh.Trimesh, ...]:
    """Convex pieces (object mesh frame, m) of a non-convex mesh by CoACD (:func:`coacd_params`), cached by (mesh
    sha256, method, params).

    With ``cache_dir`` the pieces are stored as ``<key>.npz`` and read back by every later process; the write is
    atomic (temporary file + rename), so concurrent workers never read a partial file. Without it they are only
    memoised in this process.
    """
    params = coacd_params(len(mesh.faces))
    key = _decomposition_key(sha256, params)
    if key in _DECOMPOSITION_MEMO:
        _DECOMPOSITION_MEMO[key] = _DECOMPOSITION_MEMO.pop(key)
        return _DECOMPOSITION_MEMO[key]
    path = Path(cache_dir) / f"coacd-{key}.npz" if cache_dir is not None else None
    pieces: tuple[trimesh.Trimesh, ...] | None = None
    if path is not None and path.exists():
        try:
            with np.load(path) as data:
                n = int(data["n"])
                pieces = tuple(trimesh.Trimesh(data[f"v{i}"], data[f"f{i}"], process=False) for i in range(n))
        except (OSError, KeyError, ValueError):
            pieces = None  # unreadable cache entry: recompute and overwrite
    if pieces is None:
        pieces = run_coacd(mesh, params)
        if path is not None:
            arrays: dict[str, Any] = {"n": np.array(len(pieces))}
            for i, p in enumerate(pieces):
                arrays[f"v{i}"], arrays[f"f{i}"] = np.asarray(p.vertices), np.asarray(p.faces)
            write_atomic(path, lambda fh: np.savez(fh, **arrays))
    _DECOMPOSITION_MEMO[key] = pieces
    while len(_DECOMPOSITION_MEMO) > _DECOMPOSITION_MEMO_SIZE:
        _DECOMPOSITION_MEMO.pop(next(iter(_DECOMPOSITION_MEMO)))
    return pieces


def _check_positive(name: str, value: float, allow_zero: bool = False) -> float:
    value = float(value)
    if not math.isfinite(value) or value < 0 or (value == 0 and not allow_zero):
        raise InvalidSettings(f"{name} must be a finite number {'≥' if allow_zero else '>'} 0, not {value}")
    return value


def prepare_object(
    mesh: trimesh.Trimesh,
    *,
    mass_kg: float,
    mu_hand: float = MU_HAND_DEFAULT,
    mu_table: float = MU_TABLE_DEFAULT,
    rest: str = "as-is",
    cache_dir: Path | None = None,
    name: str = "object",
) -> ObjectModel:
    """An :class:`ObjectModel` from a validated mesh in metres (as returned by :func:`load_mesh`).

    Mass properties assume uniform density scaled to ``mass_kg``. ``rest="as-is"`` keeps the mesh orientation (+Z up)
    and lowers it onto the table; ``"stable"`` uses the most probable stable pose (trimesh.poses.compute_stable_poses).
    Collision geometry is the mesh itself when convex, else the convex pieces it was assembled from (a mesh that
    arrived as a decomposition, see :func:`validate_mesh`), else a CoACD convex decomposition cached in
    ``cache_dir``.
    """
    mass_kg = _check_positive("mass_kg", mass_kg)
    mu_hand = _check_positive("mu_hand", mu_hand, allow_zero=True)
    mu_table = _check_positive("mu_table", mu_table, allow_zero=True)
    if not _is_volume(mesh):
        raise InvalidMesh("not-a-volume", "prepare_object needs a mesh that encloses a volume (use load_mesh)")
    sha = mesh_sha256(mesh)
    com = np.asarray(mesh.center_mass, dtype=float).copy()
    # trimesh's moment_inertia is about the centre of mass, mesh-frame axes, for density 1 → scale by mass / mass(ρ=1).
    inertia = np.asarray(mesh.moment_inertia, dtype=float) * (mass_kg / float(mesh.mass))
    inertia = 0.5 * (inertia + inertia.T)
    T_world_obj = resting_pose(mesh, com, rest)
    is_convex = bool(mesh.is_convex)
    given = tuple(mesh.metadata.get(PIECES_KEY) or ())  # convex pieces the mesh was assembled from (validate_mesh)
    pieces = (mesh,) if is_convex else (given or convex_decomposition(mesh, sha, cache_dir))
    return ObjectModel(
        name=name,
        mesh=mesh,
        sha256=sha,
        mass_kg=mass_kg,
        com=com,
        inertia=inertia,
        mu_hand=mu_hand,
        mu_table=mu_table,
        T_world_obj=T_world_obj,
        collision_pieces=pieces,
        is_convex=is_convex,
    )

"""Object ingest shared by ``POST /v1/objects`` and ``graspset generate``: bytes → validated mesh → ``objects`` row.

The mesh is validated by :func:`sim.objects.load_mesh` (trimesh only, no dartpy) and its mass properties computed
with the conventions of :func:`sim.objects.prepare_object`; the stored canonical mesh is a binary PLY in metres.
An object is identified by the hash of its canonical mesh *and* its physical properties (mass, the two frictions, the
units of the file, the resting rule; :data:`db.models.OBJECT_IDENTITY`): the same bytes (or the same mesh in another
file format) with the same properties give the same row, with another mass, friction or units a new object.
Invalid meshes raise :class:`sim.errors.InvalidMesh` and nothing is stored.
"""

from __future__ import annotations

import hashlib
import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import sqlalchemy as sa

from db import queries
from db.models import Object
from db.session import Database
from sim.errors import InvalidMesh

#: Canonical storage format of ``objects.mesh_bytes`` (binary PLY keeps float64 vertices exactly).
CANONICAL_FORMAT = "ply"
#: The resting rule of ingested objects (the mesh as given, +Z up; ``mass_properties``).
REST = "as-is"


@dataclass(frozen=True)
class IngestResult:
    object: Object
    created: bool


def file_type_from_name(filename: str | None, explicit: str | None = None) -> str:
    """The trimesh file type from an explicit value or the file name's suffix (never a path on disk)."""
    from sim.objects import MESH_FILE_TYPES

    kind = (explicit or Path(filename or "").suffix.lstrip(".")).lower()
    if kind not in MESH_FILE_TYPES:
        raise InvalidMesh(
            "unreadable",
            f"unknown mesh file type {kind or '(none)'!r}; expected one of "
            f"{', '.join(MESH_FILE_TYPES)} (name the file accordingly or pass the format)",
        )
    return kind


@dataclass(frozen=True)
class MassProperties:
    """What the ``objects`` row records about the rigid body (SI; object mesh frame)."""

    com: np.ndarray  # (3,) m
    inertia: np.ndarray  # (3,3) about the COM, mesh-frame axes, kg·m²
    T_world_obj: np.ndarray  # 4×4 resting pose on the table ("as-is")


def mass_properties(mesh, mass_kg: float) -> MassProperties:
    """Uniform density scaled to ``mass_kg`` and the "as-is" resting pose — the conventions of
    :func:`sim.objects.prepare_object` (a test checks they agree), but without its convex decomposition: CoACD takes
    ~16 s for the test mug on this machine, so the upload does not wait for it. Workers decompose (and cache) when
    they first load the object."""
    from sim.objects import resting_pose

    com = np.asarray(mesh.center_mass, dtype=float).copy()
    inertia = np.asarray(mesh.moment_inertia, dtype=float) * (mass_kg / float(mesh.mass))
    inertia = 0.5 * (inertia + inertia.T)
    return MassProperties(com=com, inertia=inertia, T_world_obj=resting_pose(mesh, com, REST))


def _check_property(name: str, value: float) -> float:
    if not (np.isfinite(value) and value >= 0) or (name == "mass_kg" and value == 0):
        raise InvalidMesh("bad-properties", f"{name} must be a finite number {'>' if name == 'mass_kg' else '≥'} 0")
    return float(value)


def ingest_object(
    db: Database,
    data: bytes,
    *,
    file_type: str,
    units: str,
    mass_kg: float,
    mu_hand: float = 0.5,
    mu_table: float = 0.3,
    name: str | None = None,
    allow_multiple_bodies: bool = False,
    parse=None,
) -> IngestResult:
    """Validate ``data`` and store it as an object, or return the existing object with the same canonical mesh and
    the same mass, frictions and units (the same mesh with any of them different is stored as a new object).

    ``units`` is the unit of the file's coordinates (m, cm, mm, in); mass in kg; frictions are Coulomb coefficients.
    Touching or overlapping pieces are one rigid body; ``allow_multiple_bodies`` also accepts pieces farther apart.
    ``parse(data, file_type=, units=, allow_multiple_bodies=)`` loads and validates the mesh:
    :func:`sim.objects.load_mesh` in this process by default; the API passes
    :func:`service.api.mesh_parse.parse_bounded` (a child with memory and time limits).
    """
    from sim.objects import load_mesh, mesh_sha256

    mass_kg = _check_property("mass_kg", mass_kg)
    mu_hand = _check_property("mu_hand", mu_hand)
    mu_table = _check_property("mu_table", mu_table)
    source_sha = hashlib.sha256(data).hexdigest()
    physical = (
        Object.mass_kg == mass_kg,
        Object.mu_hand == mu_hand,
        Object.mu_table == mu_table,
        Object.units_in == units,
        Object.rest == REST,
    )
    with db.session() as s:
        known = s.scalars(sa.select(Object).where(Object.source_sha256 == source_sha, *physical)).first()
        if known is not None:
            return IngestResult(known, False)

    mesh = (parse or load_mesh)(data, file_type=file_type, units=units, allow_multiple_bodies=allow_multiple_bodies)
    sha = mesh_sha256(mesh)
    with db.session() as s:
        known = s.scalars(sa.select(Object).where(Object.sha256 == sha, *physical)).first()
        if known is not None:
            return IngestResult(known, False)
    props = mass_properties(mesh, mass_kg)
    buf = io.BytesIO()
    mesh.export(buf, file_type=CANONICAL_FORMAT)
    with db.write() as s:
        obj, created = queries.get_or_create_object(
            s,
            sha256=sha,
            mesh_bytes=buf.getvalue(),
            mass_kg=mass_kg,
            mesh_format=CANONICAL_FORMAT,
            name=(name or "object")[:200],
            units_in=units,
            source_sha256=source_sha,
            n_vertices=len(mesh.vertices),
            n_faces=len(mesh.faces),
            volume_m3=float(mesh.volume),
            extents_m=[float(v) for v in mesh.extents],
            mu_hand=mu_hand,
            mu_table=mu_table,
            com_m=props.com.tolist(),
            inertia_kgm2=props.inertia.tolist(),
            rest=REST,
            T_world_obj=props.T_world_obj.tolist(),
            is_convex=bool(mesh.is_convex),
            info={"source_format": file_type},
        )
    return IngestResult(obj, created)

"""Object ingest shared by ``POST /v1/objects`` and ``graspset generate``: bytes → validated mesh → ``objects`` row.

The mesh is validated by :func:`sim.objects.load_mesh` (trimesh only, no dartpy) and its mass properties computed by
:func:`sim.objects.prepare_object`; the stored canonical mesh is a binary PLY in metres. An object is identified by
the hash of its canonical mesh, so the same bytes (or the same mesh in another file format) give the same row.
Invalid meshes raise :class:`sim.errors.InvalidMesh` and nothing is stored.
"""

from __future__ import annotations

import hashlib
import io
from dataclasses import dataclass
from pathlib import Path

import sqlalchemy as sa

from db import queries
from db.models import Object
from db.session import Database
from sim.errors import InvalidMesh

#: Canonical storage format of ``objects.mesh_bytes`` (binary PLY keeps float64 vertices exactly).
CANONICAL_FORMAT = "ply"


@dataclass(frozen=True)
class IngestResult:
    object: Object
    created: bool


def file_type_from_name(filename: str | None, explicit: str | None = None) -> str:
    """The trimesh file type from an explicit value or the file name's suffix (never a path on disk)."""
    from sim.objects import MESH_FILE_TYPES

    kind = (explicit or Path(filename or "").suffix.lstrip(".")).lower()
    if kind not in MESH_FILE_TYPES:
        raise InvalidMesh("unreadable", f"unknown mesh file type {kind or '(none)'!r}; expected one of "
                                        f"{', '.join(MESH_FILE_TYPES)} (name the file accordingly or pass the format)")
    return kind


def ingest_object(db: Database, data: bytes, *, file_type: str, units: str, mass_kg: float, mu_hand: float = 0.5,
                  mu_table: float = 0.3, name: str | None = None, cache_dir: Path | None = None) -> IngestResult:
    """Validate ``data`` and store it as an object, or return the existing object with the same canonical mesh.

    ``units`` is the unit of the file's coordinates (m, cm, mm, in); mass in kg; frictions are Coulomb coefficients.
    """
    from sim.errors import InvalidSettings
    from sim.objects import load_mesh, mesh_sha256, prepare_object

    source_sha = hashlib.sha256(data).hexdigest()
    with db.session() as s:
        known = s.scalars(sa.select(Object).where(Object.source_sha256 == source_sha, Object.units_in == units)).first()
        if known is not None:
            return IngestResult(known, False)

    mesh = load_mesh(data, file_type=file_type, units=units)
    sha = mesh_sha256(mesh)
    with db.session() as s:
        known = s.scalars(sa.select(Object).where(Object.sha256 == sha)).first()
        if known is not None:
            return IngestResult(known, False)
    try:
        model = prepare_object(mesh, mass_kg=mass_kg, mu_hand=mu_hand, mu_table=mu_table, cache_dir=cache_dir,
                               name=name or "object")
    except InvalidSettings as exc:
        raise InvalidMesh("bad-properties", str(exc)) from exc

    buf = io.BytesIO()
    model.mesh.export(buf, file_type=CANONICAL_FORMAT)
    with db.write() as s:
        obj, created = queries.get_or_create_object(
            s, sha256=model.sha256, mesh_bytes=buf.getvalue(), mass_kg=model.mass_kg, mesh_format=CANONICAL_FORMAT,
            name=(name or "object")[:200], units_in=units, source_sha256=source_sha,
            n_vertices=len(model.mesh.vertices), n_faces=len(model.mesh.faces), volume_m3=float(model.mesh.volume),
            extents_m=[float(v) for v in model.mesh.extents], mu_hand=model.mu_hand, mu_table=model.mu_table,
            com_m=[float(v) for v in model.com], inertia_kgm2=model.inertia.tolist(), rest="as-is",
            T_world_obj=model.T_world_obj.tolist(), is_convex=model.is_convex,
            info={"source_format": file_type, "collision_pieces": len(model.collision_pieces)},
        )
    return IngestResult(obj, created)

"""Grasp-file ingest shared by ``POST /v1/grasp-files`` and ``graspset score --workers``: bytes → validated grasps →
``grasp_files`` row, whose grasps a refinement job scores as its candidates (in file order).

Parsing is :mod:`service.grasp_parse` (our JSON and ACRONYM-style HDF5 by :mod:`sim.grasp_io`'s readers; the API
parses in a child process with memory and time limits, :func:`~service.grasp_parse.parse_grasp_file_bounded`). A
bad file raises :class:`~service.grasp_parse.InvalidGraspFile` naming the defect; nothing is stored. The same bytes
uploaded twice are one row (``sha256``).
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable

import sqlalchemy as sa

from db import queries
from db.models import GraspFile
from db.session import Database
from service.grasp_parse import (
    ParsedGraspFile,
    parse_grasp_file,
    safe_name,
)


def ingest_grasp_file(
    db: Database,
    data: bytes,
    *,
    name: str | None = None,
    format: str | None = None,
    parse: Callable[[bytes, str | None, str | None], ParsedGraspFile] = parse_grasp_file,
) -> tuple[GraspFile, bool]:
    """Validate (with ``parse``: in process by default; the API passes :func:`parse_grasp_file_bounded`) and store a
    grasp file, or return the stored one with the same bytes. ``(row, created)``; nothing is stored for a bad file."""
    sha = hashlib.sha256(data).hexdigest()
    with db.session() as s:
        known = s.scalars(sa.select(GraspFile).where(GraspFile.sha256 == sha)).first()
        if known is not None and format in (None, known.format):
            return known, False
    parsed = parse(data, name, format)
    with db.write() as s:
        return queries.get_or_create_grasp_file(
            s,
            sha256=sha,
            name=safe_name(name)[:200],
            format=parsed.format,
            n_grasps=len(parsed.grasps),
            size_bytes=len(data),
            object_scale=parsed.object_scale,
            object_file=parsed.object_file,
            gripper_type=parsed.gripper_type,
            grasps=parsed.grasps,
        )

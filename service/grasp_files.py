"""Grasp-file ingest shared by ``POST /v1/grasp-files`` and ``graspset score --workers``: bytes → validated grasps →
``grasp_files`` row, whose grasps a refinement job scores as its candidates (in file order).

Our JSON grasp file and ACRONYM-style HDF5 (detected by the HDF5 signature) are read by :mod:`sim.grasp_io`, the
readers ``graspset score`` uses, from a private temporary file named like the upload (so messages name the upload,
e.g. ``grasps.json[3]: bad pose: …``). A bad file raises :class:`InvalidGraspFile` naming the defect; nothing is
stored. The same bytes uploaded twice are one row (``sha256``).
"""

from __future__ import annotations

import hashlib
import json
import re
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import sqlalchemy as sa

from db import queries
from db.models import GraspFile
from db.session import Database
from worker.errors import AppError

#: Largest number of grasps one file may hold (a refinement job's candidates: the job limit of sampled ones).
MAX_GRASPS = 100_000


class InvalidGraspFile(AppError, ValueError):
    """An uploaded grasp file that cannot be used; ``defect`` is one of ``empty``, ``unreadable``, ``bad-grasp``,
    ``too-many-grasps``, ``bad-format``."""

    status, slug, title = 422, "invalid-grasp-file", "Invalid grasp file"

    def __init__(self, defect: str, message: str) -> None:
        super().__init__(message)
        self.defect = defect

    def problem_extra(self) -> dict[str, Any]:
        return {"defect": self.defect}


@dataclass(frozen=True)
class ParsedGraspFile:
    format: str  # "json" | "acronym"
    grasps: list[dict[str, Any]]  # Grasp.to_json() entries in file order
    object_scale: float = 1.0
    object_file: str | None = None
    gripper_type: str | None = None


def _safe_name(name: str | None) -> str:
    stem = re.sub(r"[^A-Za-z0-9._-]+", "_", Path(name or "grasps").name)[:100].lstrip(".")
    return stem or "grasps"


def parse_grasp_file(data: bytes, name: str | None = None, format: str | None = None) -> ParsedGraspFile:
    """Validate ``data`` as our JSON grasp file or ACRONYM HDF5 (``format`` "json" | "acronym"; default: by the
    HDF5 signature). Raises :class:`InvalidGraspFile`."""
    from sim.errors import InvalidGrasp
    from sim.grasp_io import HDF5_SIGNATURE, read_acronym, read_json_grasps

    if not data:
        raise InvalidGraspFile("empty", "the grasp file is empty")
    kind = format or ("acronym" if data[:8] == HDF5_SIGNATURE else "json")
    if kind not in ("json", "acronym"):
        raise InvalidGraspFile("bad-format", f"unknown grasp file format {kind!r}; expected json or acronym")
    if kind == "acronym" and data[:8] != HDF5_SIGNATURE:
        raise InvalidGraspFile("unreadable", "not an HDF5 file (no HDF5 signature); an ACRONYM file is HDF5")
    if kind == "json":
        try:
            json.loads(data)
        except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
            raise InvalidGraspFile("unreadable", f"not a JSON document: {exc}") from exc
    with tempfile.TemporaryDirectory(prefix="graspset-grasps-") as tmp:
        path = Path(tmp) / _safe_name(name)
        path.write_bytes(data)
        try:
            if kind == "acronym":
                acr = read_acronym(path)
                parsed = ParsedGraspFile(
                    "acronym",
                    [g.to_json() for g in acr.grasps],
                    object_scale=acr.object_scale,
                    object_file=acr.object_file,
                    gripper_type=acr.gripper_type,
                )
            else:
                parsed = ParsedGraspFile("json", [g.to_json() for g in read_json_grasps(path)])
        except InvalidGrasp as exc:
            message = str(exc).replace(str(path), path.name)
            raise InvalidGraspFile("unreadable" if message.startswith("cannot") else "bad-grasp", message) from exc
        except Exception as exc:  # a reader's own error on a damaged file: still the file's defect, never a 500
            raise InvalidGraspFile("unreadable", f"cannot read the grasp file: {type(exc).__name__}: {exc}") from exc
    if not parsed.grasps:
        raise InvalidGraspFile("empty", "the grasp file holds no grasps")
    if len(parsed.grasps) > MAX_GRASPS:
        raise InvalidGraspFile("too-many-grasps", f"{len(parsed.grasps)} grasps; at most {MAX_GRASPS} per file")
    return parsed


def ingest_grasp_file(
    db: Database, data: bytes, *, name: str | None = None, format: str | None = None
) -> tuple[GraspFile, bool]:
    """Validate and store a grasp file, or return the stored one with the same bytes. ``(row, created)``."""
    sha = hashlib.sha256(data).hexdigest()
    with db.session() as s:
        known = s.scalars(sa.select(GraspFile).where(GraspFile.sha256 == sha)).first()
        if known is not None and format in (None, known.format):
            return known, False
    parsed = parse_grasp_file(data, name, format)
    with db.write() as s:
        return queries.get_or_create_grasp_file(
            s,
            sha256=sha,
            name=_safe_name(name)[:200],
            format=parsed.format,
            n_grasps=len(parsed.grasps),
            size_bytes=len(data),
            object_scale=parsed.object_scale,
            object_file=parsed.object_file,
            gripper_type=parsed.gripper_type,
            grasps=parsed.grasps,
        )

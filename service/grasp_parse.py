"""Parsing an uploaded grasp file (our JSON or ACRONYM-style HDF5) into validated grasps, in this process
(:func:`parse_grasp_file`, for the CLI's own files) or in a bounded child (:func:`parse_grasp_file_bounded`, for
``POST /v1/grasp-files``: :func:`service.api.bounded_child.run_bounded`, memory and wall-clock limits), so a hostile
file cannot hurt the API process. Kept free of the database layer so the child imports little.

The readers are :mod:`sim.grasp_io`'s (those ``graspset score`` uses), on a private temporary file named like the
upload (so messages name the upload, e.g. ``grasps.json[3]: bad pose: …``); they check every declared HDF5 dataset
size before reading it. A bad file raises :class:`InvalidGraspFile` naming the defect.
"""

from __future__ import annotations

import json
import re
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from service.api.bounded_child import ChildDied, ChildOutOfMemory, ChildRaised, ChildTimeout, run_bounded
from worker.errors import AppError

#: Largest number of grasps one file may hold (a refinement job's candidates: the job limit of sampled ones).
MAX_GRASPS = 100_000
#: Defaults of the parser child (the API passes its settings ``upload_parse_memory_bytes`` / ``_timeout_s``).
PARSE_MEMORY_BYTES = 1024 * 1024 * 1024
PARSE_TIMEOUT_S = 30.0


class InvalidGraspFile(AppError, ValueError):
    """An uploaded grasp file that cannot be used; ``defect`` is one of ``empty``, ``unreadable``, ``bad-grasp``,
    ``too-many-grasps``, ``bad-format``, ``parse-timeout`` (and, as :class:`GraspFileTooComplex`,
    ``parse-memory-limit``, ``parser-died``)."""

    status, slug, title = 422, "invalid-grasp-file", "Invalid grasp file"

    def __init__(self, defect: str, message: str) -> None:
        super().__init__(message)
        self.defect = defect

    def problem_extra(self) -> dict[str, Any]:
        return {"defect": self.defect}


class GraspFileTooComplex(InvalidGraspFile):
    """Parsing the upload needed more memory than the limit, or killed the parser (HTTP 413)."""

    status = 413


@dataclass(frozen=True)
class ParsedGraspFile:
    format: str  # "json" | "acronym"
    grasps: list[dict[str, Any]]  # Grasp.to_json() entries in file order
    object_scale: float = 1.0
    object_file: str | None = None
    gripper_type: str | None = None


def safe_name(name: str | None) -> str:
    """The upload's file name reduced to ``[A-Za-z0-9._-]`` (at most 100 characters, no leading dot)."""
    stem = re.sub(r"[^A-Za-z0-9._-]+", "_", Path(name or "grasps").name)[:100].lstrip(".")
    return stem or "grasps"


def _kind(data: bytes, format: str | None) -> str:
    """Bytes-only checks in the caller's process: not empty, a known format, the HDF5 signature where needed."""
    from sim.grasp_io import HDF5_SIGNATURE

    if not data:
        raise InvalidGraspFile("empty", "the grasp file is empty")
    kind = format or ("acronym" if data[:8] == HDF5_SIGNATURE else "json")
    if kind not in ("json", "acronym"):
        raise InvalidGraspFile("bad-format", f"unknown grasp file format {kind!r}; expected json or acronym")
    if kind == "acronym" and data[:8] != HDF5_SIGNATURE:
        raise InvalidGraspFile("unreadable", "not an HDF5 file (no HDF5 signature); an ACRONYM file is HDF5")
    return kind


def _parse(data: bytes, name: str | None, kind: str, max_grasps: int) -> ParsedGraspFile:
    """The readers of :mod:`sim.grasp_io` on ``data`` (in whichever process calls it)."""
    from sim.errors import InvalidGrasp
    from sim.grasp_io import TooManyGrasps, read_acronym, read_json_grasps

    if kind == "json":
        try:
            json.loads(data)
        except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
            raise InvalidGraspFile("unreadable", f"not a JSON document: {exc}") from exc
    with tempfile.TemporaryDirectory(prefix="graspset-grasps-") as tmp:
        path = Path(tmp) / safe_name(name)
        path.write_bytes(data)
        try:
            if kind == "acronym":
                acr = read_acronym(path, max_grasps=max_grasps)
                parsed = ParsedGraspFile(
                    "acronym",
                    [g.to_json() for g in acr.grasps],
                    object_scale=acr.object_scale,
                    object_file=acr.object_file,
                    gripper_type=acr.gripper_type,
                )
            else:
                parsed = ParsedGraspFile("json", [g.to_json() for g in read_json_grasps(path, max_grasps=max_grasps)])
        except TooManyGrasps as exc:
            raise InvalidGraspFile("too-many-grasps", str(exc).replace(str(path), path.name)) from exc
        except InvalidGrasp as exc:
            message = str(exc).replace(str(path), path.name)
            raise InvalidGraspFile("unreadable" if message.startswith("cannot") else "bad-grasp", message) from exc
        except MemoryError:
            raise
        except Exception as exc:  # a reader's own error on a damaged file: still the file's defect, never a 500
            raise InvalidGraspFile("unreadable", f"cannot read the grasp file: {type(exc).__name__}: {exc}") from exc
    if not parsed.grasps:
        raise InvalidGraspFile("empty", "the grasp file holds no grasps")
    if len(parsed.grasps) > max_grasps:
        raise InvalidGraspFile("too-many-grasps", f"{len(parsed.grasps)} grasps; at most {max_grasps} per file")
    return parsed


def parse_grasp_file(
    data: bytes, name: str | None = None, format: str | None = None, *, max_grasps: int = MAX_GRASPS
) -> ParsedGraspFile:
    """Validate ``data`` as our JSON grasp file or ACRONYM HDF5 (``format`` "json" | "acronym"; default: by the
    HDF5 signature), in this process (the CLI, on a file its user gave). Raises :class:`InvalidGraspFile`."""
    return _parse(data, name, _kind(data, format), max_grasps)


def _parse_in_child(data: bytes, name: str | None, kind: str, max_grasps: int) -> tuple[str, Any, str]:
    """In the bounded child: ``("ok", parsed, "")`` or ``("invalid", defect, message)``."""
    try:
        return ("ok", _parse(data, name, kind, max_grasps), "")
    except InvalidGraspFile as exc:
        return ("invalid", exc.defect, str(exc))


def parse_grasp_file_bounded(
    data: bytes,
    name: str | None = None,
    format: str | None = None,
    *,
    max_grasps: int = MAX_GRASPS,
    memory_bytes: int = PARSE_MEMORY_BYTES,
    timeout_s: float = PARSE_TIMEOUT_S,
) -> ParsedGraspFile:
    """:func:`parse_grasp_file` with the parsing (JSON decoding, h5py) in a child process that may add at most
    ``memory_bytes`` of address space and run ``timeout_s`` seconds (what ``POST /v1/grasp-files`` uses): a
    timeout is a 422 ``parse-timeout``; running out of memory a 413 ``parse-memory-limit``; a parser that dies (a
    signal, typically a C library failing under the memory limit) a 413 ``parser-died``."""
    kind = _kind(data, format)
    try:
        out = run_bounded(
            _parse_in_child,
            (data, name, kind, max_grasps),
            memory_bytes=memory_bytes,
            timeout_s=timeout_s,
            name="graspset-grasp-parse",
        )
    except ChildTimeout:
        raise InvalidGraspFile(
            "parse-timeout", f"parsing the grasp file took longer than {timeout_s:g} s; upload fewer grasps"
        ) from None
    except ChildOutOfMemory:
        raise GraspFileTooComplex(
            "parse-memory-limit",
            f"parsing the grasp file needs more than {memory_bytes >> 20} MiB; upload fewer grasps",
        ) from None
    except ChildDied as exc:
        raise GraspFileTooComplex(
            "parser-died",
            f"the grasp-file parser died (exit code {exc.exitcode}: a memory or resource limit, or a damaged file "
            "crashing the reader)",
        ) from None
    except ChildRaised as exc:
        raise InvalidGraspFile("unreadable", f"cannot read the grasp file: {exc.message}") from None
    if out[0] == "invalid":
        raise InvalidGraspFile(out[1], out[2])
    return out[1]

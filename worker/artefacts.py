"""Where the per-grasp pictures live: ``<data_dir>/artefacts/<job_id>/grasp-<rank:03d>.glb|.png``.

Written by the worker (:mod:`worker.visual_jobs`, which needs ``sim``/dartpy), read by the API's dashboard. This
module imports only :mod:`sim.cache` (standard library) of ours, so the API process can use it without dartpy.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

from sim.cache import write_atomic

KINDS = ("glb", "png")
_JOB_ID = re.compile(r"^[A-Za-z0-9_-]{1,64}$")


def artefact_dir(data_dir: str | Path, job_id: str) -> Path:
    """The directory holding one job's artefacts (job ids are checked so no path can escape ``data_dir``)."""
    if not _JOB_ID.match(job_id):
        raise ValueError(f"not a job id: {job_id!r}")
    return Path(data_dir) / "artefacts" / job_id


def artefact_path(data_dir: str | Path, job_id: str, rank: int, kind: str) -> Path:
    """The file of grasp ``rank`` (1-based) of ``job_id``'s grasp set; ``kind`` is ``"glb"`` or ``"png"``."""
    if kind not in KINDS:
        raise ValueError(f"unknown artefact kind {kind!r}; expected one of {KINDS}")
    if int(rank) < 1:
        raise ValueError("rank is 1-based")
    return artefact_dir(data_dir, job_id) / f"grasp-{int(rank):03d}.{kind}"


def write_artefact(data_dir: str | Path, job_id: str, rank: int, kind: str, data: bytes) -> Path:
    """Write atomically (temp file + rename) so a reader never sees a half-written GLB."""
    # 0644: the API may run as another user on a shared volume
    return write_atomic(artefact_path(data_dir, job_id, rank, kind), lambda f: f.write(data), mode=0o644)


def read_artefact(data_dir: str | Path, job_id: str, rank: int, kind: str) -> bytes | None:
    """The artefact's bytes, or None if it was never made."""
    try:
        return artefact_path(data_dir, job_id, rank, kind).read_bytes()
    except (FileNotFoundError, ValueError):
        return None


def available_ranks(data_dir: str | Path, job_id: str, kind: str) -> set[int]:
    """Ranks of ``job_id`` that have a ``kind`` artefact."""
    try:
        d = artefact_dir(data_dir, job_id)
    except ValueError:
        return set()
    if not d.is_dir():
        return set()
    out = set()
    for p in d.glob(f"grasp-*.{kind}"):
        try:
            out.add(int(p.stem.split("-", 1)[1]))
        except ValueError:
            continue
    return out


def render_record_path(data_dir: str | Path, job_id: str) -> Path:
    """``<job's artefact dir>/render.json``: the outcome of the job's render step (see :func:`write_render_record`)."""
    return artefact_dir(data_dir, job_id) / "render.json"


def write_render_record(data_dir: str | Path, job_id: str, record: dict[str, Any]) -> Path:
    """Record how the render step of ``job_id`` ended: ``{"status": "succeeded"|"failed", "rendered": n,
    "seconds": s, "error": str|None}`` (JSON, written atomically)."""
    data = json.dumps(record, sort_keys=True).encode()
    return write_atomic(render_record_path(data_dir, job_id), lambda f: f.write(data), mode=0o644)


def read_render_record(data_dir: str | Path, job_id: str) -> dict[str, Any] | None:
    """The job's render record, or None if its render step has not ended (or the record is unreadable)."""
    try:
        out = json.loads(render_record_path(data_dir, job_id).read_bytes())
    except (OSError, ValueError):
        return None
    return out if isinstance(out, dict) else None


def data_dir_of(settings) -> Path:
    """The directory shared by the API and the workers: ``settings.data_dir`` if the settings have one, else the
    settings' ``cache_dir`` (which is per host: fine for the embedded executor and for a shared volume)."""
    d = getattr(settings, "data_dir", None) or getattr(settings, "cache_dir", None)
    if d is None:
        raise ValueError("settings have neither data_dir nor cache_dir")
    return Path(d)

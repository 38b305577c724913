"""Hands for jobs: the built-in ones (``sim/hands/data``) and uploaded ones (URDF + hand file + meshes).

An uploaded hand is a *package*: its files by relative path. :func:`build_package` proves it builds (the
:class:`~sim.hands.spec.HandSpec` and a DART skeleton of it), :func:`store_package` keeps it in the database as one
zip under its content hash, and :func:`job_hand` gives a worker on any host the hand a job names: built-in from
``sim.hands``, uploaded from the database row (unpacked once per host into ``cache_dir/hands/<sha256>``), never from
a path on the API's disk.
"""

from __future__ import annotations

import io
import os
import shutil
import tempfile
import threading
import zipfile
from pathlib import Path, PurePosixPath
from typing import TYPE_CHECKING, Any

import sqlalchemy as sa

from db import queries
from db.models import Hand, HandPackage

from .errors import AppError, UnknownHand

if TYPE_CHECKING:  # pragma: no cover
    from db.session import Database
    from sim.hands.spec import HandSpec

HAND_FILE_SUFFIX = ".hand.toml"
_ZIP_DATE = (2020, 1, 1, 0, 0, 0)  # fixed timestamps: the same files give the same archive bytes


class InvalidHandPackage(AppError, ValueError):
    """An uploaded hand that cannot be used (bad archive, bad paths, a URDF or hand file defect, a mesh problem);
    the message names the file, the element and the defect. Nothing is stored."""

    status, slug = 422, "invalid-hand"


class HandNameTaken(AppError):
    """Another hand (built-in or uploaded, with other files) already has this name."""

    status, slug, hint = 409, "hand-name-taken", "give the hand another name in its hand file"


def hand_file_of(files: dict[str, bytes]) -> str:
    """The package's one hand file (the path ending in ``.hand.toml``)."""
    found = sorted(p for p in files if p.endswith(HAND_FILE_SUFFIX))
    if len(found) != 1:
        raise InvalidHandPackage(
            f"the package needs exactly one *{HAND_FILE_SUFFIX} hand file, it has {len(found)}: {found[:5]}"
        )
    return found[0]


def write_package(files: dict[str, bytes], folder: Path) -> Path:
    """Write the package below ``folder`` (paths must already be safe, see ``service.api.hand_upload``); returns the
    hand file's path."""
    for rel, data in files.items():
        path = folder.joinpath(*PurePosixPath(rel).parts)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(data)
    return folder.joinpath(*PurePosixPath(hand_file_of(files)).parts)


def hand_summary(hand: HandSpec) -> dict[str, Any]:
    """What ``GET /v1/hands`` shows of a hand (JSON-ready)."""
    return {
        "name": hand.name,
        "description": hand.description,
        "preshape_dofs": {
            k: {"lower": d.lower, "upper": d.upper, "default": d.default, "unit": d.unit}
            for k, d in hand.preshape_dofs.items()
        },
        "default_preshapes": [dict(p) for p in hand.default_preshapes],
        "links": list(hand.link_names),
        "finger_joints": hand.finger_joint_names(),
        "motors": [{"name": m.name, "joints": dict(m.couplings), "v0": m.v0, "tau_m": m.tau_m} for m in hand.motors],
        "palm_z_m": hand.palm_z_m,
        "tcp_z_m": hand.tcp_z_m,
        "approach_depth_m": hand.approach_depth_m,
    }


def build_package(files: dict[str, bytes]) -> dict[str, Any]:
    """Build the package's hand once (HandSpec, then a DART skeleton in a kinematic scene with a probe box) and
    return its :func:`hand_summary` with ``sha256``; raises :class:`InvalidHandPackage` naming the defect."""
    import trimesh

    from sim.engine import KinematicScene
    from sim.errors import SimError
    from sim.hands.loader import content_hash, load_hand_file
    from sim.objects import prepare_object

    sha = content_hash(files)
    with tempfile.TemporaryDirectory(prefix="graspset-hand-") as tmp:
        try:
            hand = load_hand_file(write_package(files, Path(tmp)), source=f"sha256:{sha}")
            scene = KinematicScene(prepare_object(trimesh.creation.box(extents=(0.05, 0.05, 0.05)), mass_kg=0.1), hand)
            for pre in (*hand.default_preshapes, {}):
                scene.set_hand(scene.T_world_obj, pre)
        except SimError as e:
            raise InvalidHandPackage(str(e)) from None
    return {**hand_summary(hand), "sha256": sha, "n_files": len(files), "size_bytes": sum(map(len, files.values()))}


def pack(files: dict[str, bytes]) -> bytes:
    """The package as a deterministic zip (sorted paths, fixed timestamps, deflated)."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED) as z:
        for rel in sorted(files):
            z.writestr(zipfile.ZipInfo(rel, date_time=_ZIP_DATE), files[rel], compress_type=zipfile.ZIP_DEFLATED)
    return buf.getvalue()


def store_package(database: Database, files: dict[str, bytes], summary: dict[str, Any]) -> tuple[Hand, bool]:
    """Store a built package (``summary`` from :func:`build_package`): ``(hand row, created)``. The same files again
    return the existing row; another hand of the same name is :class:`HandNameTaken`."""
    try:
        return _insert_package(database, files, summary)
    except sa.exc.IntegrityError:  # the same package (or name) stored by a concurrent upload meanwhile
        return _insert_package(database, files, summary)


def _insert_package(database: Database, files: dict[str, bytes], summary: dict[str, Any]) -> tuple[Hand, bool]:
    sha = summary["sha256"]
    with database.write() as s:
        existing = s.scalars(sa.select(HandPackage).where(HandPackage.sha256 == sha)).one_or_none()
        if existing is not None:
            return s.get_one(Hand, existing.hand_id), False
        if queries.get_hand(s, summary["name"]) is not None:
            raise HandNameTaken(f"a hand named {summary['name']!r} exists already")
        hand = Hand(
            name=summary["name"],
            version=sha[:12],
            description=summary["description"] or None,
            joint_names=list(summary["preshape_dofs"]),
            spec={"source": "upload", **summary},
        )
        s.add(hand)
        s.flush()
        s.add(
            HandPackage(
                hand_id=hand.id,
                sha256=sha,
                archive=pack(files),
                n_files=summary["n_files"],
                size_bytes=summary["size_bytes"],
            )
        )
        return hand, True


_lock = threading.Lock()
_uploaded: dict[str, HandSpec] = {}


def _unpack_to(archive: bytes, sha: str, folder: Path) -> Path:
    """Unpack a stored archive (written by :func:`pack`, so its paths are safe) into ``folder`` atomically, checking
    its content hash; returns the hand file's path."""
    from sim.hands.loader import content_hash

    with zipfile.ZipFile(io.BytesIO(archive)) as z:
        files = {name: z.read(name) for name in z.namelist()}
    if content_hash(files) != sha:
        raise InvalidHandPackage(f"stored hand package {sha[:12]} does not match its content hash")
    if not folder.exists():
        folder.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{sha[:12]}.", dir=folder.parent))
        write_package(files, tmp)
        try:
            os.rename(tmp, folder)
        except OSError:  # another process won the race: its copy is the same bytes
            shutil.rmtree(tmp, ignore_errors=True)
    return folder.joinpath(*PurePosixPath(hand_file_of(files)).parts)


def job_hand(database: Database, name: str, cache_dir: Path | str) -> HandSpec:
    """The hand a job names: a built-in hand, or an uploaded one built from its database row (unpacked once per host
    into ``cache_dir/hands/<sha256>``, built once per process)."""
    from sim.hands import BUILT_IN_HAND_FILES, get_hand, load_hand_file

    if name in BUILT_IN_HAND_FILES:
        return get_hand(name)
    with database.session() as s:
        row = queries.get_hand(s, name)
        sha = None if row is None else s.scalar(sa.select(HandPackage.sha256).where(HandPackage.hand_id == row.id))
        if sha is None:
            raise UnknownHand(f"unknown hand {name!r}")
        with _lock:
            if sha in _uploaded:
                return _uploaded[sha]
        folder = Path(cache_dir) / "hands" / sha
        archive = b"" if folder.exists() else s.scalar(sa.select(HandPackage.archive).where(HandPackage.sha256 == sha))
    if archive:
        hand_file = _unpack_to(archive, sha, folder)
    else:
        hand_file = next(folder.rglob(f"*{HAND_FILE_SUFFIX}"))
    hand = load_hand_file(hand_file, source=f"sha256:{sha}")
    with _lock:
        _uploaded[sha] = hand
    return hand


def hand_rows(database: Database) -> list[dict[str, Any]]:
    """Every hand of the database for ``GET /v1/hands``: built-in ones described from their hand files (no
    geometry is built), uploaded ones from the summary stored with them."""
    from sim.hands import BUILT_IN_HAND_FILES
    from sim.hands.handfile import parse_hand_file

    out = []
    with database.session() as s:
        sha = {hand_id: digest for hand_id, digest in s.execute(sa.select(HandPackage.hand_id, HandPackage.sha256))}
        for h in queries.list_hands(s):
            row: dict[str, Any] = {"name": h.name, "version": h.version, "description": h.description}
            if h.name in BUILT_IN_HAND_FILES:
                hf = parse_hand_file(BUILT_IN_HAND_FILES[h.name].read_bytes(), BUILT_IN_HAND_FILES[h.name].name)
                dofs = {k: {"lower": p.lower, "upper": p.upper, "default": p.default, "unit": p.unit}
                        for k, p in hf.preshape.items()}  # fmt: skip
                row.update(
                    source="built-in", id=h.name, preshape_dofs=dofs, description=h.description or hf.description
                )
            else:
                spec = dict(h.spec or {})
                row.update(source="upload", id=f"sha256:{sha.get(h.id, '')}", preshape_dofs=spec.get("preshape_dofs"))
                row["details"] = {k: spec.get(k) for k in ("links", "finger_joints", "motors", "tcp_z_m", "palm_z_m")}
            row["joint_names"] = list(row["preshape_dofs"] or {}) or h.joint_names
            out.append(row)
    return out

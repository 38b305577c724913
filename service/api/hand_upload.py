"""Reading an uploaded hand package (``POST /v1/hands``) without trusting it.

The body is a zip archive (``application/zip``) or a multipart form whose file parts carry the package's relative
paths as their file names (a part may also be a zip). Limits hold while the bytes arrive: the body size is counted
by :class:`~service.api.upload_limit.UploadLimitMiddleware`, the multipart parser stops at ``max_files`` parts,
and a zip's members are counted before any is read and decompressed in chunks against the unpacked-size limit (a
zip bomb stops at the limit, whatever its headers claim). Paths must be relative and stay inside the package: no
absolute paths, drive letters, backslashes, ``..``, symbolic links or duplicates. Meshes pass the mesh upload's
byte checks (no XML DTDs/entities, no nested archives, declared face counts). Then the hand is built once in a
child process with memory and time limits (:func:`build_bounded`), so a hostile package cannot hurt the API
process, which also never loads dartpy itself.
"""

from __future__ import annotations

import io
import re
import stat
import zipfile
from dataclasses import dataclass
from pathlib import PurePosixPath
from typing import Any

from sim.errors import InvalidMesh
from worker.hands import InvalidHandPackage

from .bounded_child import ChildDied, ChildOutOfMemory, ChildRaised, ChildTimeout, run_bounded
from .mesh_parse import precheck

MESH_TYPES = {".stl": "stl", ".obj": "obj", ".ply": "ply", ".dae": "dae", ".off": "off", ".glb": "glb", ".gltf": "gltf"}
ALLOWED_SUFFIXES = (".urdf", ".toml", ".md", ".txt", *MESH_TYPES)
_CHUNK = 64 * 1024


class HandPackageTooLarge(InvalidHandPackage):
    """The package passes a size or file-count limit (HTTP 413)."""

    status, slug = 413, "hand-package-too-large"


@dataclass(frozen=True)
class HandLimits:
    """Limits of one hand package: files, unpacked bytes in all, faces per mesh; the builder child's memory and
    wall-clock time."""

    max_files: int = 200
    max_unpacked_bytes: int = 100 * 1024 * 1024
    max_faces: int = 200_000
    memory_bytes: int = 1024 * 1024 * 1024
    timeout_s: float = 60.0


def safe_path(name: str) -> str:
    """``name`` as a normalised relative POSIX path inside the package, or :class:`InvalidHandPackage`."""
    if not name or "\\" in name or "\x00" in name or re.match(r"^[A-Za-z]:", name):
        raise InvalidHandPackage(f"package path {name!r} is not a relative POSIX path")
    p = PurePosixPath(name)
    if p.is_absolute() or ".." in p.parts:
        raise InvalidHandPackage(f"package path {name!r} must be relative and stay inside the package (no '..')")
    parts = [x for x in p.parts if x not in ("", ".")]
    if not parts or len("/".join(parts)) > 255:
        raise InvalidHandPackage(f"package path {name!r} is empty or too long")
    return "/".join(parts)


class _Collector:
    """Files of the package as they are added, against the limits."""

    def __init__(self, limits: HandLimits) -> None:
        self.limits = limits
        self.files: dict[str, bytes] = {}
        self.total = 0

    def add(self, name: str, data: bytes) -> None:
        path = safe_path(name)
        if path in self.files:
            raise InvalidHandPackage(f"package path {path!r} appears twice")
        if len(self.files) >= self.limits.max_files:
            raise HandPackageTooLarge(f"more than {self.limits.max_files} files in the package")
        self._count(len(data))
        self.files[path] = data

    def _count(self, n: int) -> None:
        self.total += n
        if self.total > self.limits.max_unpacked_bytes:
            raise HandPackageTooLarge(f"the package unpacks to more than {self.limits.max_unpacked_bytes} bytes")

    def add_zip(self, data: bytes, label: str = "archive") -> None:
        try:
            z = zipfile.ZipFile(io.BytesIO(data))
        except (zipfile.BadZipFile, ValueError) as e:
            raise InvalidHandPackage(f"{label}: not a readable zip archive ({e})") from None
        with z:
            members = [m for m in z.infolist() if not m.is_dir()]
            if len(self.files) + len(members) > self.limits.max_files:
                raise HandPackageTooLarge(f"{label} holds {len(members)} files; at most {self.limits.max_files}")
            for m in members:
                mode = (m.external_attr >> 16) & 0xFFFF
                kind = stat.S_IFMT(mode)  # 0 when the archiver recorded no file type (Windows, Python's writestr)
                if kind not in (0, stat.S_IFREG):
                    raise InvalidHandPackage(f"{label}: {m.filename!r} is a link or special file")
                if m.flag_bits & 0x1:
                    raise InvalidHandPackage(f"{label}: {m.filename!r} is encrypted")
                path = safe_path(m.filename)
                buf = bytearray()
                try:
                    with z.open(m) as fh:
                        while chunk := fh.read(_CHUNK):
                            buf += chunk
                            self._count(len(chunk))
                except (zipfile.BadZipFile, NotImplementedError, OSError, EOFError) as e:
                    raise InvalidHandPackage(f"{label}: {m.filename!r} cannot be read ({e})") from None
                self.total -= len(buf)  # counted while streaming; add() counts it once more
                self.add(path, bytes(buf))


def from_zip(data: bytes, limits: HandLimits) -> dict[str, bytes]:
    """The package in a zip archive."""
    c = _Collector(limits)
    c.add_zip(data)
    return _checked(c.files, limits)


def from_parts(parts: list[tuple[str, bytes]], limits: HandLimits) -> dict[str, bytes]:
    """The package from multipart file parts ``(file name, bytes)``; a part that is a zip is unpacked in place."""
    c = _Collector(limits)
    for name, data in parts:
        if data[:4] == b"PK\x03\x04":
            c.add_zip(data, label=name or "archive")
        else:
            c.add(name, data)
    return _checked(c.files, limits)


def _checked(files: dict[str, bytes], limits: HandLimits) -> dict[str, bytes]:
    """Common root folder stripped (an archive of ``myhand/…``), suffixes allowed, meshes pre-checked."""
    if not files:
        raise InvalidHandPackage("the package is empty")
    firsts = {p.split("/", 1)[0] for p in files}
    if len(firsts) == 1 and all("/" in p for p in files):
        files = {p.split("/", 1)[1]: d for p, d in files.items()}
    for path, data in files.items():
        suffix = PurePosixPath(path).suffix.lower()
        if suffix not in ALLOWED_SUFFIXES and PurePosixPath(path).name.upper() not in ("LICENSE", "NOTICE"):
            raise InvalidHandPackage(f"{path}: file type {suffix or '(none)'} is not accepted ({ALLOWED_SUFFIXES})")
        if suffix in MESH_TYPES:
            try:
                precheck(data, MESH_TYPES[suffix], max_faces=limits.max_faces)
            except InvalidMesh as e:
                raise InvalidHandPackage(f"{path}: {e.message}") from None
    return files


def _build(files: dict[str, bytes]) -> tuple[str, Any]:
    """In the child: ``("ok", summary)`` of :func:`worker.hands.build_package`, or ``("invalid", message)``."""
    from worker.hands import build_package

    try:
        return ("ok", build_package(files))
    except InvalidHandPackage as e:
        return ("invalid", str(e))


def build_bounded(files: dict[str, bytes], limits: HandLimits) -> dict[str, Any]:
    """:func:`worker.hands.build_package` in a child process with ``limits``' memory and time; returns its summary."""
    try:
        kind, value = run_bounded(
            _build, (files,), memory_bytes=limits.memory_bytes, timeout_s=limits.timeout_s, name="graspset-hand-build"
        )
    except ChildTimeout:
        raise InvalidHandPackage(
            f"building the hand took longer than {limits.timeout_s:g} s; simplify its meshes"
        ) from None
    except ChildOutOfMemory:
        raise HandPackageTooLarge(f"building the hand needs more than {limits.memory_bytes >> 20} MiB") from None
    except ChildDied as e:
        raise HandPackageTooLarge(f"the hand builder died (exit code {e.exitcode}); simplify its meshes") from None
    except ChildRaised as e:
        raise InvalidHandPackage(f"the hand could not be built: {e.message}") from None
    if kind == "invalid":
        raise InvalidHandPackage(value)
    return value

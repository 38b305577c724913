"""The hand geometry people look at: each link's visual meshes decimated to a face budget, or its collision geometry
where the link has no visual meshes. Physics never uses these (the engine collides :attr:`LinkSpec.geoms`).

Frames and units: every mesh is in its link frame (metres), like :attr:`LinkSpec.visuals`; :func:`posed_link_meshes`
moves them by per-link poses (e.g. ``KinematicScene.link_poses()``, object mesh frame, or
``HandSpec.forward_kinematics``, hand frame).

Decimation is quadric edge collapse (trimesh's ``simplify_quadric_decimation``, the ``fast-simplification``
package). It runs once per link content: results are kept in this process (keyed by the SHA-256 of the link's visual
meshes and the budget) and on disk as ``<key>.npz`` (:func:`sim.cache.write_atomic`), so a freshly started worker
reads them back instead of decimating again.
"""

from __future__ import annotations

import logging
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import cast

import numpy as np
import trimesh

from .cache import content_key, write_atomic
from .hands.spec import HandSpec, LinkSpec
from .hulls import shape_dir

log = logging.getLogger(__name__)

#: Faces per link in drawings. Measured on the built-in hands (benchmarks/visual_meshes.py): the two palms (Barrett
#: 8.6k faces, Robotiq 2F-85 base 34k) keep every feature within ~1 mm (99th percentile of sampled surface
#: distances) at 3000 faces, while at 2000 the simplifier stalls above the target or drops features by 5–10 mm; the
#: finger links are within 0.2 mm at 1500 or already below the budget. A whole hand stays under ~19k faces.
DRAWING_FACE_BUDGET = 3000
#: Edge-collapse aggressiveness tried in turn (fast-simplification: 0 slow and faithful … 10 fast and coarse); a later
#: one only runs when the earlier one stalled above the budget.
AGGRESSIONS = (5, 7, 9)
#: Decimation runs in millimetres: the simplifier's error thresholds are absolute, and in metres they stop it early.
_WORK_SCALE = 1000.0
_FORMAT = b"graspset-visual-mesh-v1"


@dataclass(frozen=True, eq=False)
class DrawingMesh:
    """One link's drawing geometry in its link frame: ``vertices`` (m) and ``faces`` (read-only arrays); ``source``
    is ``"visual"`` (the link's visual meshes, decimated if they had more than the budget) or ``"collision"``."""

    vertices: np.ndarray
    faces: np.ndarray
    source: str

    def posed(self, T: np.ndarray) -> trimesh.Trimesh:
        """A new trimesh of this geometry moved by the 4×4 ``T`` (link frame → the caller's frame)."""
        return trimesh.Trimesh(trimesh.transform_points(self.vertices, T), self.faces.copy(), process=False)


_lock = threading.Lock()
_memory: dict[str, DrawingMesh | None] = {}  # None: the link's visual meshes do not decimate below the budget


def decimate(mesh: trimesh.Trimesh, max_faces: int) -> trimesh.Trimesh | None:
    """``mesh`` with at most ``max_faces`` faces (same frame and units): itself if already small enough, else its
    quadric decimation; None if the simplifier cannot get below ``max_faces`` at any of :data:`AGGRESSIONS`.

    Duplicate vertices are merged first: STL files store every triangle separately, and the simplifier treats each
    unmerged triangle as a part of its own that it may drop whole (measured: the Robotiq base lost 25 mm of
    features at 3000 faces unmerged, 1.3 mm merged).
    """
    if len(mesh.faces) <= max_faces:
        return mesh.copy()
    centre = mesh.bounds.mean(axis=0)
    work = trimesh.Trimesh((np.asarray(mesh.vertices) - centre) * _WORK_SCALE, np.asarray(mesh.faces), process=True)
    for aggression in AGGRESSIONS:
        out = work
        for _ in range(3):  # a pass may stop above the target; a second one from its result often gets there
            n_before = len(out.faces)
            out = out.simplify_quadric_decimation(face_count=max_faces, aggression=aggression)
            if len(out.faces) <= max_faces or len(out.faces) >= n_before:
                break
        if 0 < len(out.faces) <= max_faces:
            return trimesh.Trimesh(
                np.asarray(out.vertices) / _WORK_SCALE + centre, np.asarray(out.faces), process=False
            )
    return None


def _concatenated(meshes: list[trimesh.Trimesh]) -> trimesh.Trimesh:
    return cast(trimesh.Trimesh, trimesh.util.concatenate(meshes)) if len(meshes) > 1 else meshes[0]


def _collision(link: LinkSpec) -> DrawingMesh | None:
    parts = [g.mesh() for g in link.geoms]
    if not parts:
        return None
    m = _concatenated(parts)
    return _frozen(np.asarray(m.vertices, float), np.asarray(m.faces, np.int64), "collision")


def _frozen(vertices: np.ndarray, faces: np.ndarray, source: str) -> DrawingMesh:
    vertices, faces = np.array(vertices, np.float64), np.array(faces, np.int64)
    vertices.setflags(write=False)
    faces.setflags(write=False)
    return DrawingMesh(vertices, faces, source)


def visual_key(link: LinkSpec, max_faces: int) -> str:
    """The cache key of ``link``'s decimated visual meshes: SHA-256 of their vertices, faces, link-frame poses,
    ``max_faces`` and the decimation's settings."""
    parts = [_FORMAT, np.array([max_faces, *AGGRESSIONS, _WORK_SCALE], np.float64).tobytes()]
    for g in link.visuals:
        parts += [
            np.ascontiguousarray(g.vertices, np.float64).tobytes(),
            np.ascontiguousarray(g.faces, np.int64).tobytes(),
            np.ascontiguousarray(g.T_link_geom, np.float64).tobytes(),
        ]
    return content_key(*parts)


def _visual(link: LinkSpec, max_faces: int, cache_dir: Path) -> DrawingMesh | None:
    """The decimated visual meshes of ``link`` (memory, then disk, then computed); None if they cannot be brought
    under the budget."""
    key = visual_key(link, max_faces)
    with _lock:
        if key in _memory:
            return _memory[key]
    dm: DrawingMesh | None
    path = cache_dir / f"{key}.npz"
    try:
        with np.load(path) as data:
            dm = _frozen(data["vertices"], data["faces"], "visual")
    except (OSError, KeyError, ValueError):
        full = _concatenated([g.mesh() for g in link.visuals])
        small = decimate(full, max_faces)
        if small is None:
            log.warning(
                "link %s: visual meshes (%d faces) do not decimate below %d", link.name, len(full.faces), max_faces
            )
            dm = None
        else:
            dm = _frozen(small.vertices, small.faces, "visual")
            vertices, faces = dm.vertices, dm.faces
            try:
                write_atomic(path, lambda fh: np.savez(fh, vertices=vertices, faces=faces))
            except OSError:
                pass  # a read-only cache dir only costs the recomputation in the next process
    with _lock:
        _memory[key] = dm
    return dm


def default_cache_dir() -> Path:
    """Where decimated meshes are stored: ``visual-meshes`` in the per-user shape cache (:func:`sim.hulls.shape_dir`,
    beside the reduced hulls)."""
    return shape_dir() / "visual-meshes"


def link_drawing_meshes(
    hand: HandSpec, max_faces: int = DRAWING_FACE_BUDGET, cache_dir: Path | str | None = None
) -> dict[str, DrawingMesh]:
    """Every link's drawing geometry in its link frame, by link name in hand order: its visual meshes decimated to
    ``max_faces`` faces, or its collision geometry if it has no visual meshes (or they do not decimate that far).
    Links with neither are left out. ``cache_dir`` (default :func:`default_cache_dir`) holds the decimated meshes."""
    directory = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    out: dict[str, DrawingMesh] = {}
    for link in hand.links:
        dm = _visual(link, max_faces, directory) if link.visuals else None
        dm = dm or _collision(link)
        if dm is not None:
            out[link.name] = dm
    return out


def posed_link_meshes(
    drawing: dict[str, DrawingMesh], poses: dict[str, np.ndarray]
) -> list[tuple[str, trimesh.Trimesh]]:
    """``(link, mesh)`` for every link of ``drawing``, each moved by its pose in ``poses`` (link frame → caller's
    frame), in ``drawing``'s order."""
    return [(name, dm.posed(np.asarray(poses[name], float))) for name, dm in drawing.items()]


def clear_memory_cache() -> None:
    """Forget the decimated meshes kept in this process (the disk cache stays)."""
    with _lock:
        _memory.clear()

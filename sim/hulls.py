"""Convex-hull geometry shared by the engine seam and the hand descriptions (pure numpy/trimesh, no dartpy).

All coordinates are metres in whatever frame the caller's points are in. Reduced hulls are cached on disk in the
shape directory (:func:`shape_dir`) keyed by their exact input, so a freshly forked worker does not recompute them.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np
import trimesh

from .cache import content_key, write_atomic


def shape_dir() -> Path:
    """The per-user cache directory for collision shapes and reduced hulls (under the system temp dir)."""
    d = Path(tempfile.gettempdir()) / f"graspset-dart-shapes-{os.getuid()}"
    d.mkdir(parents=True, exist_ok=True)
    return d


def reduce_hull(points: np.ndarray, tol_m: float, max_vertices: int = 256) -> trimesh.Trimesh:
    """A convex hull through a subset of ``points`` that every point lies within ``tol_m`` of (or that has
    ``max_vertices`` vertices): greedy — start from the extreme points, add the point farthest outside the current
    hull until none is farther than ``tol_m``. Fewer hull vertices mean fewer contacts for the LCP.

    Results are kept on disk beside the shape files, keyed by the exact input: a worker process forked per chunk
    would otherwise spend ~0.5 s re-reducing a decomposed object's pieces before its first trial. Every caller gets
    the hull rebuilt from the stored arrays, so a computed and a loaded hull are the same bits.
    """
    pts = np.ascontiguousarray(points, dtype=np.float64)
    key = content_key(pts.tobytes(), np.array([tol_m, max_vertices], dtype=np.float64).tobytes())
    path = shape_dir() / "hulls" / f"{key}.npz"
    try:
        with np.load(path) as data:
            return trimesh.Trimesh(vertices=data["vertices"], faces=data["faces"], process=False)
    except (OSError, KeyError, ValueError):
        pass
    with np.errstate(invalid="ignore", divide="ignore"):  # flat seed hulls have zero volume
        hull = _reduce_hull(pts, tol_m, max_vertices)
    vertices, faces = np.asarray(hull.vertices, np.float64), np.asarray(hull.faces, np.int64)
    try:
        write_atomic(path, lambda fh: np.savez(fh, vertices=vertices, faces=faces))
    except OSError:
        pass  # a read-only temp dir only costs the recomputation
    return trimesh.Trimesh(vertices=vertices, faces=faces, process=False)


def _reduce_hull(points: np.ndarray, tol_m: float, max_vertices: int) -> trimesh.Trimesh:
    v = np.unique(np.asarray(points, float), axis=0)
    full = trimesh.convex.convex_hull(v)
    v = np.asarray(full.vertices)
    if len(v) <= 8:
        return full
    chosen = {int(np.argmin(v[:, k])) for k in range(3)} | {int(np.argmax(v[:, k])) for k in range(3)}
    c = v.mean(axis=0)
    chosen.add(int(np.argmax(np.linalg.norm(v - c, axis=1))))
    while len(chosen) < min(max_vertices, len(v)):
        try:
            hull = trimesh.convex.convex_hull(v[sorted(chosen)])
        except Exception:  # degenerate (flat) seed set: add the farthest point from the seed centroid
            rest = [i for i in range(len(v)) if i not in chosen]
            chosen.add(rest[int(np.argmax(np.linalg.norm(v[rest] - v[sorted(chosen)].mean(0), axis=1)))])
            continue
        n = hull.face_normals
        d = np.einsum("ij,ij->i", n, hull.triangles[:, 0, :])
        outside = (v @ n.T - d).max(axis=1)
        i = int(np.argmax(outside))
        if outside[i] <= tol_m:
            return hull
        chosen.add(i)
    return trimesh.convex.convex_hull(v[sorted(chosen)])


def support_hull(mesh: trimesh.Trimesh, tol_m: float) -> trimesh.Trimesh:
    """The object's geometry for the table: its convex hull reduced to within ``tol_m`` (:func:`reduce_hull`).
    Contact of a rigid body with a plane only ever involves its convex hull."""
    return reduce_hull(mesh.convex_hull.vertices, tol_m)

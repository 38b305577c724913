"""Measure A: the Ferrari–Canny ε quality of a set of contacts (seed Section III-B; Ferrari & Canny, ICRA 1992).

ε is the radius of the largest ball centred at the origin of wrench space that fits inside the convex hull of the
*unit* contact wrenches. Conventions (all in the object mesh frame, SI):

- Each contact's Coulomb friction cone is linearised into ``n_edges`` edge forces. Every edge force has a unit
  normal component pushing *into* the object (``-normal``, since :class:`sim.contact.Contact` normals point out of
  the object) plus a tangential part of length ``mu``. This is the "sum of normal forces ≤ 1" (L1) grasp wrench
  space of Ferrari & Canny, as GraspIt! (Miller & Allen 2004) builds it.
- The torque of each edge force is taken about the object's centre of mass ``center`` and divided by a
  characteristic length ``char_length`` (m), so forces (N) and torques (N·m) share one unit. The default length,
  :func:`characteristic_length`, is the largest distance from the centre of mass to a mesh vertex: GraspIt!'s
  ``maxRadius`` torque scaling (Miller & Allen 2004, Section "Grasp quality"). With it, ε is dimensionless and
  does not change when the object is scaled uniformly.
- The hull is computed by scipy's Qhull. A hull that is not full-dimensional (rank < 6: too few contacts, all
  contacts on one line, frictionless pairs …) or that does not contain the origin (no force closure) gives 0.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from .contact import Contact

#: Default number of friction-cone edges (OpenRAVE's grasper and GraspIt! both use 8).
DEFAULT_CONE_EDGES = 8
#: Singular values below this fraction of the largest are treated as a missing wrench direction.
RANK_TOL = 1e-9
#: ε below this (dimensionless) is reported as 0: the origin is on the hull boundary up to Qhull's joggle.
EPS_ZERO_TOL = 1e-9
#: Qhull options. "QJ" joggles the input by ~1e-11 relative instead of merging the many coplanar facets that
#: structured contact sets (box corners × cone edges) produce; it is ~2× faster here and changes ε by < 1e-9.
QHULL_OPTIONS = "QJ"
#: Contacts closer than this (m) with normals within ~8° are one contact: collision engines report the same
#: touching point several times (ODE gave 6 copies of 2 points per Barrett link), and every copy costs Qhull time.
MERGE_DISTANCE_M = 5e-4
MERGE_NORMAL_COS = 0.99


#: Contacts kept per hand link (farthest-point subset). The wrench of a point contact is linear in its position,
#: so a flat patch with one normal is represented exactly by its corners; 4 matches a box-on-face patch. On curved
#: patches this is an approximation: on sampled cylinder/mug grasps it changed no ε by more than 1e-3 relative and
#: halved the Qhull time (benchmarks/static_speed.py); 3 per link changed ε by up to 0.8 %.
MAX_CONTACTS_PER_LINK = 4


def farthest_point_subset(points: np.ndarray, k: int) -> list[int]:
    """Indices of ``k`` of ``points`` (N×3) chosen greedily far apart, starting from the one farthest from their
    mean."""
    P = np.asarray(points, dtype=float).reshape(-1, 3)
    if len(P) <= k:
        return list(range(len(P)))
    idx = [int(np.argmax(np.linalg.norm(P - P.mean(axis=0), axis=1)))]
    d = np.linalg.norm(P - P[idx[0]], axis=1)
    while len(idx) < k:
        j = int(np.argmax(d))
        idx.append(j)
        d = np.minimum(d, np.linalg.norm(P - P[j], axis=1))
    return idx


def merge_duplicate_contacts(
    points: np.ndarray, normals: np.ndarray, distance_m: float = MERGE_DISTANCE_M, normal_cos: float = MERGE_NORMAL_COS
) -> tuple[np.ndarray, np.ndarray]:
    """Drop contacts that repeat an earlier one (within ``distance_m`` and with a near-parallel normal)."""
    P = np.asarray(points, dtype=float).reshape(-1, 3)
    N = np.asarray(normals, dtype=float).reshape(-1, 3)
    keep: list[int] = []
    for i in range(len(P)):
        if not any(
            np.linalg.norm(P[i] - P[k]) < distance_m
            and float(N[i] @ N[k]) > normal_cos * np.linalg.norm(N[i]) * np.linalg.norm(N[k])
            for k in keep
        ):
            keep.append(i)
    return P[keep], N[keep]


def characteristic_length(vertices: np.ndarray, center: np.ndarray) -> float:
    """Largest distance (m) from ``center`` (the COM, object mesh frame) to any of ``vertices`` (N×3, m).

    This is GraspIt!'s ``maxRadius`` (Miller & Allen 2004), used to divide torques in the wrench space.
    """
    v = np.asarray(vertices, dtype=float).reshape(-1, 3)
    if len(v) == 0:
        raise ValueError("characteristic_length needs at least one vertex")
    return float(np.max(np.linalg.norm(v - np.asarray(center, float), axis=1)))


def _tangent_basis(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors orthogonal to unit ``n`` and to each other (deterministic choice)."""
    helper = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    t1 = np.cross(n, helper)
    t1 /= np.linalg.norm(t1)
    t2 = np.cross(n, t1)
    return t1, t2


def contact_wrenches(
    points: np.ndarray,
    normals: np.ndarray,
    mu: float,
    char_length: float,
    center: np.ndarray | None = None,
    n_edges: int = DEFAULT_CONE_EDGES,
) -> np.ndarray:
    """The unit primitive wrenches (M×6: force N, torque/char_length N) of point contacts with friction.

    ``points`` (K×3, m) and ``normals`` (K×3, pointing out of the object) are in the object mesh frame; ``center``
    (the COM, default the origin) is the torque reference. With ``mu == 0`` each contact gives one wrench (the
    pure normal force); otherwise ``n_edges`` wrenches, one per edge of the linearised friction cone.
    """
    if char_length <= 0 or not np.isfinite(char_length):
        raise ValueError(f"char_length must be a positive length in metres, got {char_length!r}")
    if mu < 0:
        raise ValueError(f"friction coefficient must be >= 0, got {mu!r}")
    if n_edges < 3:
        raise ValueError(f"a friction cone needs at least 3 edges, got {n_edges}")
    P = np.asarray(points, dtype=float).reshape(-1, 3)
    N = np.asarray(normals, dtype=float).reshape(-1, 3)
    c = np.zeros(3) if center is None else np.asarray(center, dtype=float)
    if len(P) == 0:
        return np.zeros((0, 6))
    norms = np.linalg.norm(N, axis=1, keepdims=True)
    if np.any(norms < 1e-12):
        raise ValueError("contact normal of zero length")
    N = N / norms
    angles = 2.0 * np.pi * np.arange(n_edges) / n_edges
    forces, arms = [], []
    for p, n in zip(P, N):
        inward = -n
        if mu == 0:
            forces.append(inward[None, :])
        else:
            t1, t2 = _tangent_basis(n)
            forces.append(inward[None, :] + mu * (np.cos(angles)[:, None] * t1 + np.sin(angles)[:, None] * t2))
        arms.append(np.repeat((p - c)[None, :], len(forces[-1]), axis=0))
    F = np.concatenate(forces)
    R = np.concatenate(arms)
    return np.hstack([F, np.cross(R, F) / char_length])


def epsilon_from_wrenches(W: np.ndarray) -> float:
    """ε of a wrench set W (M×6): distance from the origin to the nearest facet of conv(W), 0 without closure."""
    W = np.asarray(W, dtype=float)
    if W.ndim != 2 or W.shape[1] != 6 or len(W) < 7 or not np.all(np.isfinite(W)):
        return 0.0
    s = np.linalg.svd(W, compute_uv=False)
    if s[0] == 0 or s[-1] < RANK_TOL * s[0]:
        return 0.0
    # A 6-D hull needs affinely independent points; rank(W) = 6 with the origin inside implies that, and if the
    # origin is outside the hull the result is 0 anyway, so Qhull errors (flat hulls) mean no force closure.
    try:
        hull = ConvexHull(W, qhull_options=QHULL_OPTIONS)
    except (QhullError, ValueError):
        return 0.0
    # Qhull facets: normal·x + offset ≤ 0 inside, unit normals, so the origin's distance to facet i is -offset_i.
    distances = -hull.equations[:, -1]
    eps = float(np.min(distances))
    return eps if eps > EPS_ZERO_TOL else 0.0


def ferrari_canny(
    contacts: Sequence[Contact],
    mu: float,
    char_length: float,
    n_edges: int = DEFAULT_CONE_EDGES,
    *,
    center: np.ndarray | None = None,
    other: str | None = "object",
    max_per_link: int | None = MAX_CONTACTS_PER_LINK,
) -> float:
    """Measure A (dimensionless): Ferrari–Canny ε of ``contacts`` on the object.

    ``mu`` is the hand–object Coulomb coefficient, ``char_length`` (m) the torque scale (see
    :func:`characteristic_length`), ``center`` the COM in the object mesh frame (default the origin). Only
    contacts whose ``other`` equals ``other`` count (hand–table contacts do not hold the object); pass
    ``other=None`` to use every contact. Returns 0 for fewer than two contacts, degenerate hulls and grasps
    without force closure. Per link, repeated contacts are merged (:func:`merge_duplicate_contacts`) and at most
    ``max_per_link`` far-apart ones are kept (None: all; see :data:`MAX_CONTACTS_PER_LINK`).
    """
    used = [c for c in contacts if other is None or c.other == other]
    if len(used) < 2:
        return 0.0
    by_link: dict[str, list[Contact]] = {}
    for c in used:
        by_link.setdefault(c.link, []).append(c)
    points, normals = [], []
    for link_contacts in by_link.values():
        p, n = merge_duplicate_contacts(
            np.array([c.point for c in link_contacts], dtype=float),
            np.array([c.normal for c in link_contacts], dtype=float),
        )
        if max_per_link is not None:
            keep = farthest_point_subset(p, max_per_link)
            p, n = p[keep], n[keep]
        points.append(p)
        normals.append(n)
    P, N = np.concatenate(points), np.concatenate(normals)
    return epsilon_from_wrenches(contact_wrenches(P, N, mu, char_length, center=center, n_edges=n_edges))

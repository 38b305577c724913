"""Known answers for Measure A (Ferrari–Canny ε): analytic grasps and an independent check by LP + facet enumeration.

The independent reference never calls Qhull: it enumerates every 6-subset of the wrenches, keeps the hyperplanes
a·w = 1 that support all wrenches (the facets, when the origin is inside), takes the nearest one (ε = 1/|a|), and
confirms with scipy's linprog that the ray from the origin along that facet's normal leaves the hull exactly at ε
and that no other probed direction leaves it earlier.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from scipy.optimize import linprog
from scipy.spatial.transform import Rotation

from sim.contact import Contact
from sim.wrench import characteristic_length, contact_wrenches, epsilon_from_wrenches, ferrari_canny


def _contacts(points, normals, other="object"):
    return [
        Contact(link=f"l{i}", other=other, point=np.asarray(p, float), normal=np.asarray(n, float))
        for i, (p, n) in enumerate(zip(points, normals))
    ]


def _ray_lp(W: np.ndarray, d: np.ndarray) -> float:
    """max t such that t·d lies in conv(W), by linprog (variables λ_1..λ_M, t)."""
    M = len(W)
    c = np.zeros(M + 1)
    c[-1] = -1.0
    A_eq = np.zeros((7, M + 1))
    A_eq[:6, :M] = W.T
    A_eq[:6, -1] = -d
    A_eq[6, :M] = 1.0
    b_eq = np.zeros(7)
    b_eq[6] = 1.0
    res = linprog(c, A_eq=A_eq, b_eq=b_eq, bounds=[(0, None)] * M + [(None, None)], method="highs")
    assert res.status == 0, res.message
    return float(res.x[-1])


def _enumerated_inradius(W: np.ndarray) -> tuple[float, np.ndarray]:
    """(ε, unit normal of the nearest facet) by brute-force facet enumeration; assumes the origin is inside."""
    best, best_n = np.inf, None
    combos = np.array(list(itertools.combinations(range(len(W)), 6)))
    for chunk in np.array_split(combos, max(1, len(combos) // 20000)):
        A = W[chunk]  # (k, 6, 6)
        ok = np.abs(np.linalg.det(A)) > 1e-12
        a = np.linalg.solve(A[ok], np.ones((ok.sum(), 6, 1)))[..., 0]  # a·w = 1 through the 6 wrenches
        supporting = np.all(W @ a.T <= 1 + 1e-9, axis=0)
        if not supporting.any():
            continue
        a = a[supporting]
        norms = np.linalg.norm(a, axis=1)
        i = np.argmax(norms)
        if 1.0 / norms[i] < best:
            best, best_n = 1.0 / norms[i], a[i] / norms[i]
    return best, best_n


def _check_independent(W: np.ndarray, eps: float, rng: np.random.Generator) -> None:
    ref, n = _enumerated_inradius(W)
    assert eps == pytest.approx(ref, rel=1e-6)
    assert _ray_lp(W, n) == pytest.approx(eps, rel=1e-6)
    for d in rng.normal(size=(40, 6)):
        assert _ray_lp(W, d / np.linalg.norm(d)) >= eps * (1 - 1e-6)


def test_cube_twelve_frictionless_contacts_analytic():
    # Two contacts per face of a cube (half size a), offset ±c so each face pair adds (±1, ±c/L) in one
    # force/torque plane: the wrench hull is the free sum of three rectangles [±1]×[±k], whose inradius is
    # min(1, k)/√3 (minimise max_j |a_j| + k|b_j| over the unit sphere).
    a, c, L = 0.05, 0.02, 0.05
    pts, nrm = _cube_contacts(a, c)
    eps = ferrari_canny(_contacts(pts, nrm), mu=0.0, char_length=L)
    assert eps == pytest.approx((c / L) / np.sqrt(3), rel=1e-6)
    W = contact_wrenches(np.array(pts), np.array(nrm), 0.0, L)
    _check_independent(W, eps, np.random.default_rng(0))


def test_two_antipodal_contacts_give_zero():
    pts = [[0.05, 0, 0], [-0.05, 0, 0]]
    nrm = [[1, 0, 0], [-1, 0, 0]]
    assert ferrari_canny(_contacts(pts, nrm), mu=0.0, char_length=0.05) == 0.0
    # With friction the torque about the contact line is still unresisted.
    assert ferrari_canny(_contacts(pts, nrm), mu=0.5, char_length=0.05) == 0.0


def test_one_sided_contacts_have_no_force_closure():
    # Three contacts all pushing down on the top face: the object can always be lifted off.
    pts = [[0.01, 0, 0.05], [-0.01, 0.01, 0.05], [0, -0.01, 0.05]]
    nrm = [[0, 0, 1]] * 3
    assert ferrari_canny(_contacts(pts, nrm), mu=0.5, char_length=0.05) == 0.0


def test_empty_and_table_contacts_are_ignored():
    assert ferrari_canny([], mu=0.5, char_length=0.1) == 0.0
    pts = [[0.05, 0, 0], [-0.05, 0, 0]]
    nrm = [[1, 0, 0], [-1, 0, 0]]
    assert ferrari_canny(_contacts(pts, nrm, other="table"), mu=0.5, char_length=0.05) == 0.0


def _sphere_grasp(k: int, R: float, tilt: float):
    """k contacts spread evenly on a circle of the sphere of radius R at polar angle π/2 ± tilt (alternating)."""
    pts = []
    for i in range(k):
        phi = 2 * np.pi * i / k
        theta = np.pi / 2 + (tilt if i % 2 == 0 else -tilt)
        pts.append(R * np.array([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)]))
    pts = np.array(pts)
    return pts, pts / R


@pytest.mark.parametrize("k,mu,n_edges", [(3, 0.5, 8), (4, 0.5, 6), (3, 0.3, 8)])
def test_symmetric_sphere_grasps_match_independent_lp(k, mu, n_edges):
    R = 0.04
    pts, nrm = _sphere_grasp(k, R, tilt=0.0 if k == 3 else 0.3)
    eps = ferrari_canny(_contacts(pts, nrm), mu=mu, char_length=R, n_edges=n_edges)
    assert eps > 0
    _check_independent(contact_wrenches(pts, nrm, mu, R, n_edges=n_edges), eps, np.random.default_rng(k))


def test_four_contact_box_grasp_matches_independent_lp():
    # Two fingers on +x, two on −x, offset in y and z, COM off the origin.
    hx = 0.025
    pts = np.array([[hx, 0.02, 0.03], [hx, -0.02, -0.01], [-hx, 0.0, 0.02], [-hx, 0.01, -0.03]])
    nrm = np.array([[1, 0, 0], [1, 0, 0], [-1, 0, 0], [-1, 0, 0]], float)
    com = np.array([0.0, 0.0, 0.005])
    box = np.array(list(itertools.product([-hx, hx], [-0.045, 0.045], [-0.07, 0.07])))
    L = characteristic_length(box, com)
    eps = ferrari_canny(_contacts(pts, nrm), mu=0.5, char_length=L, n_edges=6, center=com)
    assert eps > 0
    _check_independent(contact_wrenches(pts, nrm, 0.5, L, center=com, n_edges=6), eps, np.random.default_rng(7))


def _cube_contacts(a=0.05, c=0.02):
    pts, nrm = [], []
    for axis, off_axis in ((0, 2), (1, 0), (2, 1)):
        for sign in (1.0, -1.0):
            for s in (1.0, -1.0):
                p = np.zeros(3)
                p[axis] = sign * a
                p[off_axis] = s * c
                n = np.zeros(3)
                n[axis] = sign
                pts.append(p)
                nrm.append(n)
    return np.array(pts), np.array(nrm)


def test_invariant_under_rotation_and_uniform_scaling():
    # Frictionless: the wrench set itself rotates, so ε is exactly invariant.
    pts, nrm = _cube_contacts()
    base = ferrari_canny(_contacts(pts, nrm), mu=0.0, char_length=0.05)
    R = Rotation.from_rotvec([0.3, -0.7, 1.1]).as_matrix()
    assert ferrari_canny(_contacts(pts @ R.T, nrm @ R.T), mu=0.0, char_length=0.05) == pytest.approx(base, rel=1e-9)
    # With friction the cone edges' orientation depends on the frame; an 8-edge pyramid is within cos(π/8) of
    # the round cone, so a rotated grasp may differ by less than ~8 %, and scaling is exact.
    pts, nrm = _sphere_grasp(3, 0.04, 0.0)
    base = ferrari_canny(_contacts(pts, nrm), mu=0.5, char_length=0.04)
    rotated = ferrari_canny(_contacts(pts @ R.T, nrm @ R.T), mu=0.5, char_length=0.04)
    scaled = ferrari_canny(_contacts(3.0 * pts, nrm), mu=0.5, char_length=0.12)
    assert rotated == pytest.approx(base, rel=1 - np.cos(np.pi / 8))
    assert scaled == pytest.approx(base, rel=1e-9)


def test_more_friction_never_lowers_epsilon():
    pts, nrm = _sphere_grasp(3, 0.04, 0.0)
    values = [ferrari_canny(_contacts(pts, nrm), mu=mu, char_length=0.04) for mu in (0.1, 0.3, 0.5, 0.8)]
    assert all(b >= a for a, b in zip(values, values[1:]))


def test_degenerate_wrench_sets():
    assert epsilon_from_wrenches(np.zeros((10, 6))) == 0.0
    assert epsilon_from_wrenches(np.eye(6)) == 0.0  # 6 points cannot enclose the origin
    W = np.vstack([np.eye(6), -np.eye(6)])
    assert epsilon_from_wrenches(W) == pytest.approx(1 / np.sqrt(6), rel=1e-9)  # cross-polytope
    W[:, 5] = 0.0  # flat: rank 5
    assert epsilon_from_wrenches(W) == 0.0


def test_characteristic_length_and_argument_checks():
    assert characteristic_length(np.array([[1.0, 0, 0], [0, 2.0, 0]]), np.zeros(3)) == pytest.approx(2.0)
    with pytest.raises(ValueError):
        contact_wrenches(np.zeros((1, 3)), np.array([[0, 0, 1.0]]), 0.5, 0.0)
    with pytest.raises(ValueError):
        contact_wrenches(np.zeros((1, 3)), np.array([[0, 0, 1.0]]), -0.1, 1.0)


def test_per_link_cap_keeps_a_flat_patch_exact():
    # One jaw pad touching a face with 9 contacts on a 3×3 grid, the other with its 4 corners: capping the 3×3 pad
    # at its 4 farthest points keeps the corners, so ε is unchanged (wrenches are linear in the contact point).
    grid = [(0.025, y, z) for y in (-0.01, 0.0, 0.01) for z in (-0.01, 0.0, 0.01)]
    corners = [(-0.025, y, z) for y in (-0.01, 0.01) for z in (-0.01, 0.01)]
    contacts = [Contact("left", "object", np.array(p), np.array([1.0, 0, 0])) for p in grid] + [
        Contact("right", "object", np.array(p), np.array([-1.0, 0, 0])) for p in corners
    ]
    full = ferrari_canny(contacts, mu=0.5, char_length=0.05, max_per_link=None)
    capped = ferrari_canny(contacts, mu=0.5, char_length=0.05)
    assert full > 0 and capped == pytest.approx(full, rel=1e-9)
    assert ferrari_canny(contacts, mu=0.5, char_length=0.05, max_per_link=1) == 0.0  # two points: no closure

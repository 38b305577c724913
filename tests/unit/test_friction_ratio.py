"""The friction-cone helpers of sim/engine.py against analytic answers: DART's tangent basis as
``ContactConstraint::getTangentBasisMatrixODE`` builds it (t2 = unit(n × Z), falling back to n × X, then n × Y;
t1 = n × t2), and the pyramid's capacity ratio max(|u·t1|, |u·t2|): 1 along an edge, 1/√2 on a diagonal."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.engine import dart_tangent_basis, pyramid_capacity_ratio


def test_a_horizontal_contact_has_world_x_and_y_as_its_edges():
    t1, t2 = dart_tangent_basis((0.0, 0.0, 1.0))  # n × Z vanishes: t2 = n × X = +Y, t1 = n × t2 = −X
    assert t2 == pytest.approx((0.0, 1.0, 0.0))
    assert t1 == pytest.approx((-1.0, 0.0, 0.0))


def test_a_tilted_contact_has_its_second_edge_horizontal_and_the_basis_orthonormal():
    n = np.array([0.3, -0.4, 0.5])
    n /= np.linalg.norm(n)
    t1, t2 = (np.array(t) for t in dart_tangent_basis(tuple(n)))
    assert t2 == pytest.approx(np.cross(n, [0, 0, 1]) / np.linalg.norm(np.cross(n, [0, 0, 1])))
    assert t2[2] == 0.0
    assert t1 == pytest.approx(np.cross(n, t2))
    for a, b in ((n, t1), (n, t2), (t1, t2)):
        assert float(a @ b) == pytest.approx(0.0, abs=1e-15)
    assert np.linalg.norm(t1) == pytest.approx(1.0) and np.linalg.norm(t2) == pytest.approx(1.0)


@pytest.mark.parametrize(
    ("angle_deg", "ratio"),
    [(0.0, 1.0), (45.0, math.sqrt(0.5)), (30.0, math.cos(math.radians(30.0))), (90.0, 1.0), (135.0, math.sqrt(0.5))],
)
def test_the_capacity_ratio_on_the_table_is_the_larger_edge_cosine(angle_deg, ratio):
    a = math.radians(angle_deg)
    fn, ft = 2.0, 1.5
    r, mag = pyramid_capacity_ratio((0.0, 0.0, 1.0), (ft * math.cos(a), ft * math.sin(a), fn))
    assert r == pytest.approx(ratio)
    assert mag == pytest.approx(ft)  # the normal part does not count


def test_a_purely_normal_force_has_no_direction_and_ratio_one():
    assert pyramid_capacity_ratio((0.0, 0.0, 1.0), (0.0, 0.0, 3.0)) == (1.0, 0.0)

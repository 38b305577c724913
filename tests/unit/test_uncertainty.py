"""sim.uncertainty: half-normal magnitudes with the seed's expectations, uniform directions, rotation about the COM."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats
from scipy.spatial.transform import Rotation

from sim.errors import InvalidSettings
from sim.geometry import check_rigid
from sim.uncertainty import half_normal_sigma, perturbation_matrix, sample_error, sample_perturbation


def _draw(n: int, seed: int, e_p: float, e_r: float) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    pairs = [sample_error(rng, e_p, e_r) for _ in range(n)]
    return np.array([p for p, _ in pairs]), np.array([r for _, r in pairs])


def test_sigma_of_the_half_normal():
    assert half_normal_sigma(1.0) == pytest.approx(math.sqrt(math.pi / 2))
    # E|x| for x ~ N(0, σ²) is σ·sqrt(2/π): the inverse relation, checked against scipy's half-normal mean.
    assert stats.halfnorm(scale=half_normal_sigma(0.005)).mean() == pytest.approx(0.005)


def test_magnitudes_have_the_requested_expectations_and_are_half_normal():
    e_p, e_r = 0.005, math.radians(5)
    dp, dr = _draw(20000, 1, e_p, e_r)
    mp, mr = np.linalg.norm(dp, axis=1), np.linalg.norm(dr, axis=1)
    # SE of the mean is 0.755·e/sqrt(20000) ≈ 0.5 % of e; allow 2 % (a per-axis N(0, σ²) error would give 2·e).
    assert mp.mean() == pytest.approx(e_p, rel=0.02)
    assert mr.mean() == pytest.approx(e_r, rel=0.02)
    assert stats.kstest(mp, stats.halfnorm(scale=half_normal_sigma(e_p)).cdf).pvalue > 1e-3
    assert stats.kstest(mr, stats.halfnorm(scale=half_normal_sigma(e_r)).cdf).pvalue > 1e-3


def test_directions_are_uniform():
    dp, dr = _draw(20000, 2, 0.005, 0.1)
    for v in (dp, dr):
        u = v / np.linalg.norm(v, axis=1, keepdims=True)
        np.testing.assert_allclose(u.mean(axis=0), 0.0, atol=0.02)
        np.testing.assert_allclose((u**2).mean(axis=0), 1 / 3, atol=0.01)
        # Uniform on the sphere ⇒ each coordinate is uniform on [−1, 1] (Archimedes).
        assert stats.kstest(u[:, 2], stats.uniform(loc=-1, scale=2).cdf).pvalue > 1e-3


def test_seeded_and_zero_expectations():
    a = [sample_perturbation(np.random.default_rng(42)) for _ in range(3)]
    b = [sample_perturbation(np.random.default_rng(42)) for _ in range(3)]
    for x, y in zip(a, b):
        assert np.array_equal(x, y)
    assert not np.array_equal(sample_perturbation(np.random.default_rng(43)), a[0])
    np.testing.assert_array_equal(sample_perturbation(np.random.default_rng(0), 0.0, 0.0), np.eye(4))
    with pytest.raises(InvalidSettings):
        sample_error(np.random.default_rng(0), -0.001, 0.1)
    with pytest.raises(InvalidSettings):
        sample_error(np.random.default_rng(0), 0.001, float("nan"))


def test_perturbation_rotates_about_the_com_then_translates():
    com = np.array([0.01, -0.02, 0.05])
    rotvec = np.array([0.0, 0.0, math.pi / 2])
    t = np.array([0.001, 0.002, 0.003])
    delta = check_rigid(perturbation_matrix(t, rotvec, com))
    np.testing.assert_allclose(delta[:3, :3], Rotation.from_rotvec(rotvec).as_matrix(), atol=1e-12)
    np.testing.assert_allclose(delta[:3, :3] @ com + delta[:3, 3], com + t, atol=1e-12)  # COM moves by t only
    # A point 1 cm along +X from the COM ends 1 cm along +Y from it (90° about Z), then shifted by t.
    p = com + [0.01, 0, 0]
    np.testing.assert_allclose(delta[:3, :3] @ p + delta[:3, 3], com + [0, 0.01, 0] + t, atol=1e-12)
    np.testing.assert_allclose(perturbation_matrix(t, np.zeros(3))[:3, 3], t)


def test_sample_perturbation_matches_sample_error():
    com = np.array([0.0, 0.0, 0.04])
    delta = sample_perturbation(np.random.default_rng(5), 0.01, 0.2, com=com)
    dp, dr = sample_error(np.random.default_rng(5), 0.01, 0.2)
    np.testing.assert_array_equal(delta, perturbation_matrix(dp, dr, com))

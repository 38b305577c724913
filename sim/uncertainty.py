"""Object-pose uncertainty (seed Section III-C): random 6-D pose errors with half-normal magnitudes.

The seed models the positional and rotational error magnitudes as half-normal with *expectations* ``e_p`` and
``e_R`` (default 5 mm and 5°). A half-normal |x| with x ~ N(0, σ²) has E|x| = σ·sqrt(2/π), so σ = e·sqrt(π/2).
Directions (the translation direction and the rotation axis) are uniform on the unit sphere.

The perturbation Δ (4×4) moves the hand relative to the object, ``T_obj_hand' = Δ @ T_obj_hand``; Δ rotates about
the object's centre of mass and then translates, both expressed in the object mesh frame (docs/CONTRACTS.md).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial.transform import Rotation

from .errors import InvalidSettings

#: Seed Section III-C: (e_p, e_R) = (5 mm, 5 deg), the expectations of the half-normal error magnitudes.
E_P_DEFAULT_M = 0.005
E_R_DEFAULT_RAD = math.radians(5.0)


def half_normal_sigma(expectation: float) -> float:
    """σ of the normal whose absolute value has the given expectation: σ = e·sqrt(π/2)."""
    return float(expectation) * math.sqrt(math.pi / 2.0)


def _unit_vector(rng: np.random.Generator) -> np.ndarray:
    while True:
        v = rng.standard_normal(3)
        n = float(np.linalg.norm(v))
        if n > 1e-12:
            return v / n


def sample_error(
    rng: np.random.Generator, e_p_m: float = E_P_DEFAULT_M, e_r_rad: float = E_R_DEFAULT_RAD
) -> tuple[np.ndarray, np.ndarray]:
    """One pose error: translation (3,) in m and rotation vector (3,) in rad, object mesh frame.

    Draw order (fixed, so a seed always gives the same errors): translation magnitude, translation direction,
    rotation magnitude, rotation axis. A zero expectation gives exactly zero for that part.
    """
    if not (math.isfinite(e_p_m) and math.isfinite(e_r_rad)) or e_p_m < 0 or e_r_rad < 0:
        raise InvalidSettings(f"pose-error expectations must be finite and ≥ 0 (e_p_m={e_p_m}, e_r_rad={e_r_rad})")
    dp = abs(rng.normal(0.0, 1.0)) * half_normal_sigma(e_p_m) * _unit_vector(rng)
    dr = abs(rng.normal(0.0, 1.0)) * half_normal_sigma(e_r_rad) * _unit_vector(rng)
    return dp, dr


def perturbation_matrix(translation_m: np.ndarray, rotvec_rad: np.ndarray, com: np.ndarray | None = None) -> np.ndarray:
    """Δ = Trans(t) · Trans(c) · Rot(r) · Trans(−c): rotate about ``com`` (mesh frame, m; origin if None), then
    translate."""
    c = np.zeros(3) if com is None else np.asarray(com, dtype=float)
    R = Rotation.from_rotvec(np.asarray(rotvec_rad, dtype=float)).as_matrix()
    delta = np.eye(4)
    delta[:3, :3] = R
    delta[:3, 3] = c - R @ c + np.asarray(translation_m, dtype=float)
    return delta


def sample_perturbation(
    rng: np.random.Generator,
    e_p_m: float = E_P_DEFAULT_M,
    e_r_rad: float = E_R_DEFAULT_RAD,
    com: np.ndarray | None = None,
) -> np.ndarray:
    """A random Δ (4×4, object mesh frame) for ``run_trial(..., perturbation=Δ)``; rotation about ``com``."""
    dp, dr = sample_error(rng, e_p_m, e_r_rad)
    return perturbation_matrix(dp, dr, com)

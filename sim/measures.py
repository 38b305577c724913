"""Grasp quality measures B and C of the seed (Section III-B). Measure A (Ferrari–Canny) is in :mod:`sim.wrench`."""

from __future__ import annotations

import math

import numpy as np

C_LIMIT_M = 0.05                   # seed III-B, L for position (5 cm)
C_LIMIT_RAD = math.radians(30.0)   # seed III-B, L for orientation (30°)


def measure_b(n_links: int, held: bool = True) -> float:
    """Measure B: 1 for ≥ 3 contact links, 0.5 for 2, 0 for fewer or when the object was not held."""
    if not held or n_links < 2:
        return 0.0
    return 1.0 if n_links >= 3 else 0.5


def pose_deviation(T0: np.ndarray, T1: np.ndarray, com: np.ndarray) -> tuple[float, float]:
    """(δp m, δR rad) between two object poses in the hand frame (seed eq. 3).

    ``T0``/``T1`` are ``T_hand_obj``; ``com`` is the centre of mass in the object mesh frame. δp = |p_com − p̄_com|
    and δR = |log(R̄ᵀR)| are invariant to the choice of hand and object frames.
    """
    com = np.asarray(com, float)
    p0 = T0[:3, :3] @ com + T0[:3, 3]
    p1 = T1[:3, :3] @ com + T1[:3, 3]
    dR = T0[:3, :3].T @ T1[:3, :3]
    # |log(dR)| = atan2(2 sin θ, 2 cos θ) from the skew part and the trace: precise at every angle.
    skew = np.array([dR[2, 1] - dR[1, 2], dR[0, 2] - dR[2, 0], dR[1, 0] - dR[0, 1]])
    angle = math.atan2(float(np.linalg.norm(skew)), float(np.trace(dR) - 1.0))
    return float(np.linalg.norm(p1 - p0)), angle


def deviation_score(delta: float, limit: float) -> float:
    """q = 1 − δ/L for δ < L, else 0 (seed eq. 2)."""
    return 0.0 if delta >= limit else 1.0 - delta / limit


def measure_c(delta_p_m: float, delta_r_rad: float, limit_m: float = C_LIMIT_M, limit_rad: float = C_LIMIT_RAD) -> float:
    """Measure C: the position and orientation scores of eq. 2 averaged (seed III-B)."""
    return 0.5 * (deviation_score(delta_p_m, limit_m) + deviation_score(delta_r_rad, limit_rad))

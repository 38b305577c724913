"""Grasp quality measures B and C of the seed (Section III-B). Measure A (Ferrari–Canny) is in :mod:`sim.wrench`.

**Measure B, the seed's definition** (III-B, written for the three-fingered Barrett): "We judge that a simulated
grasping has failed if the object was out of the hand or it had contacts with less than two hand links at the end
of grasping. If the object was held within the hand and supported by three or more links, we regard the grasp to be
successful. If the object was supported by only two links so that it may dangle, we give a half credit" — B = 1 for
≥ 3 contact links, 0.5 for 2, 0 otherwise.

**Measure B for every hand** (issue 8): which links make a secure hold is a property of the hand,
:attr:`sim.hands.spec.HandSpec.hold_rule`, a :class:`HoldRule`. The Barrett keeps the seed's rule
(:data:`SEED_HOLD_RULE`). A parallel-jaw gripper is built for the two-pad pinch, which under the seed's count could
never score above 0.5 (so DbU ≤ 0.5 and a "DbU ≥ 0.9" rule would only pick grasps where the object also leans on
the hand body); its rule is: both pads touching and the object held → 1; any other two links (one pad + the body)
→ 0.5; fewer → 0. In every rule a dropped object (not lifted with the hand) scores 0.
"""

from __future__ import annotations

import math
from collections.abc import Collection
from dataclasses import dataclass

import numpy as np

C_LIMIT_M = 0.05  # seed III-B, L for position (5 cm)
C_LIMIT_RAD = math.radians(30.0)  # seed III-B, L for orientation (30°)


@dataclass(frozen=True)
class HoldRule:
    """How many hand links touching the lifted object, and which, make a secure hold (Measure B).

    B = 1 when at least ``full_links`` distinct links touch *and* every link in ``full_requires`` is among them;
    B = 0.5 when at least ``half_links`` touch ("may dangle"); else 0. A dropped object scores 0.
    """

    full_links: int = 3
    half_links: int = 2
    full_requires: tuple[str, ...] = ()
    description: str = "seed III-B: >= 3 contact links -> 1, 2 -> 0.5"

    def score(self, links: Collection[str], held: bool = True) -> float:
        """Measure B of the set of hand links touching the object after lift and hold (``held``: lifted with it)."""
        touching = set(links)
        if not held:
            return 0.0
        if len(touching) >= self.full_links and set(self.full_requires) <= touching:
            return 1.0
        return 0.5 if len(touching) >= self.half_links else 0.0


#: The seed's rule (III-B), for the Barrett BH8-280 and any hand that does not say otherwise.
SEED_HOLD_RULE = HoldRule()


def measure_b(links: int | Collection[str], held: bool = True, rule: HoldRule = SEED_HOLD_RULE) -> float:
    """Measure B of the contact ``links`` (names; an int is a count of distinct, unnamed links) under ``rule``
    (default: the seed's ≥ 3 → 1, 2 → 0.5). 0 when the object was not held."""
    if isinstance(links, int):
        if rule.full_requires:
            raise ValueError("a hold rule that names links needs the link names, not a count")
        links = [f"link{i}" for i in range(links)]
    return rule.score(links, held)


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


def measure_c(
    delta_p_m: float, delta_r_rad: float, limit_m: float = C_LIMIT_M, limit_rad: float = C_LIMIT_RAD
) -> float:
    """Measure C: the position and orientation scores of eq. 2 averaged (seed III-B)."""
    return 0.5 * (deviation_score(delta_p_m, limit_m) + deviation_score(delta_r_rad, limit_rad))

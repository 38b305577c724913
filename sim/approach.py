"""The kinematic part of the guarded approach every trial starts with (issue 8).

A robot runs a grasp by moving the open hand to the pre-grasp along the approach direction (seed Section IV: the
robot "approach[es] the object along the trajectory. When the robot hand has reached the grasp pose (i.e., the
pre-grasp), we command the robot to close the fingers"). Here the open hand starts ``distance_m`` back along its −Z
from the planned pre-grasp and is swept along its +Z in ``step_m`` steps against the *fixed* object and table of a
:class:`sim.engine.KinematicScene` (nothing moves while the hand is in free space). The dynamic trial simulates the
rest of the move from the last collision-free step (:mod:`sim.trial`); the static trial stops there.

Frames: ``T_obj_hand`` poses are the hand frame in the object mesh frame (m); +Z of the hand is the approach.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


def offset_along_approach(T_obj_hand: np.ndarray, d_m: float) -> np.ndarray:
    """``T_obj_hand`` moved ``d_m`` (m) along its own +Z (negative: back along −Z)."""
    T = np.array(T_obj_hand, float)
    T[:3, 3] += d_m * T[:3, 2]
    return T


@dataclass(frozen=True)
class Sweep:
    """The outcome of :func:`sweep_approach`.

    ``start_m``: distance (m) before the pre-grasp of the last collision-free pose before the first contact (0: the
    whole path to the pre-grasp is clear). ``infeasible``: the retreat pose itself collides (``reason`` names the
    touching link–body pairs); then ``start_m`` is the retreat distance.
    """

    start_m: float
    infeasible: bool = False
    reason: str | None = None


def sweep_approach(
    scene, T_plan: np.ndarray, joints: dict[str, float] | None, distance_m: float, step_m: float
) -> Sweep:
    """Sweep the open hand (preshape ``joints``) from ``distance_m`` behind ``T_plan`` to ``T_plan`` in ``step_m``
    steps (the last one shorter) on ``scene`` (a :class:`sim.engine.KinematicScene`); see :class:`Sweep`."""
    scene.set_hand(offset_along_approach(T_plan, -distance_m), joints)
    if scene.in_collision():
        links = sorted({f"{c.link}-{c.other}" for c in scene.contacts()})
        where = f"retreat pose {distance_m * 1e3:.0f} mm back" if distance_m > 0 else "pre-grasp"
        return Sweep(distance_m, True, f"{where} collides: " + ", ".join(links))
    free = distance_m
    for k in range(1, int(math.ceil(distance_m / step_m - 1e-9)) + 1):
        back = max(distance_m - k * step_m, 0.0)
        scene.set_hand(offset_along_approach(T_plan, -back), joints)
        if scene.in_collision():
            return Sweep(free)
        free = back
    return Sweep(0.0)

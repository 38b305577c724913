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


def sweep_free_closing(
    scene,
    T_obj_hand: np.ndarray,
    q0: dict[str, float],
    motors: list[tuple[tuple[tuple[str, float], ...], float]],
    bounds: dict[str, tuple[float, float]],
    period_s: float,
    max_time_s: float,
) -> tuple[float, dict[str, float]]:
    """The free part of the closing, swept kinematically like the free part of the approach.

    Until a finger touches something nothing but the fingers moves, and each motor's joints follow
    ``q_j(t) = q0_j + r_j · v0 · t`` (its couplings ``(joint, r_j)`` and speed ``v0``: the closing law at zero load),
    the motor stopping when one of its joints reaches its ``bounds`` (lower, upper). ``scene`` (a
    :class:`sim.engine.KinematicScene`) holds the hand at ``T_obj_hand`` (object mesh frame) with the full joint
    vector ``q0``; the configuration is checked every ``period_s`` (the controller period, so the simulation
    continues on the controller's grid) against the object, the table and the hand itself. Returns ``(t, q)``: the
    last collision-free time (s, at most ``max_time_s``, a multiple of ``period_s``) and the finger joint values
    then. ``t`` is 0 when the first period already touches."""
    theta_max = []
    for couplings, _ in motors:
        room = []
        for j, r in couplings:
            lo, hi = bounds[j]
            if r > 0:
                room.append((hi - q0[j]) / r)
            elif r < 0:
                room.append((lo - q0[j]) / r)
        theta_max.append(max(0.0, min(room)) if room else 0.0)

    def at(t: float) -> dict[str, float]:
        q = {}
        for (couplings, v0), th_max in zip(motors, theta_max):
            th = min(v0 * t, th_max)
            for j, r in couplings:
                q[j] = q0[j] + r * th
        return q

    scene.set_hand(T_obj_hand, q0)
    t_end = min(max_time_s, max((th / v0 for (_, v0), th in zip(motors, theta_max)), default=0.0))
    n = int(math.ceil(t_end / period_s - 1e-9))
    for k in range(1, n + 1):
        q = at(k * period_s)
        scene.set_joint_positions(q)
        if scene.in_collision() or scene.in_self_collision():
            return (k - 1) * period_s, at((k - 1) * period_s)
    return n * period_s, at(n * period_s)

"""The dynamic grasping trial of the seed (Section III-A) and its result record.

Approach (issue 8, as a robot runs a grasp; seed Section IV: "the robot [...] approach[es] the object along the
trajectory. When the robot hand has reached the grasp pose (i.e., the pre-grasp), we command the robot to close"):
the open hand starts ``approach_distance_m`` back along its −Z from the planned (for a perturbed trial: perturbed)
pre-grasp and moves along its +Z to the pre-grasp as a guarded move. It stops at the pre-grasp, or early when the net
contact force on the hand stays above ``approach_max_force_n`` for ``approach_guard_s``; an object in the way is
pushed. The free part of the path is swept kinematically in ``approach_step_m`` steps (nothing moves while the hand
is in free space) and only the last collision-free step onward is simulated, so a clear pre-grasp costs no simulated
time. A trial is *infeasible* only when the retreat pose itself collides with the object or the table.

Then, with the object on the table and the hand where the approach stopped, the fingers close with
v = v0 (1 − τ/τm), τ being each motor's load from the contact forces on its links through the Jacobian transpose
(honouring the finger's coupling); fingers never open (v ≥ 0; a joint being pushed open resists with
``hold_torque_factor`` × its torque limit, a bounded stand-in for the non-back-drivable worm drive — an infinitely
stiff ratchet gives unbounded internal forces between rigid LCP contacts); each motor's τm reaches its joints by the
hand's ``torque_split`` (Barrett: by the load each carries); optional TorqueSwitch break-away (the proximal stops
once its load has stayed at the break-away torque for ``breakaway_hold_s``, docs/breakaway.md) and
target joint angles; when every motor has stopped (τ ≥ τm, joint limits/targets, or no motion for
``stall_time_s``) or ``close_timeout_s`` passes, the wrist lifts ``lift_height_m`` along a trapezoidal velocity
profile while the closing law keeps running, then holds. Measures B and C are taken from the monitored states;
Measure C's reference is the *planned* relative pose (the object in the frame of the hand at the planned, possibly
perturbed, pre-grasp), so an object pushed during the approach, or a guarded stop short of the pre-grasp, counts as
deviation (the maximum-deviation variant is tracked from the start of closing: during the approach the hand is not
yet where it was planned to be).

Modelling note: DART's contacts are rigid (LCP), not penalty-based as in the seed. A stalled motor is therefore
modelled as a SERVO that keeps a small closing command (``squeeze_fraction`` × v0) under a force limit, so that it
pushes with its torque limit as a stalled DC motor does; its speed command is otherwise exactly eq. (1).
"""

from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .approach import offset_along_approach, sweep_approach, sweep_free_closing
from .contact import Contact
from .engine import DynamicScene, KinematicScene
from .errors import InvalidSettings, SimulationDiverged
from .geometry import invert
from .grasp import Grasp
from .hands.spec import HandSpec
from .measures import measure_b, measure_c, pose_deviation
from .trial_settings import TrialSettings


@dataclass(frozen=True)
class TrialResult:
    """The outcome of one dynamic trial (see docs/CONTRACTS.md). Poses are ``T_hand_obj`` (m)."""

    measure_b: float
    measure_c: float
    measure_c_max: float
    contact_links: list[str]
    lifted: bool
    diverged: str | None
    infeasible: bool
    infeasible_reason: str | None
    object_pose_in_hand_initial: np.ndarray
    object_pose_in_hand_final: np.ndarray
    final_contacts: list[Contact] = field(default_factory=list)
    final_joints: dict[str, float] = field(default_factory=dict)
    approach_start_m: float = 0.0  # distance before the pre-grasp at which the simulated approach started
    # (0: the swept path was clear and the trial started at the pre-grasp)
    approach_shortfall_m: float = 0.0  # how far short of the pre-grasp the guarded move stopped (0: reached it)
    approach_stop: str = "pre-grasp"  # "pre-grasp" | "force" (guarded stop) | "none" (infeasible: never ran)
    sim_time_s: float = 0.0
    wall_time_s: float = 0.0
    delta_p_m: float = 0.0  # final position deviation of the COM in the hand frame
    delta_r_rad: float = 0.0  # final orientation deviation
    phase_times_s: dict[str, float] = field(default_factory=dict)  # sim time at which each phase started
    breakaway_fingers: list[str] = field(default_factory=list)

    @property
    def failed(self) -> bool:
        return self.diverged is not None or self.infeasible

    def to_json(self) -> dict:
        """JSON-ready dict with the keys ``graspset trial --json`` prints."""
        return {
            "measure_b": float(self.measure_b),
            "measure_c": float(self.measure_c),
            "measure_c_max": float(self.measure_c_max),
            "contact_links": list(self.contact_links),
            "lifted": bool(self.lifted),
            "diverged": self.diverged,
            "infeasible": bool(self.infeasible),
            "infeasible_reason": self.infeasible_reason,
            "object_pose_in_hand_initial": np.asarray(self.object_pose_in_hand_initial, float).tolist(),
            "object_pose_in_hand_final": np.asarray(self.object_pose_in_hand_final, float).tolist(),
            "final_contacts": [c.to_json() for c in self.final_contacts],
            "final_joints": {k: float(v) for k, v in self.final_joints.items()},
            "approach_start_m": float(self.approach_start_m),
            "approach_shortfall_m": float(self.approach_shortfall_m),
            "approach_stop": self.approach_stop,
            "sim_time_s": float(self.sim_time_s),
            "wall_time_s": float(self.wall_time_s),
            "delta_p_m": float(self.delta_p_m),
            "delta_r_rad": float(self.delta_r_rad),
            "phase_times_s": {k: float(v) for k, v in self.phase_times_s.items()},
            "breakaway_fingers": list(self.breakaway_fingers),
        }


def closing_speed(tau: float, v0: float, tau_m: float) -> float:
    """Seed eq. (1): v = v0 (1 − τ/τm) for τ < τm, else 0 (never negative: the fingers never open)."""
    if tau >= tau_m:
        return 0.0
    return v0 * (1.0 - max(tau, 0.0) / tau_m)


def lift_velocity(t: float, height: float, v_max: float, accel: float) -> float:
    """Trapezoidal (or triangular, for short lifts) velocity profile (m/s) at time ``t`` (s) after the lift starts."""
    if height <= 0 or t <= 0:
        return 0.0
    if height < v_max * v_max / accel:  # triangle: never reaches v_max
        t_acc = math.sqrt(height / accel)
        v_peak, t_flat = accel * t_acc, 0.0
    else:
        t_acc = v_max / accel
        v_peak, t_flat = v_max, (height - v_max * t_acc) / v_max
    if t < t_acc:
        return accel * t
    if t < t_acc + t_flat:
        return v_peak
    if t < 2 * t_acc + t_flat:
        return v_peak - accel * (t - t_acc - t_flat)
    return 0.0


def lift_duration(height: float, v_max: float, accel: float) -> float:
    """Duration (s) of :func:`lift_velocity`'s profile."""
    if height <= 0:
        return 0.0
    if height < v_max * v_max / accel:
        return 2 * math.sqrt(height / accel)
    return 2 * v_max / accel + (height - v_max * v_max / accel) / v_max


_scene_cache: dict[tuple, KinematicScene] = {}


def _kinematic_scene(obj, hand: HandSpec, detector: str) -> KinematicScene:
    key = (obj.sha256, tuple(np.round(np.asarray(obj.T_world_obj).ravel(), 12)), hand.name, id(hand), detector, id(obj))
    scene = _scene_cache.get(key)
    if scene is None:
        if len(_scene_cache) > 8:
            _scene_cache.clear()
        scene = _scene_cache[key] = KinematicScene(obj, hand, detector=detector)
    return scene


@dataclass
class _Motor:
    idx: list[int]  # finger joint indices driven
    ratio: np.ndarray  # dq/dθ per driven joint
    v0: float
    tau_m: float
    breakaway_idx: int | None
    breakaway_torque: float | None
    speedup: float
    name: str
    split: str
    broken: bool = False
    trip_since: float | None = None
    still_since: float | None = None
    stopped: bool = False  # stopped now (eq. 1 at τ ≥ τm, at its limits, or stalled for stall_time_s)
    has_stopped: bool = False  # stopped at least once since the closing (or its break-away) began
    q0: np.ndarray | None = None  # joint positions the coupling is measured from


#: Share of τm each of a motor's transmissions keeps however little it is loaded (``torque_split="load"``): enough to
#: move an unloaded link (a Barrett distal, 0.042 kg [HERB], needs 0.012 N·m to hold itself level 3 cm out; with the
#: proximal carrying τm its limit is τm·(0.05/1.1)/0.3214 = 0.14 N·m), small enough that a blocked link gets almost
#: all of τm.
SPLIT_FLOOR = 0.05


def _torque_shares(active: list[tuple[int, float]], g: np.ndarray, split: str, tau_m: float) -> dict[int, float]:
    """Share of the motor's torque limit τm each active transmission (joint index, ratio dq/dθ) may deliver; the
    servo limits are then τm·share/|r|, so that Σ|r|·limit = τm (virtual work).

    ``"load"``: in proportion to the load each one carries (−r·g, g the contact loads along the joints' +axes,
    floored at :data:`SPLIT_FLOOR` × ``tau_m``): a single motor through a rigid transmission delivers its torque
    where the resistance is, and stops once the total reaches τm (seed eq. 1: τ is the motor's load, whichever link
    carries it). ``"even"``: the same share each (a Barrett proximal alone then stalls at τm/2)."""
    if split == "even" or len(active) == 1:
        return {i: 1.0 / len(active) for i, _ in active}
    w = {i: max(-r * g[i], 0.0) + SPLIT_FLOOR * tau_m for i, r in active}
    total = sum(w.values())
    return {i: wi / total for i, wi in w.items()}


def _clutch_trips(m: _Motor, load: float, t: float, hold_s: float) -> bool:
    """Motor ``m``'s TorqueSwitch, read at time ``t`` (s) with its break-away joint's resisting load ``load`` (N·m):
    True once that load has stayed at or above the break-away torque for ``hold_s`` (s). The seed (III-A) stops the
    inner joint "when the inner link has been blocked by the object"; a blocked link holds its load, while the
    one-step impulse of a rigid first touch (one 0.5 ms step at 1.2–1.9 N·m, measured on the mug) does not
    (docs/breakaway.md)."""
    if m.breakaway_torque is not None and load >= m.breakaway_torque:
        m.trip_since = t if m.trip_since is None else m.trip_since
    else:
        m.trip_since = None
    return m.trip_since is not None and t - m.trip_since >= hold_s - 1e-9


def _broken_hold(m: _Motor, active: list[tuple[int, float]], hold_torque_factor: float) -> float:
    """Holding torque (N·m) of a tripped break-away joint: ``hold_torque_factor`` × the largest torque the motor can
    put on any joint it still drives (τm / |ratio|; after the trip the distal's, τm / (0.3214 · 4/3) = 2.33 τm on the
    BH8-280).

    The distal's servo torque reacts on the proximal link, so a hold below it let a finger's own distal push its
    proximal open, a joint the worm drive locks. GraspIt's ``BreakAwayDOF`` keeps a joint in break-away at the value
    it tripped at while the DOF closes on (graspit ``src/dof.cpp``, ``getJointValues``); the bound keeps the hold
    finite, as for any held joint (module docstring)."""
    return hold_torque_factor * m.tau_m * max((1.0 / abs(r) for _, r in active), default=1.0)


def _make_motors(hand: HandSpec, names: list[str], s: TrialSettings) -> list[_Motor]:
    motors = []
    for m in hand.motors:
        idx = [names.index(j) for j, _ in m.couplings]
        ba = names.index(m.breakaway_joint) if (s.breakaway and m.breakaway_joint) else None
        motors.append(
            _Motor(
                idx=idx,
                ratio=np.array([r for _, r in m.couplings], float),
                v0=s.v0 if s.v0 is not None else m.v0,
                tau_m=s.tau_m if s.tau_m is not None else m.tau_m,
                breakaway_idx=ba,
                breakaway_torque=(s.breakaway_torque if s.breakaway_torque is not None else m.breakaway_torque),
                speedup=m.breakaway_speedup,
                name=m.finger,
                split=s.torque_split if s.torque_split is not None else m.torque_split,
            )
        )
    return motors


def _failed(reason_diverged, reason_infeasible, T0, t_sim, wall0, joints=None, start_m=0.0) -> TrialResult:
    return TrialResult(
        measure_b=0.0,
        measure_c=0.0,
        measure_c_max=0.0,
        contact_links=[],
        lifted=False,
        diverged=reason_diverged,
        infeasible=reason_infeasible is not None,
        infeasible_reason=reason_infeasible,
        object_pose_in_hand_initial=T0,
        object_pose_in_hand_final=T0,
        final_joints=joints or {},
        approach_start_m=start_m,
        approach_stop="none" if reason_infeasible is not None else "pre-grasp",
        sim_time_s=t_sim,
        wall_time_s=time.perf_counter() - wall0,
    )


def run_trial(
    obj, hand: HandSpec, grasp: Grasp, settings: TrialSettings = TrialSettings(), perturbation: np.ndarray | None = None
) -> TrialResult:
    """Simulate one grasp (seed III-A) after a guarded approach (module docstring).

    ``perturbation`` Δ moves the hand: the planned pre-grasp is ``T_obj_hand' = Δ @ grasp.pose`` (object mesh frame);
    the trial starts ``settings.approach_distance_m`` back along its −Z. Measure C is measured against the planned
    relative pose ``T_hand_obj = (T_obj_hand')⁻¹`` (``object_pose_in_hand_initial``).

    Never raises for physics reasons: divergence → ``diverged="reason"``; a retreat pose that already collides with
    the object or the table → ``infeasible=True`` (nothing simulated). An invalid grasp (unknown joint, value out of
    range) raises :class:`~sim.errors.InvalidGrasp`.
    """
    wall0 = time.perf_counter()
    pre = hand.resolve_joints(grasp.joints)
    T_plan = np.asarray(grasp.pose, float)
    if perturbation is not None:
        T_plan = np.asarray(perturbation, float) @ T_plan
    T_world_obj = np.asarray(obj.T_world_obj, float)
    T0 = invert(T_plan)
    sweep = sweep_approach(
        _kinematic_scene(obj, hand, settings.detector),
        T_plan,
        pre,
        settings.approach_distance_m,
        settings.approach_step_m,
    )
    start_m = sweep.start_m
    if sweep.infeasible:
        return _failed(None, sweep.reason, T0, 0.0, wall0, hand.initial_joint_positions(pre), start_m)
    if settings.use_grasp_targets and grasp.targets:
        settings = settings.replace(target_joints=tuple({**dict(settings.target_joints), **grasp.targets}.items()))
    names = hand.finger_joint_names()
    motors = _make_motors(hand, names, settings)
    bounds = _closing_bounds(hand, names, settings)
    q_start = hand.initial_joint_positions(pre)
    t_skip = 0.0
    if start_m == 0.0 and settings.free_closing == "kinematic":
        lo, hi = bounds
        t_skip, q_free = sweep_free_closing(
            _kinematic_scene(obj, hand, settings.detector),
            T_plan,
            q_start,
            [(tuple((names[i], float(r)) for i, r in zip(m.idx, m.ratio)), m.v0) for m in motors],
            {n: (lo[i], hi[i]) for i, n in enumerate(names)},
            settings.control_dt,
            settings.close_timeout_s,
        )
        q_start = {**q_start, **q_free}
    scene = DynamicScene(
        obj,
        hand,
        offset_along_approach(T_plan, -start_m),
        q_start,
        dt=settings.dt,
        detector=settings.detector,
        matrix_free=settings.matrix_free,
        mu_hand=settings.mu_hand,
        mu_table=settings.mu_table,
        support_tol_m=settings.support_tol_m,
        piece_tol_m=settings.piece_tol_m,
        friction=settings.friction,
    )
    if t_skip > 0.0:
        scene.set_time(t_skip)
    try:
        return _simulate(scene, obj, hand, settings, motors, bounds, T0, start_m, wall0, T_world_obj, t_skip)
    except SimulationDiverged as e:
        return _failed(e.reason, None, T0, scene.time, wall0, scene.joint_positions(), start_m)


def _check_state(
    scene: DynamicScene, s: TrialSettings, com: np.ndarray, com_world0: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The one place the trial's divergence bounds are checked: returns ``(T_world_obj, T_world_hand)`` or raises
    :class:`SimulationDiverged` (non-finite state, object faster than ``max_object_speed_m_s`` or farther than
    ``max_object_distance_m`` from where it started)."""
    t = scene.time
    T_wo = scene.object_pose()
    T_wh = scene.hand_pose()
    if not (np.all(np.isfinite(T_wo)) and np.all(np.isfinite(T_wh))):
        raise SimulationDiverged(f"non-finite object state at t={t:.3f} s")
    speed = float(np.linalg.norm(scene.object_velocity()[3:]))
    if not np.isfinite(speed) or speed > s.max_object_speed_m_s:
        raise SimulationDiverged(f"object flung: {speed:.2f} m/s at t={t:.3f} s")
    travel = float(np.linalg.norm(T_wo[:3, :3] @ com + T_wo[:3, 3] - com_world0))
    if travel > s.max_object_distance_m:
        raise SimulationDiverged(f"object flung: {travel:.2f} m from its start at t={t:.3f} s")
    return T_wo, T_wh


def _check_penetration(s: TrialSettings, t: float, links: list[str], others: list[str], deps: np.ndarray) -> None:
    if len(deps) and deps.max() > s.max_penetration_m:
        k = int(np.argmax(deps))
        raise SimulationDiverged(
            f"penetration {deps[k] * 1e3:.1f} mm of {links[k]} into the {others[k]} at t={t:.3f} s"
        )


def _approach(
    scene: DynamicScene,
    s: TrialSettings,
    start_m: float,
    hold_limits: np.ndarray,
    com: np.ndarray,
    com_world0: np.ndarray,
) -> tuple[str, float]:
    """The simulated part of the guarded move: the wrist moves ``start_m`` (m) along the hand's +Z (world frame
    velocity ``approach_speed_m_s``, the last period shortened to land on the pre-grasp) with the fingers held open,
    until it reaches the pre-grasp or the net contact force on the hand has exceeded ``approach_max_force_n`` for
    ``approach_guard_s``. Returns ``(stop, shortfall_m)``. Measure C's maximum is not tracked here: the hand is not
    yet at the pre-grasp, so its offset from the planned relative pose is the approach, not object motion."""
    n = len(hold_limits)
    scene.set_finger_servo(np.zeros(n), hold_limits)
    T_wh0 = scene.hand_pose()
    z, p0 = T_wh0[:3, 2].copy(), T_wh0[:3, 3].copy()
    dt_c = s.control_dt
    stop, above_since = "pre-grasp", None
    travelled = 0.0
    for _ in range(int(math.ceil(start_m / (s.approach_speed_m_s * dt_c))) + 2):
        remaining = start_m - travelled
        if remaining <= 1e-6:
            break
        scene.set_hand_velocity(z * min(s.approach_speed_m_s, remaining / dt_c))
        scene.step(s.control_every)
        t = scene.time
        _, T_wh = _check_state(scene, s, com, com_world0)
        travelled = float((T_wh[:3, 3] - p0) @ z)
        links, others, _, _, frcs, deps, _ = scene.hand_contacts()
        _check_penetration(s, t, links, others, deps)
        force = float(np.linalg.norm(frcs.sum(axis=0))) if len(frcs) else 0.0
        if force > s.approach_max_force_n:
            above_since = t if above_since is None else above_since
            if t - above_since >= s.approach_guard_s - 1e-9:
                stop = "force"
                break
        else:
            above_since = None
    scene.set_hand_velocity(np.zeros(3))
    return stop, max(start_m - travelled, 0.0)


def _closing_bounds(hand: HandSpec, names: list[str], s: TrialSettings) -> tuple[np.ndarray, np.ndarray]:
    """Per finger joint (order ``names``) the (lower, upper) bounds of the closing: the joint limits, tightened on
    the closing side by any of ``s.target_joints``."""
    targets = dict(s.target_joints)
    unknown = set(targets) - set(names)
    if unknown:
        raise InvalidSettings(f"target_joints names no finger joint of {hand.name!r}: {sorted(unknown)}")
    closing_sign = {j: np.sign(r) for m in hand.motors for j, r in m.couplings}
    lo = np.array([hand.joint(j).lower for j in names])
    hi = np.array([hand.joint(j).upper for j in names])
    for i, j in enumerate(names):  # a target angle bounds the joint on its closing side
        if j in targets:
            if closing_sign.get(j, 1.0) > 0:
                hi[i] = min(hi[i], targets[j])
            else:
                lo[i] = max(lo[i], targets[j])
    return lo, hi


#: "Still" for :func:`_drop_decided`: slower than this (m/s, rad/s).
DECIDED_MAX_SPEED_M_S = 0.01
DECIDED_MAX_SPIN_RAD_S = 0.05


def _object_still(scene: DynamicScene, max_speed_m_s: float, max_spin_rad_s: float) -> bool:
    """The object moves slower than ``max_speed_m_s`` and turns slower than ``max_spin_rad_s`` (world frame)."""
    v = scene.object_velocity()  # (angular rad/s, linear m/s)
    return bool(np.linalg.norm(v[3:]) < max_speed_m_s and np.linalg.norm(v[:3]) < max_spin_rad_s)


def _drop_decided(scene: DynamicScene, s: TrialSettings, dp: float, window: deque, table_window: deque) -> bool:
    """The outcome of a dropped trial can no longer change: the hand has risen (or moved) at least the C position limit
    away from the object, which rests on the table, still, with no hand contact over the whole contact window. From
    here on B stays 0, C's position part stays 0 and its orientation part constant (the hand only translates), so
    stopping now gives the same B and C as running the lift and hold to the end."""
    if dp < s.c_limit_m or len(window) < (window.maxlen or 0) or any(window) or not all(table_window):
        return False
    return _object_still(scene, DECIDED_MAX_SPEED_M_S, DECIDED_MAX_SPIN_RAD_S)


#: "Held still" for :func:`_hold_decided`: the object's speed below this (m/s, rad/s) with the hand at rest.
HELD_MAX_SPEED_M_S = 0.001
HELD_MAX_SPIN_RAD_S = 0.01


def _hold_decided(
    scene: DynamicScene, s: TrialSettings, hold_elapsed_s: float, rise_m: float, window: deque, table_window: deque
) -> bool:
    """The outcome of a held trial is decided during the hold: the object has risen at least half the lift height,
    has not touched the table and has been touched by the same non-empty set of links over a whole contact window
    that lies inside the hold, and it is still (the hand is at rest in the hold). B, taken from that window's links
    and the lift, cannot change unless the object starts to slip, and a still object moves C by less than its speed
    bounds times the rest of the hold."""
    if hold_elapsed_s < s.contact_window_s or len(window) < (window.maxlen or 0) or any(table_window):
        return False
    if rise_m < 0.5 * s.lift_height_m or not window[0] or any(links != window[0] for links in window):
        return False
    return _object_still(scene, HELD_MAX_SPEED_M_S, HELD_MAX_SPIN_RAD_S)


def _simulate(
    scene: DynamicScene,
    obj,
    hand: HandSpec,
    s: TrialSettings,
    motors: list[_Motor],
    bounds: tuple[np.ndarray, np.ndarray],
    T_hand_obj0: np.ndarray,
    start_m: float,
    wall0: float,
    T_world_obj0: np.ndarray,
    t_skip: float = 0.0,
) -> TrialResult:
    """The simulated trial from the scene's state on, with ``motors`` (:func:`_make_motors`) and the closing
    ``bounds`` (:func:`_closing_bounds`) of the scene's finger joints; ``t_skip`` (s): the closing already ran that long
    in free space (swept kinematically, :func:`sim.approach.sweep_free_closing`), so its clock starts at 0."""
    names = scene.finger_joints
    n = len(names)
    lo, hi = bounds
    for m in motors:
        m.q0 = scene.finger_positions()
    scene.set_finger_limits(lo, hi)
    com = np.asarray(obj.com, float)
    com_world0 = T_world_obj0[:3, :3] @ com + T_world_obj0[:3, 3]
    z0 = com_world0[2]

    approach_stop, shortfall = "pre-grasp", 0.0
    phases: dict[str, float] = {}
    if start_m > 0:
        phases["approach"] = 0.0
        hold = np.zeros(n)
        for m in motors:
            for i in m.idx:
                hold[i] = s.hold_torque_factor * m.tau_m  # open fingers held by the (non-back-drivable) drive
        approach_stop, shortfall = _approach(scene, s, start_m, hold, com, com_world0)
        for m in motors:
            m.q0 = scene.finger_positions()
    t_close0 = scene.time - t_skip
    phase, t_lift0, t_hold0 = "close", None, None
    phases["close"] = t_close0
    t_lift_len = lift_duration(s.lift_height_m, s.lift_speed_m_s, s.lift_accel_m_s2)
    all_stopped_since = None
    max_dp = max_dr = 0.0  # from the closing on: includes any push or shortfall of the approach
    window: deque[set[str]] = deque(maxlen=max(1, int(round(s.contact_window_s / s.control_dt))))
    table_window: deque[bool] = deque(maxlen=window.maxlen)
    last_contacts: tuple[Any, ...] = ([], [], [], [], [], [])
    dt_c = s.control_dt
    vel = np.zeros(n)
    limits = np.zeros(n)

    while True:
        scene.step(s.control_every)
        t = scene.time
        T_wo, T_wh = _check_state(scene, s, com, com_world0)
        T_ho = invert(T_wh) @ T_wo
        dp, dr = pose_deviation(T_hand_obj0, T_ho, com)
        max_dp, max_dr = max(max_dp, dp), max(max_dr, dr)

        # Loads: generalized forces of the contact forces on the finger joints (Jacobian transpose).
        links, others, pts, nrms, frcs, deps, on_table = scene.hand_contacts()
        _check_penetration(s, t, links, others, deps)
        g = scene.joint_loads(links, pts, frcs)
        touching = {link for link, other in zip(links, others) if other == "object"}
        window.append(touching)
        table_window.append(on_table)
        last_contacts = (links, others, pts, nrms, frcs, deps)
        q = scene.finger_positions()
        qd = scene.finger_velocities()

        # The closing law per motor.
        stopped_all = True
        for m in motors:
            if m.breakaway_idx is not None and not m.broken:
                if _clutch_trips(m, -g[m.breakaway_idx], t, s.breakaway_hold_s):
                    m.broken = True
                    m.has_stopped = False
                    m.q0 = q.copy()  # the distal now closes from where it is
            active = [
                (i, r * (m.speedup if m.broken else 1.0))
                for i, r in zip(m.idx, m.ratio)
                if not (m.broken and i == m.breakaway_idx)
            ]
            tau = -sum(r * g[i] for i, r in active)
            v = closing_speed(tau, m.v0, m.tau_m)
            cmd = max(v, s.squeeze_fraction * m.v0)
            at_limit = all((q[i] >= hi[i] - 1e-4) if r > 0 else (q[i] <= lo[i] + 1e-4) for i, r in active)
            theta_dot = max((qd[i] / r for i, r in active), default=0.0)
            if v <= 0.0 or at_limit or theta_dot < s.stall_speed * m.v0:
                m.still_since = t if m.still_since is None else m.still_since
            else:
                m.still_since = None
            m.stopped = m.still_since is not None and (t - m.still_since >= s.stall_time_s or v <= 0.0 or at_limit)
            # The closing is over once every motor has stopped, even if stick-slip restarts one for a moment
            # (the law keeps running through lift and hold): a distal creeping along the surface after reaching τm
            # otherwise kept the closing going to close_timeout_s.
            m.has_stopped |= m.stopped
            stopped_all &= m.has_stopped
            shares = _torque_shares(active, g, m.split, m.tau_m)
            i0, r0 = active[0]
            for i, r in active:
                vel[i] = r * cmd
                if i != i0 and m.q0 is not None:
                    # Rigid coupling: track q_i = q0_i + (r/r0)(q_i0 − q0_i0), never commanding an opening.
                    err = m.q0[i] + (r / r0) * (q[i0] - m.q0[i0]) - q[i]
                    vel[i] = r * max(0.0, min(cmd, qd[i0] / r0) + s.coupling_gain * err / r)
                limits[i] = m.tau_m * shares[i] / abs(r)
            if m.broken:  # the clutch slipped: the proximal is held by the worm drive, no longer driven
                vel[m.breakaway_idx] = 0.0
                limits[m.breakaway_idx] = _broken_hold(m, active, s.hold_torque_factor)
        # Not back-drivable: a joint being pushed open resists with the holding torque (still commanded closed).
        for m in motors:
            for i, r in zip(m.idx, m.ratio):
                if qd[i] * r < -s.backdrive_speed * m.v0 * abs(r):
                    limits[i] *= s.hold_torque_factor
        scene.set_finger_servo(vel, limits)

        # Phases.
        if phase == "close":
            all_stopped_since = (all_stopped_since if all_stopped_since is not None else t) if stopped_all else None
            settled = all_stopped_since is not None and t - all_stopped_since >= s.settle_s
            if settled or t - t_close0 >= s.close_timeout_s:
                phase, t_lift0 = "lift", t
                phases["lift"] = t
        if phase == "lift" and t_lift0 is not None:
            tl = t - t_lift0
            if tl >= t_lift_len:
                phase, t_hold0 = "hold", t
                phases["hold"] = t
                scene.set_hand_velocity(np.zeros(3))
            else:
                scene.set_hand_velocity(
                    np.array(
                        [0.0, 0.0, lift_velocity(tl + 0.5 * dt_c, s.lift_height_m, s.lift_speed_m_s, s.lift_accel_m_s2)]
                    )
                )
        if phase == "hold" and t_hold0 is not None and t - t_hold0 >= s.hold_s:
            break
        if s.end_when_decided and phase in ("lift", "hold") and _drop_decided(scene, s, dp, window, table_window):
            phases["decided"] = t
            break
        if s.end_when_decided and phase == "hold" and t_hold0 is not None:
            rise = float((T_wo[:3, :3] @ com + T_wo[:3, 3])[2] - z0)
            if _hold_decided(scene, s, t - t_hold0, rise, window, table_window):
                phases["decided"] = t
                break

    T_wo = scene.object_pose()
    T_wh = scene.hand_pose()
    T_ho = invert(T_wh) @ T_wo
    dp, dr = pose_deviation(T_hand_obj0, T_ho, com)
    z1 = (T_wo[:3, :3] @ com + T_wo[:3, 3])[2]
    lifted = (not any(table_window)) and (z1 - z0 >= 0.5 * s.lift_height_m)
    links = sorted(set().union(*window)) if window else []
    T_obj_world = invert(T_wo)
    final_contacts = [
        Contact(
            link=link,
            other=other,
            point=(T_obj_world @ np.append(p, 1.0))[:3],
            normal=T_obj_world[:3, :3] @ nrm,
            depth=float(depth),
            force=T_obj_world[:3, :3] @ (-f),
        )
        for link, other, p, nrm, f, depth in zip(*last_contacts)
        if other == "object"
    ]
    return TrialResult(
        measure_b=measure_b(links, held=lifted, rule=hand.hold_rule),
        measure_c=measure_c(dp, dr, s.c_limit_m, s.c_limit_rad),
        measure_c_max=measure_c(max_dp, max_dr, s.c_limit_m, s.c_limit_rad),
        contact_links=links,
        lifted=bool(lifted),
        diverged=None,
        infeasible=False,
        infeasible_reason=None,
        object_pose_in_hand_initial=T_hand_obj0,
        object_pose_in_hand_final=T_ho,
        final_contacts=final_contacts,
        final_joints=scene.joint_positions(),
        approach_start_m=start_m,
        approach_shortfall_m=shortfall,
        approach_stop=approach_stop,
        sim_time_s=scene.time,
        wall_time_s=time.perf_counter() - wall0,
        delta_p_m=dp,
        delta_r_rad=dr,
        phase_times_s=phases,
        breakaway_fingers=[m.name for m in motors if m.broken],
    )

"""Static (kinematic) grasping for methods Sa and SaU (seed Section V-A, "the existing method" of OpenRAVE/GraspIt!).

The object stays fixed. Starting where the kinematic approach stopped (:mod:`sim.approach`: the pre-grasp when its path
is clear, else the last collision-free step before the first contact), every finger joint closes kinematically: coarse
steps of the closing motor's coordinate, and when a step ends in collision, a bisection of that step (the fine steps)
finds the last collision-free configuration. A joint stops when a link it moves (its own link or one further out on the
finger) touches the object or the table, or when it reaches its limit. Couplings are honoured: the joints of one motor
move at the motor's ratios (Barrett distal = proximal/3); without break-away (the default, as OpenRAVE's grasper treats
the Barrett's mimic distal joint and as the seed's Section V-A settings) a stopped joint also stops the joints further
out on its finger; with break-away those keep closing alone. Joints of one motor that are not on one chain (the two jaws
of a parallel gripper) stop independently, so both jaws reach a fixed object.

At the end every stopped finger is advanced by its last bisection interval (≤ ``coarse step / 2**fine_iterations``,
micrometres) so it just touches, and the engine's contacts are read: those are what Measure A sees.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from .approach import offset_along_approach, sweep_approach
from .contact import Contact
from .errors import InvalidSettings
from .grasp import Grasp
from .wrench import DEFAULT_CONE_EDGES, characteristic_length, ferrari_canny

#: The pre-filter's hook rule: a revolute finger that reaches the fixed object only with its fingertip link (links
#: beyond its innermost one) after its innermost joint turned more than 100° from open (a Barrett proximal link past
#: perpendicular to the palm, the tip pointing back at it) is hooking, not squeezing: the candidate fails.
#: Measured on the generated mug (seed Table I/II: 80 g, μ 0.47/0.19), 4 × 200 Barrett candidates (default sampler and
#: three standoff variants, 706 pre-filter passers): none of the 33 candidates with such a finger held the mug in its
#: nominal dynamic trial; at 95° 12 of 64 did (docs/prefilter.md). A finger touching with its innermost link past
#: that angle (wrapping an object close to the palm, a power grasp) still counts. Checked on the generated box and
#: cylinder too (150 candidates each): it rejected no candidate that held either. The default (StaticSettings).
PREFILTER_HOOK_RAD = math.radians(100.0)


@dataclass(frozen=True)
class StaticSettings:
    """Kinematic closing parameters (SI).

    ``coarse_step_rad`` / ``coarse_step_m``: motor-coordinate step for revolute / prismatic motors (OpenRAVE's
    grasper steps about 0.05 rad). ``fine_iterations``: bisections of a colliding step (8 → 0.2 mrad, about
    20 µm at a 0.1 m fingertip). ``breakaway``: let the outer joints keep closing after an inner one stopped.
    ``approach_distance_m`` / ``approach_step_m``: the open hand starts this far back along its −Z and is swept to
    the pre-grasp in these steps (:func:`sim.approach.sweep_approach`, as the dynamic trial's approach starts); with
    the object fixed the kinematic approach stops at the last collision-free step before the first contact. Only a
    colliding retreat pose (with 0: a colliding pre-grasp) is ``start_in_collision``. ``n_edges``: friction-cone
    edges for Measure A. ``prefilter_hook_rad``: the pre-filter does not count a revolute finger that touches only
    with links beyond its innermost one after that joint turned more than this from open (None: it counts; see
    :data:`PREFILTER_HOOK_RAD`).
    """

    coarse_step_rad: float = 0.05
    coarse_step_m: float = 0.002
    fine_iterations: int = 8
    breakaway: bool = False
    approach_distance_m: float = 0.0
    approach_step_m: float = 0.002
    n_edges: int = DEFAULT_CONE_EDGES
    prefilter_hook_rad: float | None = PREFILTER_HOOK_RAD  # None turns the hook rule off

    def __post_init__(self) -> None:
        if not (self.coarse_step_rad > 0 and self.coarse_step_m > 0 and self.approach_step_m > 0):
            raise InvalidSettings("static closing steps must be positive")
        if self.fine_iterations < 0 or self.approach_distance_m < 0:
            raise InvalidSettings("fine_iterations and approach_distance_m must be >= 0")
        if self.prefilter_hook_rad is not None and not self.prefilter_hook_rad > 0:
            raise InvalidSettings("prefilter_hook_rad must be > 0 (rad) or None")


@dataclass
class StaticResult:
    """The outcome of one kinematic closing.

    ``contacts``: hand–object and hand–table contacts at the final configuration (object mesh frame).
    ``link_names``: hand links touching the object. ``joints``: final joint values (rad / m).
    ``start_in_collision``: the retreat pose of the approach already collided, so nothing closed.
    ``approach_shortfall_m``: how far before the pre-grasp the kinematic approach stopped at first contact.
    ``stop_reasons``: per finger joint, ``"contact"``, ``"limit"`` or ``"coupled"`` (stopped with an inner joint).
    """

    contacts: list[Contact]
    link_names: list[str]
    joints: dict[str, float]
    start_in_collision: bool = False
    approach_shortfall_m: float = 0.0
    stop_reasons: dict[str, str] = field(default_factory=dict)
    T_obj_hand: np.ndarray | None = None
    wall_time_s: float = 0.0

    @property
    def object_contacts(self) -> list[Contact]:
        return [c for c in self.contacts if c.other == "object"]

    def to_json(self) -> dict:
        return {
            "contacts": [c.to_json() for c in self.contacts],
            "link_names": list(self.link_names),
            "joints": {k: float(v) for k, v in self.joints.items()},
            "start_in_collision": self.start_in_collision,
            "approach_shortfall_m": self.approach_shortfall_m,
            "stop_reasons": dict(self.stop_reasons),
            "wall_time_s": self.wall_time_s,
        }


def _finger_structure(hand) -> tuple[dict[str, set[str]], dict[str, list[str]]]:
    """(links moved by each joint, finger joints further out on the same chain for each finger joint)."""
    children: dict[str, list] = {}
    for j in hand.joints:
        children.setdefault(j.parent, []).append(j)
    moved: dict[str, set[str]] = {}
    outer: dict[str, list[str]] = {}
    for j in hand.joints:
        links, joints, stack = set(), [], [j.child]
        while stack:
            link = stack.pop()
            links.add(link)
            for cj in children.get(link, []):
                joints.append(cj.name)
                stack.append(cj.child)
        moved[j.name] = links
        outer[j.name] = joints
    return moved, outer


def close_static(
    scene, hand, grasp: Grasp, settings: StaticSettings = StaticSettings(), perturbation: np.ndarray | None = None
) -> StaticResult:
    """Close ``hand`` kinematically on the fixed object of ``scene`` (a :class:`sim.engine.KinematicScene`).

    ``perturbation`` Δ (4×4, object mesh frame) moves the hand relative to the object: ``T_obj_hand = Δ @ grasp.pose``
    (same convention as :func:`sim.trial.run_trial`).
    """
    t0 = time.perf_counter()
    T = grasp.pose if perturbation is None else np.asarray(perturbation, float) @ grasp.pose
    joints0 = hand.initial_joint_positions(grasp.joints)
    sweep = sweep_approach(scene, T, grasp.joints, settings.approach_distance_m, settings.approach_step_m)
    if sweep.infeasible:
        return StaticResult(
            contacts=[],
            link_names=[],
            joints=dict(joints0),
            start_in_collision=True,
            approach_shortfall_m=sweep.start_m,
            T_obj_hand=T,
            wall_time_s=time.perf_counter() - t0,
        )
    T = offset_along_approach(T, -sweep.start_m)
    scene.set_hand(T, grasp.joints)

    moved, outer = _finger_structure(hand)
    step: dict[str, float] = {}  # joint increment per coarse step
    for motor in hand.motors:
        for name, ratio in motor.couplings:
            kind = hand.joint(name).kind
            step[name] = ratio * (settings.coarse_step_rad if kind == "revolute" else settings.coarse_step_m)
    q = {name: float(joints0.get(name, 0.0)) for name in step}
    limits = {name: scene.joint_limits(name) for name in step}
    active = {name for name in step if step[name] != 0.0}
    reasons: dict[str, str] = {}
    touch_offset: dict[str, float] = {}  # per stopped joint: the increment that makes its links just touch

    def stop(name: str, why: str, hit: dict[str, float] | None = None) -> None:
        if name not in active:
            return
        stopping = [name] + ([o for o in outer[name] if o in active] if not settings.breakaway else [])
        for n in stopping:
            active.discard(n)
            reasons[n] = why if n == name else "coupled"
            if hit and hit.get(n):
                touch_offset[n] = hit[n]

    def target(name: str, fraction: float) -> float:
        lo, hi = limits[name]
        return min(max(q[name] + fraction * step[name], lo), hi)

    while active:
        for name in list(active):  # joints already at their limit in the closing direction
            lo, hi = limits[name]
            if (step[name] > 0 and q[name] >= hi - 1e-12) or (step[name] < 0 and q[name] <= lo + 1e-12):
                stop(name, "limit")
        if not active:
            break
        moving = sorted(active)
        scene.set_joint_positions({n: target(n, 1.0) for n in moving})
        if not scene.in_collision():
            for n in moving:
                q[n] = target(n, 1.0)
            continue
        lo_f, hi_f = 0.0, 1.0  # bisection on the fraction of this coarse step
        for _ in range(settings.fine_iterations):
            mid = 0.5 * (lo_f + hi_f)
            scene.set_joint_positions({n: target(n, mid) for n in moving})
            if scene.in_collision():
                hi_f = mid
            else:
                lo_f = mid
        scene.set_joint_positions({n: target(n, hi_f) for n in moving})
        touching = {c.link for c in scene.contacts(with_table=True)}
        free = {n: target(n, lo_f) for n in moving}
        hit = {n: target(n, hi_f) - free[n] for n in moving}
        for n in moving:
            q[n] = free[n]
        scene.set_joint_positions(free)
        blocked = [n for n in moving if moved[n] & touching]
        if not blocked:  # a link moved by several joints at once: stop every joint that moves it
            blocked = moving
        for n in blocked:
            stop(n, "contact", hit)
    final = dict(q)
    for name, offset in touch_offset.items():
        lo, hi = limits[name]
        final[name] = min(max(final[name] + offset, lo), hi)
    scene.set_joint_positions(final)
    contacts = scene.contacts(with_table=True)
    links = sorted({c.link for c in contacts if c.other == "object"})
    full = dict(joints0)
    full.update(final)
    return StaticResult(
        contacts=contacts,
        link_names=links,
        joints=full,
        approach_shortfall_m=sweep.start_m,
        stop_reasons=reasons,
        T_obj_hand=T,
        wall_time_s=time.perf_counter() - t0,
    )


def static_epsilon(
    obj, result: StaticResult, n_edges: int = DEFAULT_CONE_EDGES, char_length: float | None = None
) -> float:
    """Measure A of a static closing: ε of its hand–object contacts with the object's μ, torques about the COM,
    scaled by the object's characteristic length (largest COM–vertex distance) unless one is given."""
    if result.start_in_collision:
        return 0.0
    L = char_length if char_length is not None else characteristic_length(obj.mesh.vertices, obj.com)
    return ferrari_canny(result.object_contacts, obj.mu_hand, L, n_edges, center=obj.com)


@dataclass(frozen=True)
class PrefilterResult:
    """The cheap pre-filter's verdict on a candidate: a kinematic closing on the fixed object must touch it with
    at least two opposing links of different fingers (both jaws; two Barrett fingers, or a finger and the palm).

    ``fingers``: the fingers (innermost finger joint, or ``"palm"``) touching the object; ``reason`` is None when
    ``passed``; ``wall_time_s`` the closing's cost.
    """

    passed: bool
    fingers: list[str]
    links: list[str]
    reason: str | None
    wall_time_s: float

    def to_json(self) -> dict:
        return {
            "passed": self.passed,
            "fingers": list(self.fingers),
            "links": list(self.links),
            "reason": self.reason,
            "wall_time_s": self.wall_time_s,
        }


#: Two contact normals (out of the object) "oppose" when the angle between them exceeds 90°: the pair can squeeze.
OPPOSING_COS = 0.0


def prefilter(scene, hand, grasp: Grasp, settings: StaticSettings = StaticSettings()) -> PrefilterResult:
    """Close the hand kinematically (:func:`close_static`) and require two fingers (or a finger and the palm)
    touching the object with opposing contact normals; milliseconds, so hopeless candidates (closing on air, a
    single finger brushing the object, fingertips hooking back at the palm) never reach the dynamic trial.

    A finger that only hooks the object (:data:`PREFILTER_HOOK_RAD`, ``settings.prefilter_hook_rad``) fails the
    candidate. ``fingers`` lists the touching fingers (innermost finger joint names, or ``"palm"``).
    """
    r = close_static(scene, hand, grasp, settings)
    if r.start_in_collision:
        return PrefilterResult(False, [], [], "starts in collision", r.wall_time_s)
    by_finger: dict[str, list[np.ndarray]] = {}
    links_of: dict[str, set[str]] = {}
    for c in r.object_contacts:
        finger = hand.finger_of(c.link)
        by_finger.setdefault(finger, []).append(np.asarray(c.normal, float))
        links_of.setdefault(finger, set()).add(c.link)
    hooks = sorted(f for f in by_finger if _hooks(hand, f, links_of[f], r.joints, settings.prefilter_hook_rad))
    fingers = sorted(by_finger)
    if hooks:
        limit = math.degrees(settings.prefilter_hook_rad or 0.0)
        why = f"{', '.join(hooks)} only hook(s) the object with the fingertip, closed past {limit:.0f} degrees"
        return PrefilterResult(False, fingers, r.link_names, why, r.wall_time_s)
    if len(fingers) < 2:
        why = "closes on air" if not fingers else f"only {fingers[0]} touches the object"
        return PrefilterResult(False, fingers, r.link_names, why, r.wall_time_s)
    for i, a in enumerate(fingers):
        for b in fingers[i + 1 :]:
            na, nb = np.array(by_finger[a]), np.array(by_finger[b])
            if float((na @ nb.T).min()) < OPPOSING_COS:
                return PrefilterResult(True, fingers, r.link_names, None, r.wall_time_s)
    return PrefilterResult(False, fingers, r.link_names, "no opposing contacts", r.wall_time_s)


def _hooks(hand, finger: str, links: set[str], joints: dict[str, float], max_rad: float | None) -> bool:
    """Whether ``finger`` (its innermost joint's name) is a revolute finger touching only with ``links`` beyond its
    innermost link after that joint turned more than ``max_rad`` from its open limit (``joints``: closed values)."""
    if max_rad is None or finger == "palm":
        return False
    spec = hand.joint(finger)
    if spec.kind != "revolute" or spec.child in links:
        return False
    ratio = next((r for m in hand.motors for name, r in m.couplings if name == finger), 1.0)
    open_limit = spec.lower if ratio > 0 else spec.upper  # the motor closes the joint away from this limit
    return abs(float(joints[finger]) - open_limit) > max_rad

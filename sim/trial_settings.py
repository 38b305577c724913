"""Every parameter of the dynamic grasping trial (seed Section III-A), in one frozen, documented object.

Units are SI: s, m, rad, N, N·m. Motor quantities (``v0``, ``tau_m``, ``breakaway_torque``) are in the motor's own
unit — rad/s and N·m for revolute fingers (Barrett), m/s and N for prismatic fingers (parallel jaw) — and ``None``
means "the hand's published nominal value" (see :mod:`sim.hands`).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace

from .errors import InvalidSettings


@dataclass(frozen=True)
class TrialSettings:
    """Dynamic-trial parameters; the defaults pass ``tests/physics`` and are benchmarked in
    ``benchmarks/trial_speed.py``."""

    # fmt: off
    # Integration.
    dt: float = 0.0005                # s; thin walls (the 80 g mug's 4 mm) need ≤ 1 ms (field notes); the BH8-280's
                                      # mesh links sliding on a box's faces need 0.5 ms to match the reference
                                      # (tests/physics: at 1 ms 4 of 6 box grasps dropped that the reference held)
    control_every: int = 20           # integration steps per closing-law update (controller at 1/(dt·N) = 100 Hz)
    detector: str = "ode"             # "ode" | "fcl" | "bullet" | "dart"; ODE is the one that handles every pair
    matrix_free: bool = False         # DART's matrix-free contact solver option (fast, creeps at rest)
    support_tol_m: float | None = 0.001   # object–table contact through the object's convex hull reduced within
                                          # this tolerance (exact for a plane up to it; None: the collision pieces)
    piece_tol_m: float | None = 0.001     # each collision piece's hull reduced within this for hand contacts
                                          # (None: as is); fewer vertices → fewer contacts → cheaper LCP

    # Closing law v = v0 (1 − τ/τm) (seed eq. 1).
    v0: float | None = None           # nominal closing speed of each motor (None: hand's value)
    tau_m: float | None = None        # torque limit of each motor (None: hand's value)
    squeeze_fraction: float = 0.02    # command at stall, × v0: a stalled motor keeps pushing with τm (servo limit)
    hold_torque_factor: float = 2.0   # × τm: torque a joint resists being pushed open with (not back-drivable);
                                      # a tripped break-away joint: × the largest limit its motor still gives
    backdrive_speed: float = 0.01     # × v0: opening speed at which a joint switches to holding
    coupling_gain: float = 20.0       # 1/s: coupled joints track their ratio to the motor's first joint
    breakaway: bool = True            # Barrett TorqueSwitch: proximal stops when blocked, distal keeps closing
    breakaway_torque: float | None = None   # load on the break-away joint that trips the clutch (None: hand's)
    breakaway_hold_s: float = 0.02    # s the break-away joint's load must stay at the torque to trip: a blocked
                                      # link, not the one-step impulse of a rigid touch (2 periods of the 100 Hz law,
                                      # so the trip does not depend on the law's rate; docs/breakaway.md)
    torque_split: str | None = None   # how each motor's τm reaches its joints: "load" (by the load each carries),
                                      # "even" (the same share each); None: the hand's (Barrett "load", the parallel
                                      # jaws "even"; docs/breakaway.md)
    target_joints: tuple[tuple[str, float], ...] = ()   # optional (joint name, target) pairs: closing stops there
    close_timeout_s: float = 2.0      # s of closing before the lift starts anyway
    stall_speed: float = 0.05         # motor speed (× v0) below which a motor counts as not moving
    stall_time_s: float = 0.05        # s a motor must be (nearly) still, at τm, or at its limits to count as stopped
    settle_s: float = 0.05            # s every motor must stay stopped before the lift starts
    end_when_decided: bool = True     # a dropped trial ends once its B and C can no longer change (sim.trial:
                                      # the hand a C limit away, the object still on the table, untouched), a
                                      # held one during the hold once the lifted object is still in the same
                                      # links' grip for a contact window; False (the reference): every trial runs
                                      # lift and hold to the end
    free_closing: str = "kinematic"   # "kinematic": the closing until a finger is one controller period from a
                                      # touch is swept, not simulated (nothing else moves then; the clock still
                                      # counts it); "simulated": every step of it is integrated (the reference)

    # Lift (trapezoidal velocity profile along world +Z) and hold.
    lift_height_m: float = 0.10
    lift_speed_m_s: float = 0.40
    lift_accel_m_s2: float = 4.0
    hold_s: float = 0.10

    # Contact and friction (None: the object's own values — set at ingest, see sim.objects for the defaults).
    mu_hand: float | None = None
    mu_table: float | None = None
    friction: str = "cone"            # "cone": Coulomb's cone (DART's pyramid with compensated coefficients, slide
                                      # onset within 1 % of μ fn in every direction, docs/friction.md); "pyramid":
                                      # DART's box as is (up to √2·μ fn on its diagonals; the model before issue 8)

    # Approach (issue 8): every trial starts with the open hand retreated along its −Z from the (perturbed) planned
    # pre-grasp and moves along +Z to it as a guarded move, stopping at the pre-grasp or when the net contact force on
    # the hand (what a wrist F/T sensor reads) stays above ``approach_max_force_n`` for ``approach_guard_s``; the
    # object is pushed if it is in the way. Only a retreat pose that already collides makes a trial infeasible.
    approach_distance_m: float = 0.05       # retreat along −Z of the hand (issue 8: "e.g. 5 cm")
    approach_speed_m_s: float = 0.05        # guarded-move speed (a slow Cartesian move; our choice, see README)
    approach_max_force_n: float = 5.0       # N; HERB's guarded move (personalrobotics/prpy, WAM MoveUntilTouch
                                            # max_force=5.0 N)
    approach_guard_s: float = 0.02          # s the force must stay above the threshold: rejects the one-step impulse
                                            # of a rigid first touch (≥ 2 controller periods at the defaults)
    approach_step_m: float = 0.002          # kinematic sweep step: the free part of the approach is not simulated
    use_grasp_targets: bool = False         # per-grasp target joint angles (Grasp.targets) bound the closing

    # Divergence bounds.
    max_object_speed_m_s: float = 3.0       # faster than this: flung
    max_object_distance_m: float = 0.5      # object COM farther than this from where it started: flung
    max_penetration_m: float = 0.01         # deeper contact than this: the solver lost it

    # Measures (seed III-B).
    c_limit_m: float = 0.05                 # L for position
    c_limit_rad: float = math.radians(30.0)  # L for orientation
    contact_window_s: float = 0.03          # B counts links touching the object during the final window
    # fmt: on

    def __post_init__(self) -> None:
        # JSON gives lists: normalise the target pairs to a hashable tuple of (name, float).
        object.__setattr__(self, "target_joints", tuple((str(k), float(v)) for k, v in self.target_joints))
        checks = [
            (1e-5 <= self.dt <= 0.01, "dt must be in [1e-5, 0.01] s"),
            (self.control_every >= 1, "control_every must be ≥ 1"),
            (self.detector in ("ode", "fcl", "bullet", "dart"), "detector must be ode|fcl|bullet|dart"),
            (self.v0 is None or self.v0 > 0, "v0 must be > 0"),
            (self.tau_m is None or self.tau_m > 0, "tau_m must be > 0"),
            (0 <= self.squeeze_fraction < 1, "squeeze_fraction must be in [0, 1)"),
            (self.close_timeout_s > 0 and self.hold_s >= 0, "timeouts must be positive"),
            (self.lift_height_m >= 0 and self.lift_speed_m_s > 0 and self.lift_accel_m_s2 > 0, "bad lift profile"),
            (self.mu_hand is None or self.mu_hand >= 0, "mu_hand must be ≥ 0"),
            (self.mu_table is None or self.mu_table >= 0, "mu_table must be ≥ 0"),
            (
                self.approach_distance_m >= 0
                and self.approach_speed_m_s > 0
                and self.approach_step_m > 0
                and self.approach_max_force_n > 0
                and self.approach_guard_s >= 0,
                "bad approach settings",
            ),
            (self.friction in ("cone", "pyramid"), "friction must be cone|pyramid"),
            (self.breakaway_hold_s >= 0, "breakaway_hold_s must be ≥ 0"),
            (self.torque_split in (None, "load", "even"), "torque_split must be load|even"),
            (self.free_closing in ("kinematic", "simulated"), "free_closing must be kinematic|simulated"),
            (self.c_limit_m > 0 and self.c_limit_rad > 0, "C limits must be > 0"),
        ]
        for ok, msg in checks:
            if not ok:
                raise InvalidSettings(msg)

    @property
    def control_dt(self) -> float:
        """Controller period (s)."""
        return self.dt * self.control_every

    def replace(self, **changes) -> TrialSettings:
        return replace(self, **changes)

    def effective_friction(self, mu_hand_object: float, mu_table_object: float) -> dict:
        """The friction a trial uses for an object whose own coefficients are ``mu_hand_object`` (hand–object) and
        ``mu_table_object`` (object–table): these settings' ``mu_hand`` / ``mu_table`` where given, else the
        object's. JSON-ready: ``{"mu_hand", "mu_table", "mu_hand_source", "mu_table_source", "model"}`` with sources
        ``"object"`` | ``"trial settings"`` and ``model`` = :attr:`friction`."""
        return {
            "mu_hand": float(mu_hand_object if self.mu_hand is None else self.mu_hand),
            "mu_table": float(mu_table_object if self.mu_table is None else self.mu_table),
            "mu_hand_source": "object" if self.mu_hand is None else "trial settings",
            "mu_table_source": "object" if self.mu_table is None else "trial settings",
            "model": self.friction,
        }

    def to_json(self) -> dict:
        d = asdict(self)
        d["target_joints"] = [list(p) for p in self.target_joints]
        return d

    @classmethod
    def profile(cls, name: str = "default", **changes) -> TrialSettings:
        """The named settings profile (:data:`PROFILES`) with ``changes`` applied on top.

        ``"default"``: the hand as built (Barrett break-away on, since the real BH8-280's cannot be disabled — seed
        footnote 8; fingers close until they stall or reach their limits). ``"paper"``: seed Section V-A — "we
        disabled the break-away function and set the target joint angles same as the ones used in the experiments",
        i.e. ``breakaway=False`` and each grasp's own target angles (``Grasp.targets``) bound the closing. Both keep
        the guarded approach of every trial.
        """
        if name not in PROFILES:
            raise InvalidSettings(f"unknown trial settings profile {name!r}; one of {', '.join(PROFILES)}")
        return cls(**{**PROFILES[name], **changes})

    @classmethod
    def reference(cls, **changes) -> TrialSettings:
        """The slow reference setting of the issue: dt 0.5 ms, controller every step (seed V-C used 0.2–0.5 ms), full
        collision pieces, every step of the closing simulated, every trial run to the end of its hold."""
        return cls(
            **{
                "dt": 0.0005,
                "control_every": 1,
                "matrix_free": False,
                "support_tol_m": None,
                "piece_tol_m": None,
                "free_closing": "simulated",
                "end_when_decided": False,
                **changes,
            }
        )


#: The named trial-settings profiles: field overrides of the :class:`TrialSettings` defaults (see
#: :meth:`TrialSettings.profile`).
PROFILES: dict[str, dict] = {
    "default": {},
    "paper": {"breakaway": False, "use_grasp_targets": True},  # seed Section V-A
}

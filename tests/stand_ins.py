"""Stand-ins shared by tests that need the shape of a result without running a simulation."""

from __future__ import annotations

from types import SimpleNamespace

from scipy.spatial.transform import Rotation

from sim.geometry import make_pose


def held_jaw_trial(**overrides) -> SimpleNamespace:
    """The fields of a :class:`sim.trial.TrialResult` that :mod:`sim.grasp_record` reads, for a parallel-jaw trial
    that held the object with both fingers (B 1, C 0.9); ``overrides`` replace any of them."""
    fields = dict(
        infeasible=False,
        infeasible_reason=None,
        diverged=None,
        measure_b=1.0,
        measure_c=0.9,
        lifted=True,
        contact_links=["left_finger", "right_finger"],
        approach_stop="pre-grasp",
        approach_shortfall_m=0.0,
        final_joints={"left_finger_joint": 0.011, "right_finger_joint": 0.012},
        object_pose_in_hand_final=make_pose([0.0, 0.0, 0.1], Rotation.from_rotvec([0.1, 0.0, 0.0])),
    )
    return SimpleNamespace(**{**fields, **overrides})

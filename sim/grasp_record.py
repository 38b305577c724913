"""Executable grasp records: what a planner needs to run a scored grasp, taken at evaluation time (no re-simulation).

Frames and units: every pose is a rigid transform in the **object mesh frame** (the mesh file's frame scaled to
metres, before any resting-pose transform), in metres. A pose is written three ways in one dict (:func:`pose_json`):
``matrix`` (4×4, row-major), ``position_m`` (x, y, z) and ``quaternion_xyzw`` (x, y, z, w, scalar **last** as in ROS
and scipy, sign chosen so w ≥ 0). Hand poses are ``T_obj_hand`` of the hand frame of :mod:`sim.hands.spec` (+Z =
approach); the object-in-hand pose is ``T_hand_obj``.

A grasp record (:func:`grasp_record`, one per candidate):

- ``grasp``: the hand pose where the fingers start closing (the candidate's planned pose, the seed's "pre-grasp" of
  Section III-A); ``pre_grasp``: the same pose ``approach_distance_m`` back along its −Z, where the trials' guarded
  approach starts (:mod:`sim.trial`); ``approach_direction``: the hand's +Z as a unit vector in the object frame;
  ``standoff_m``: distance from the palm face centre (``HandSpec.palm_z_m`` along +Z) along the approach to the
  object surface at ``grasp`` (null when that ray misses the object);
- ``lift``: the direction (object frame) and distance the trials lift the hand after closing (world +Z);
- ``joint_names`` (the hand description's joint order: JSON objects may come back reordered, e.g. from JSONB),
  ``preshape`` (the preshape DOFs) and ``pre_grasp_joints`` (every joint by name at the start: rad / m), with
  ``pre_grasp_width_m`` for a parallel jaw (:func:`gripper_width`);
- ``nominal``: the nominal (unperturbed) trial's outcome (:func:`trial_outcome`): ``final_joints`` after lift and
  hold, ``final_width_m`` (jaw), ``object_pose_in_hand_final`` (``T_hand_obj``) and ``hand_pose_final``
  (``T_obj_hand`` = its inverse), ``contact_links``, ``lifted``, B and C, how the approach stopped; or null when no
  dynamic trial ran (the static pre-filter stopped the candidate).

Per trial (optional, :func:`trial_record`): the perturbed hand pose ``Δ @ T_obj_hand`` and the same outcome fields.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

from .approach import offset_along_approach
from .geometry import invert
from .grasp import Grasp
from .hands.spec import HandSpec

#: Bumped when a field changes meaning (readers check it).
RECORD_VERSION = 1
FRAME_NOTE = "object mesh frame, m; hand poses T_obj_hand, object-in-hand T_hand_obj; quaternions (x, y, z, w)"


def pose_json(T: np.ndarray) -> dict[str, list]:
    """A rigid transform as ``{"matrix": 4×4, "position_m": [3], "quaternion_xyzw": [4] (w ≥ 0)}``."""
    T = np.asarray(T, float)
    q = Rotation.from_matrix(T[:3, :3]).as_quat()  # scipy: (x, y, z, w)
    if q[3] < 0:
        q = -q
    return {"matrix": T.tolist(), "position_m": T[:3, 3].tolist(), "quaternion_xyzw": [float(v) for v in q]}


def pose_from_json(pose: dict[str, Any]) -> np.ndarray:
    """The 4×4 matrix of a :func:`pose_json` dict."""
    return np.asarray(pose["matrix"], float)


def gripper_width(hand: HandSpec, joints: dict[str, float]) -> float | None:
    """The gap between the pads (m) of a parallel jaw — a hand whose preshape DOF is ``opening`` and whose finger
    joints are prismatic, each the distance of one pad from the centre plane (:mod:`sim.hands.parallel_jaw`) — from
    its joint values; None for other hands."""
    fingers = [hand.joint(n) for n in hand.finger_joint_names()]
    if "opening" not in hand.preshape_dofs or not fingers or any(j.kind != "prismatic" for j in fingers):
        return None
    return float(sum(float(joints.get(j.name, 0.0)) for j in fingers))


def palm_standoff(mesh: trimesh.Trimesh | None, hand: HandSpec, T_obj_hand: np.ndarray) -> float | None:
    """Distance (m) from the palm face centre along the approach (+Z) to the first hit on ``mesh`` (object frame),
    or None when the ray misses it (or there is no mesh)."""
    if mesh is None:
        return None
    T = np.asarray(T_obj_hand, float)
    z = T[:3, 2]
    origin = T[:3, 3] + hand.palm_z_m * z
    hits, _, _ = mesh.ray.intersects_location(origin[None, :], z[None, :], multiple_hits=True)
    if len(hits) == 0:
        return None
    t = (np.asarray(hits) - origin) @ z
    t = t[t >= 0.0]
    return float(t.min()) if len(t) else None


def trial_outcome(hand: HandSpec, result: Any) -> dict[str, Any]:
    """The final state of one trial (a :class:`sim.trial.TrialResult`). For a diverged or infeasible trial the final
    pose and joints are null (there is no meaningful end state) and ``failure`` says why."""
    failed = bool(result.infeasible) or result.diverged is not None
    failure = (
        f"infeasible: {result.infeasible_reason or 'retreat pose collides'}"
        if result.infeasible
        else (f"diverged: {result.diverged}" if result.diverged is not None else None)
    )
    out: dict[str, Any] = {
        "failure": failure,
        "measure_b": float(result.measure_b),
        "measure_c": float(result.measure_c),
        "lifted": bool(result.lifted),
        "contact_links": list(result.contact_links),
        "approach_stop": result.approach_stop,
        "approach_shortfall_m": float(result.approach_shortfall_m),
        "final_joints": None,
        "final_width_m": None,
        "object_pose_in_hand_final": None,
        "hand_pose_final": None,
    }
    if not failed:
        joints = {k: float(v) for k, v in result.final_joints.items()}
        T_hand_obj = np.asarray(result.object_pose_in_hand_final, float)
        out.update(
            final_joints=joints,
            final_width_m=gripper_width(hand, joints),
            object_pose_in_hand_final=pose_json(T_hand_obj),
            hand_pose_final=pose_json(invert(T_hand_obj)),
        )
    return out


def grasp_record(
    hand: HandSpec,
    grasp: Grasp,
    *,
    mesh: trimesh.Trimesh | None,
    T_world_obj: np.ndarray,
    approach_distance_m: float,
    lift_height_m: float,
    nominal: Any | None = None,
) -> dict[str, Any]:
    """The executable record of one candidate (module docstring). ``mesh`` is the object's mesh (object frame, m;
    None: no standoff), ``T_world_obj`` its resting pose, ``nominal`` the nominal trial's result or None if none
    ran (then ``nominal`` is null)."""
    T = np.asarray(grasp.pose, float)
    pre_joints = {k: float(v) for k, v in hand.initial_joint_positions(grasp.joints).items()}
    up_obj = np.asarray(T_world_obj, float)[:3, :3].T @ np.array([0.0, 0.0, 1.0])
    return {
        "version": RECORD_VERSION,
        "frame": FRAME_NOTE,
        "hand": hand.name,
        "pre_grasp": pose_json(offset_along_approach(T, -approach_distance_m)),
        "grasp": pose_json(T),
        "approach_direction": [float(v) for v in T[:3, 2]],
        "approach_distance_m": float(approach_distance_m),
        "standoff_m": palm_standoff(mesh, hand, T),
        "lift": {"direction": [float(v) for v in up_obj], "distance_m": float(lift_height_m)},
        "joint_names": list(hand.joint_names),
        "preshape": {k: float(v) for k, v in hand.resolve_joints(grasp.joints).items()},
        "pre_grasp_joints": pre_joints,
        "pre_grasp_width_m": gripper_width(hand, pre_joints),
        "nominal": None if nominal is None else trial_outcome(hand, nominal),
    }


def trial_record(hand: HandSpec, grasp: Grasp, perturbation: np.ndarray | None, result: Any) -> dict[str, Any]:
    """One trial's record: the hand pose it started closing from (``Δ @ T_obj_hand``; the planned pose for the
    nominal trial, ``perturbation`` None) and its outcome (:func:`trial_outcome`)."""
    T = np.asarray(grasp.pose, float)
    if perturbation is not None:
        T = np.asarray(perturbation, float) @ T
    return {"hand_pose": pose_json(T), **trial_outcome(hand, result)}

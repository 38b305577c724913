"""Scored grasp sets in the formats other tools read: ACRONYM HDF5, GraspGen JSON and ``moveit_msgs/Grasp`` messages
(pure writers and the readers the round-trip tests use; the database side is ``service.exports``).

**Gripper frames.** Our poses are ``T_obj_hand`` of the hand frame of :mod:`sim.hands.spec` in the object mesh frame
(m). Each format expects the pose of *its* gripper frame, ``T_obj_gripper = T_obj_hand @ T_hand_gripper``
(:func:`gripper_frame`):

- ACRONYM / GraspGen (NVlabs; ``world_T_gripper = world_T_mesh · T``): the Franka gripper base frame with +Z the
  approach and the fingers closing along ±X, fingertips about 0.11 m out. Our parallel-jaw hand frame *is* that frame
  (``sim.hands.parallel_jaw``: panda_hand turned +90° about Z, tested against ACRONYM's gripper marker), so
  ``T_hand_gripper`` is the identity and ``gripper/type`` is ``panda``. The Barrett has no ACRONYM frame: its grasps
  are written in the published HERB ``hand_base`` frame (``T_HAND_BASE``, +Z approach, F3 on +Y) with
  ``gripper/type`` ``barrett``. Other hands: their own hand frame, ``gripper/type`` = the hand's name.
- MoveIt (``moveit_msgs/Grasp``): ``grasp_pose`` is the pose of the hand's published root link — Franka
  ``panda_hand`` (``T_HAND_PANDA``), HERB ``hand_base`` — the link a MoveIt end effector is usually attached to.

**Qualities** (ACRONYM ``grasps/qualities/graspset/…``, GraspGen ``grasps/qualities``): ``DbU``, ``DcU`` (means over
the perturbed trials) with ``DbU_se`` / ``DcU_se`` and ``DbU_ci95`` / ``DcU_ci95`` (mean ± 1.96·SE clipped to [0, 1],
shape (N, 2)), ``p`` (success probability) with ``p_ci95`` (its Wilson 95 % interval), the nominal trial's ``Db``,
``Dc``, and ``trials_run``; NaN where a value is missing. ``object_in_gripper`` (ACRONYM
``grasps/qualities/flex/object_in_gripper`` 0/1, GraspGen booleans) is 1 when the *nominal* trial held the object
(Measure B > 0: still in the hand after the lift), like ACRONYM's one simulated shake per grasp.
"""

from __future__ import annotations

import io
import math
from dataclasses import dataclass
from typing import Any, BinaryIO

import numpy as np
from scipy.spatial.transform import Rotation

from .errors import InvalidGrasp
from .geometry import invert

#: 95 % normal quantile for the DbU/DcU intervals (mean ± Z95·SE).
Z95 = 1.959963984540054


@dataclass(frozen=True)
class GripperFrame:
    """A published gripper frame: its ``name`` and its pose ``T_hand_frame`` in our hand frame (m)."""

    name: str
    T_hand_frame: np.ndarray
    source: str


def gripper_frame(hand: str, target: str) -> GripperFrame:
    """The frame the ``target`` format (``"acronym"`` — also GraspGen — or ``"moveit"``) expects for ``hand``."""
    if target not in ("acronym", "moveit"):
        raise ValueError(f"unknown export target {target!r} (acronym | moveit)")
    if hand == "parallel_jaw":
        from .hands.frames import root_link_pose

        T_HAND_PANDA = root_link_pose("parallel_jaw")

        if target == "acronym":
            return GripperFrame(
                "panda", np.eye(4), "ACRONYM gripper frame = our jaw hand frame (franka_hand.hand.toml)"
            )
        return GripperFrame("panda_hand", T_HAND_PANDA, "franka_description panda_hand (franka_hand.hand.toml)")
    if hand == "barrett":
        from .hands.frames import root_link_pose

        return GripperFrame("hand_base", root_link_pose("barrett"), "HERB bh280.urdf.xacro hand_base (bh280.hand.toml)")
    return GripperFrame("hand", np.eye(4), "the hand's own frame (sim.hands.spec)")


def acronym_gripper_type(hand: str) -> str:
    """``gripper/type`` of an ACRONYM file written for ``hand``."""
    return "panda" if hand == "parallel_jaw" else hand


@dataclass(frozen=True)
class ExportGrasp:
    """One ranked grasp: ``pose`` T_obj_hand (4×4, m), preshape ``joints``, the stored scores (``db``, ``dc``,
    ``dbu``, ``dbu_se``, ``dcu``, ``dcu_se``, ``p_success``, ``p_success_lo``, ``p_success_hi``, ``trials_run``;
    None when missing) and the executable ``record`` (:mod:`sim.grasp_record`; None for grasps evaluated before
    records existed)."""

    rank: int
    candidate_index: int
    pose: np.ndarray
    joints: dict[str, float]
    scores: dict[str, float | None]
    record: dict[str, Any] | None = None


@dataclass(frozen=True)
class ExportSet:
    """A grasp set and its object, as the writers need it (SI units; the object file is the canonical mesh in metres,
    so ``object_scale`` is 1)."""

    grasp_set_id: int
    job_id: str
    hand: str
    object_name: str
    object_file: str
    object_mass_kg: float
    grasps: list[ExportGrasp]
    object_scale: float = 1.0
    object_mu_hand: float | None = None
    object_com_m: list[float] | None = None
    object_inertia_kgm2: list[list[float]] | None = None
    object_volume_m3: float | None = None

    @property
    def frame_id(self) -> str:
        """The object's frame name in exported messages (``object_<name>``)."""
        return f"object_{self.object_name}"


# ---------------------------------------------------------------------------------------------------- qualities
def _num(v: float | None) -> float:
    return float("nan") if v is None else float(v)


def _ci95(mean: float | None, se: float | None) -> tuple[float, float]:
    if mean is None or se is None:
        return float("nan"), float("nan")
    return max(0.0, mean - Z95 * se), min(1.0, mean + Z95 * se)


def qualities(grasps: list[ExportGrasp]) -> dict[str, np.ndarray]:
    """The quality arrays of the module docstring, one row per grasp (float64; NaN = missing)."""
    sc = [g.scores for g in grasps]
    out = {
        "DbU": np.array([_num(s.get("dbu")) for s in sc]),
        "DbU_se": np.array([_num(s.get("dbu_se")) for s in sc]),
        "DbU_ci95": np.array([_ci95(s.get("dbu"), s.get("dbu_se")) for s in sc]).reshape(-1, 2),
        "DcU": np.array([_num(s.get("dcu")) for s in sc]),
        "DcU_se": np.array([_num(s.get("dcu_se")) for s in sc]),
        "DcU_ci95": np.array([_ci95(s.get("dcu"), s.get("dcu_se")) for s in sc]).reshape(-1, 2),
        "p": np.array([_num(s.get("p_success")) for s in sc]),
        "p_ci95": np.array([(_num(s.get("p_success_lo")), _num(s.get("p_success_hi"))) for s in sc]).reshape(-1, 2),
        "Db": np.array([_num(s.get("db")) for s in sc]),
        "Dc": np.array([_num(s.get("dc")) for s in sc]),
        "trials_run": np.array([_num(s.get("trials_run")) for s in sc]),
    }
    return out


def object_in_gripper(grasps: list[ExportGrasp]) -> np.ndarray:
    """(N,) bool: the nominal trial held the object (B > 0)."""
    return np.array([(g.scores.get("db") or 0.0) > 0.0 for g in grasps], dtype=bool)


def gripper_transforms(export: ExportSet, target: str) -> np.ndarray:
    """(N, 4, 4) ``T_obj_gripper`` of every grasp for ``target`` (:func:`gripper_frame`)."""
    T_hg = gripper_frame(export.hand, target).T_hand_frame
    return np.array([np.asarray(g.pose, float) @ T_hg for g in export.grasps], dtype=np.float64).reshape(-1, 4, 4)


def hand_poses(transforms: np.ndarray, hand: str, target: str) -> np.ndarray:
    """Our ``T_obj_hand`` back from exported gripper poses (the inverse of :func:`gripper_transforms`)."""
    T_gh = invert(gripper_frame(hand, target).T_hand_frame)
    return np.array([np.asarray(T, float) @ T_gh for T in transforms]).reshape(-1, 4, 4)


# ------------------------------------------------------------------------------------------------------ ACRONYM
def write_acronym(target: str | BinaryIO, export: ExportSet) -> None:
    """The set as an ACRONYM-layout HDF5 file (a path or a writable binary file object): ``grasps/transforms``
    (N,4,4) in the ACRONYM gripper frame, ``grasps/qualities/flex/object_in_gripper``, ``grasps/qualities/graspset/…``
    (module docstring), ``grasps/rank`` and ``grasps/candidate_index``, ``grasps/preshape/<dof>`` (per grasp),
    ``gripper/type``, ``gripper/configuration`` (one finger's opening, m, when every jaw grasp has the same
    opening), ``object/file``, ``object/scale``, ``object/mass`` and, when known, ``object/friction``,
    ``object/com``, ``object/inertia``, ``object/volume``, ``object/density``."""
    import h5py

    gs = export.grasps
    with h5py.File(target, "w") as fh:
        fh.create_dataset("grasps/transforms", data=gripper_transforms(export, "acronym"))
        fh.create_dataset("grasps/qualities/flex/object_in_gripper", data=object_in_gripper(gs).astype(np.int64))
        for name, values in qualities(gs).items():
            fh.create_dataset(f"grasps/qualities/graspset/{name}", data=values)
        fh.create_dataset("grasps/rank", data=np.array([g.rank for g in gs], dtype=np.int64))
        fh.create_dataset("grasps/candidate_index", data=np.array([g.candidate_index for g in gs], dtype=np.int64))
        for dof in sorted({k for g in gs for k in g.joints}):
            fh.create_dataset(f"grasps/preshape/{dof}", data=np.array([_num(g.joints.get(dof)) for g in gs]))
        fh["gripper/type"] = np.bytes_(acronym_gripper_type(export.hand))
        openings = {g.joints.get("opening") for g in gs}
        if export.hand == "parallel_jaw" and len(openings) == 1 and None not in openings:
            fh["gripper/configuration"] = np.array([float(openings.pop() or 0.0) / 2.0])
        fh["object/file"] = np.bytes_(export.object_file)
        fh["object/scale"] = float(export.object_scale)
        fh["object/mass"] = float(export.object_mass_kg)
        if export.object_mu_hand is not None:
            fh["object/friction"] = float(export.object_mu_hand)
        if export.object_com_m is not None:
            fh["object/com"] = np.asarray(export.object_com_m, float)
        if export.object_inertia_kgm2 is not None:
            fh["object/inertia"] = np.asarray(export.object_inertia_kgm2, float)
        if export.object_volume_m3:
            fh["object/volume"] = float(export.object_volume_m3)
            fh["object/density"] = float(export.object_mass_kg) / float(export.object_volume_m3)


def acronym_bytes(export: ExportSet) -> bytes:
    """:func:`write_acronym` into memory."""
    buf = io.BytesIO()
    write_acronym(buf, export)
    return buf.getvalue()


# ------------------------------------------------------------------------------------------------------ GraspGen
def graspgen_dict(export: ExportSet) -> dict[str, Any]:
    """The GraspGen grasp file: ``{"object": {"file", "scale"}, "grasps": {"transforms", "object_in_gripper"}}``
    (real booleans: its loader indexes with the mask) plus ``grasps.qualities`` (module docstring; NaN → null),
    ``grasps.rank``, ``grasps.candidate_index`` and ``gripper`` {``type``, ``frame``}."""

    def clean(a: np.ndarray) -> list:
        return [clean(x) if isinstance(x, np.ndarray) else (None if math.isnan(x) else float(x)) for x in a]

    return {
        "object": {"file": export.object_file, "scale": float(export.object_scale), "mass": export.object_mass_kg},
        "gripper": {"type": acronym_gripper_type(export.hand), "frame": gripper_frame(export.hand, "acronym").name},
        "grasps": {
            "transforms": gripper_transforms(export, "acronym").tolist(),
            "object_in_gripper": [bool(b) for b in object_in_gripper(export.grasps)],
            "qualities": {k: clean(v) for k, v in qualities(export.grasps).items()},
            "rank": [g.rank for g in export.grasps],
            "candidate_index": [g.candidate_index for g in export.grasps],
        },
    }


def read_graspgen(data: dict[str, Any], hand: str) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]:
    """``(T_obj_hand (N,4,4), object_in_gripper (N,) bool, qualities)`` of a GraspGen grasp file written for
    ``hand`` (poses back in our hand frame; qualities as float arrays, null → NaN)."""
    try:
        grasps = data["grasps"]
        transforms = np.asarray(grasps["transforms"], dtype=float).reshape(-1, 4, 4)
        flags = np.asarray(grasps["object_in_gripper"])
    except (KeyError, TypeError, ValueError) as exc:
        raise InvalidGrasp(f"not a GraspGen grasp file: {exc}") from exc
    if flags.size and flags.dtype != bool:
        raise InvalidGrasp("GraspGen object_in_gripper must be booleans (0/1 integers would index rows)")
    flags = flags.astype(bool)

    def nan(x: Any) -> Any:
        return [nan(y) for y in x] if isinstance(x, list) else (np.nan if x is None else x)

    q = {k: np.asarray(nan(v), dtype=float) for k, v in (grasps.get("qualities") or {}).items()}
    return hand_poses(transforms, hand, "acronym"), flags, q


# -------------------------------------------------------------------------------------------------------- MoveIt
def _pose_msg(T: np.ndarray) -> dict[str, Any]:
    x, y, z, w = Rotation.from_matrix(np.asarray(T, float)[:3, :3]).as_quat()
    if w < 0:
        x, y, z, w = -x, -y, -z, -w
    p = np.asarray(T, float)[:3, 3]
    return {
        "position": {"x": float(p[0]), "y": float(p[1]), "z": float(p[2])},
        "orientation": {"x": float(x), "y": float(y), "z": float(z), "w": float(w)},
    }


def _vector(frame: str, v: Any) -> dict[str, Any]:
    return {"header": {"frame_id": frame}, "vector": {"x": float(v[0]), "y": float(v[1]), "z": float(v[2])}}


def _posture(frame: str, names: list[str], positions: list[float] | None, t_s: int) -> dict[str, Any]:
    points = (
        []
        if positions is None
        else [
            {
                "positions": positions,
                "velocities": [],
                "accelerations": [],
                "effort": [],
                "time_from_start": {"sec": t_s, "nanosec": 0},
            }
        ]
    )
    return {"header": {"frame_id": frame}, "joint_names": names, "points": points}


def moveit_grasps(export: ExportSet, pre_grasp_joints: list[dict[str, float]]) -> list[dict[str, Any]]:
    """A list of ``moveit_msgs/Grasp`` messages as JSON (ROS 2 field names; ROS 1 differs only in
    ``time_from_start`` {secs, nsecs}), one per grasp in rank order:

    - ``grasp_pose``: the hand's root link (:func:`gripper_frame` ``"moveit"``) in the object frame
      (``header.frame_id`` = :attr:`ExportSet.frame_id`), orientation (x, y, z, w);
    - ``pre_grasp_approach``: +Z of that link over the record's ``approach_distance_m`` (min = desired: the distance
      the trials approached over); ``post_grasp_retreat``: the trials' lift (world +Z, in the object frame);
      ``post_place_retreat``: back out along −Z;
    - ``pre_grasp_posture``: every hand joint at the pre-grasp (``pre_grasp_joints[i]``, the hand's joint names in
      the record's ``joint_names`` order);
      ``grasp_posture``: the nominal trial's final joints in the same order (no points when it has none);
    - ``grasp_quality``: the success probability p (DbU when p is missing, 0 when both are); ``max_contact_force`` 0
      (not limited);
      ``allowed_touch_objects``: the object.
    """
    frame = gripper_frame(export.hand, "moveit")
    out = []
    for g, pre in zip(export.grasps, pre_grasp_joints, strict=True):
        rec = g.record or {}
        names = [n for n in rec.get("joint_names") or sorted(pre) if n in pre]
        nominal = rec.get("nominal") or {}
        final = nominal.get("final_joints")
        approach = float(rec.get("approach_distance_m") or 0.0)
        lift = rec.get("lift") or {}
        quality = g.scores.get("p_success")
        quality = g.scores.get("dbu") if quality is None else quality
        out.append(
            {
                "id": f"graspset-{export.grasp_set_id}-rank-{g.rank}",
                "pre_grasp_posture": _posture(frame.name, names, [float(pre[n]) for n in names], 0),
                "grasp_posture": _posture(
                    frame.name, names, None if final is None else [float(final.get(n, pre[n])) for n in names], 1
                ),
                "grasp_pose": {
                    "header": {"frame_id": export.frame_id},
                    "pose": _pose_msg(np.asarray(g.pose, float) @ frame.T_hand_frame),
                },
                "grasp_quality": 0.0 if quality is None else float(quality),  # a float64 field: no null
                "pre_grasp_approach": {
                    "direction": _vector(frame.name, (0.0, 0.0, 1.0)),
                    "desired_distance": approach,
                    "min_distance": approach,
                },
                "post_grasp_retreat": {
                    "direction": _vector(export.frame_id, lift.get("direction") or (0.0, 0.0, 1.0)),
                    "desired_distance": float(lift.get("distance_m") or 0.0),
                    "min_distance": float(lift.get("distance_m") or 0.0),
                },
                "post_place_retreat": {
                    "direction": _vector(frame.name, (0.0, 0.0, -1.0)),
                    "desired_distance": approach,
                    "min_distance": approach,
                },
                "max_contact_force": 0.0,
                "allowed_touch_objects": [export.frame_id],
            }
        )
    return out


def read_moveit(messages: list[dict[str, Any]], hand: str) -> list[tuple[np.ndarray, float | None]]:
    """``(T_obj_hand, grasp_quality)`` of each ``moveit_msgs/Grasp`` JSON message written for ``hand``."""
    T_gh = invert(gripper_frame(hand, "moveit").T_hand_frame)
    out = []
    for m in messages:
        pose = m["grasp_pose"]["pose"]
        o, p = pose["orientation"], pose["position"]
        T = np.eye(4)
        T[:3, :3] = Rotation.from_quat([o["x"], o["y"], o["z"], o["w"]]).as_matrix()
        T[:3, 3] = [p["x"], p["y"], p["z"]]
        out.append((T @ T_gh, m.get("grasp_quality")))
    return out

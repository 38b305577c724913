"""Grasp files: our JSON grasp file and ACRONYM-style HDF5 (NVlabs/acronym), read and written.

**Our JSON** — a list of grasps, each ``{"pose": 4×4 T_obj_hand, "joints": {name: value}}`` (optionally
``"targets": {finger joint: value}``, the per-grasp target joint angles of seed Section V-A): ``pose`` is the hand
frame in the object mesh frame (metres, +Z = approach), ``joints`` the hand's preshape DOFs (Barrett ``spread`` in
rad, parallel-jaw ``opening`` = the gap between the pads in m); missing names take the hand's defaults. A file
holding one such object (not in a list) is one grasp.

**ACRONYM HDF5** — ``grasps/transforms`` (N,4,4) float64: the Franka gripper base frame in the *scaled* object mesh
frame (+Z approach, fingers close along ±X — the same as our parallel-jaw hand frame); ``object/scale`` multiplies
the raw mesh vertices; ``gripper/configuration`` (1,) is the opening of *each* finger in m (0.04 = fully open), so
our ``opening`` is twice it. ``grasps/qualities/flex/object_in_gripper`` (N,) holds 0/1 success flags. Files
graspset exports (:mod:`sim.grasp_export`) add ``grasps/qualities/graspset/…`` and per-grasp ``grasps/preshape/<dof>``;
a ``gripper/type`` of ``barrett`` means the poses are of the HERB ``hand_base`` frame, and they are read back into our
Barrett hand frame.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import InvalidGrasp
from .grasp import Grasp


class TooManyGrasps(InvalidGrasp):
    """A grasp file that holds (or declares, for an HDF5 dataset) more grasps or values than the reader's limit."""


HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"
HDF5_SUFFIXES = (".h5", ".hdf5", ".hdf")


@dataclass(frozen=True)
class AcronymGrasps:
    """The contents of an ACRONYM-style file that matter to us."""

    grasps: list[Grasp]
    object_scale: float = 1.0  # multiply raw mesh vertices by this to get the frame the poses are in
    object_file: str | None = None
    gripper_type: str | None = None
    success: np.ndarray | None = field(default=None, repr=False)  # (N,) 0/1 from object_in_gripper, if present
    # every dataset under grasps/qualities by its path below it ("flex/object_in_gripper", "graspset/DbU", …)
    qualities: dict[str, np.ndarray] = field(default_factory=dict, repr=False)


def is_hdf5(path: str | Path) -> bool:
    """True if the file starts with the HDF5 signature."""
    with open(path, "rb") as fh:
        return fh.read(8) == HDF5_SIGNATURE


def _finite_map(entry: dict, key: str, names: str, what: str, where: str) -> dict[str, float]:
    """``entry[key]`` (optional) as a name → finite number mapping, or :class:`InvalidGrasp` naming the defect."""
    raw = entry.get(key) or {}
    if not isinstance(raw, dict):
        raise InvalidGrasp(f"{where}: '{key}' must be an object mapping {names} names to numbers")
    try:
        values = {str(k): float(v) for k, v in raw.items()}
    except (TypeError, ValueError) as exc:
        raise InvalidGrasp(f"{where}: {what} values must be numbers ({exc})") from exc
    if not all(math.isfinite(v) for v in values.values()):
        raise InvalidGrasp(f"{where}: {what} values must be finite")
    return values


def _grasp_from_entry(entry: object, where: str) -> Grasp:
    if not isinstance(entry, dict) or "pose" not in entry:
        raise InvalidGrasp(f"{where}: expected an object with a 'pose' (4×4) and optional 'joints'")
    values = _finite_map(entry, "joints", "preshape DOF", "joint", where)
    target_values = _finite_map(entry, "targets", "finger joint", "target", where)
    try:
        pose = np.asarray(entry["pose"], dtype=float)
        return Grasp(pose=pose, joints=values, targets=target_values)
    except (TypeError, ValueError) as exc:
        raise InvalidGrasp(f"{where}: bad pose: {exc}") from exc


def read_json_grasps(path: str | Path, *, max_grasps: int | None = None) -> list[Grasp]:
    """Grasps from our JSON grasp file (a list of grasp objects, or one grasp object); a list longer than
    ``max_grasps`` is :class:`TooManyGrasps` before any grasp is built."""
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InvalidGrasp(f"cannot read grasp file {path}: {exc}") from exc
    if isinstance(data, dict):
        return [_grasp_from_entry(data, f"{path}")]
    if not isinstance(data, list):
        raise InvalidGrasp(f"{path}: expected a JSON list of grasps or one grasp object")
    if max_grasps is not None and len(data) > max_grasps:
        raise TooManyGrasps(f"{path}: {len(data)} grasps; at most {max_grasps} per file")
    return [_grasp_from_entry(entry, f"{path}[{i}]") for i, entry in enumerate(data)]


def _text(value: object) -> str:
    if isinstance(value, np.ndarray):
        value = value.item() if value.shape == () else value.tolist()
    if isinstance(value, (bytes, np.bytes_)):
        return bytes(value).decode("utf-8", "replace")
    return str(value)


#: Largest element count of a per-file HDF5 dataset (``object/*``, ``gripper/*``): a few values in practice.
MAX_SMALL_DATASET = 4096
#: A per-grasp dataset (``grasps/qualities/…``, ``grasps/preshape/…``) may hold this many values per grasp.
MAX_VALUES_PER_GRASP = 16


def _declared(path: str | Path, fh, name: str, limit: int | None, what: str):
    """The dataset ``name`` after checking its *declared* element count (from the file's metadata, before any data
    is read or decompressed) against ``limit`` (None: no limit)."""
    ds = fh[name]
    size = int(getattr(ds, "size", 0) or 0)
    if limit is not None and size > limit:
        raise TooManyGrasps(f"{path}: {name} declares {size} values ({getattr(ds, 'shape', '?')}); {what}")
    return ds


def read_acronym(path: str | Path, *, max_grasps: int | None = None) -> AcronymGrasps:
    """Read an ACRONYM-style HDF5 grasp file (``grasps/transforms``, ``object/scale``, ``gripper/configuration``).

    With ``max_grasps``, every dataset's declared size is checked before it is read: ``grasps/transforms`` at most
    ``max_grasps`` × 4 × 4, per-grasp datasets at most :data:`MAX_VALUES_PER_GRASP` values per grasp, the rest at
    most :data:`MAX_SMALL_DATASET` values (:class:`TooManyGrasps` otherwise), so a file declaring an enormous
    dataset costs nothing to refuse."""
    import h5py

    try:
        fh = h5py.File(path, "r")
    except OSError as exc:
        raise InvalidGrasp(f"cannot open HDF5 grasp file {path}: {exc}") from exc
    with fh:
        if "grasps/transforms" not in fh:
            raise InvalidGrasp(f"{path}: no 'grasps/transforms' dataset (not an ACRONYM-style grasp file)")
        bounded = max_grasps is not None
        limit_t = 16 * max_grasps if max_grasps is not None else None
        limit_g = MAX_VALUES_PER_GRASP * max_grasps if max_grasps is not None else None
        per_file = MAX_SMALL_DATASET if bounded else None
        small = f"at most {MAX_SMALL_DATASET} values"
        many = f"at most {MAX_VALUES_PER_GRASP} values for each of at most {max_grasps} grasps"
        ds_t = _declared(path, fh, "grasps/transforms", limit_t, f"at most {max_grasps} grasps (×4×4) per file")
        if not isinstance(ds_t, h5py.Dataset):
            raise InvalidGrasp(f"{path}: grasps/transforms is not a dataset")
        transforms = np.asarray(ds_t[()], dtype=float)
        if transforms.ndim != 3 or transforms.shape[1:] != (4, 4):
            raise InvalidGrasp(f"{path}: grasps/transforms has shape {transforms.shape}, expected (N, 4, 4)")
        for name in ("object/scale", "object/file", "gripper/type", "gripper/configuration"):
            if name in fh:
                if not isinstance(fh[name], h5py.Dataset):
                    raise InvalidGrasp(f"{path}: {name} is not a dataset")
                _declared(path, fh, name, per_file, small)
        scale = float(np.asarray(fh["object/scale"][()]).reshape(-1)[0]) if "object/scale" in fh else 1.0
        if not math.isfinite(scale) or scale <= 0:
            raise InvalidGrasp(f"{path}: object/scale must be a positive number, not {scale}")
        object_file = _text(fh["object/file"][()]) if "object/file" in fh else None
        gripper_type = _text(fh["gripper/type"][()]) if "gripper/type" in fh else None
        joints: dict[str, float] = {}
        if "gripper/configuration" in fh:
            cfg = np.asarray(fh["gripper/configuration"][()], dtype=float).reshape(-1)
            if cfg.size:
                joints["opening"] = 2.0 * float(cfg[0])
        qualities: dict[str, np.ndarray] = {}
        if "grasps/qualities" in fh:
            names: list[str] = []
            fh["grasps/qualities"].visititems(
                lambda name, item: names.append(name) if isinstance(item, h5py.Dataset) else None
            )
            for name in names:
                ds = _declared(path, fh, f"grasps/qualities/{name}", limit_g, many)
                qualities[name] = np.asarray(ds[()])
        key = "flex/object_in_gripper"
        success = qualities[key].astype(int) if key in qualities else None
        preshape = {}
        if "grasps/preshape" in fh:
            for dof in fh["grasps/preshape"]:
                ds = _declared(path, fh, f"grasps/preshape/{dof}", limit_g, many)
                preshape[dof] = np.asarray(ds[()], float)
    T_gripper_hand = _gripper_to_hand(gripper_type)
    grasps = []
    for i, T in enumerate(transforms):
        per_grasp = {dof: float(v[i]) for dof, v in preshape.items() if i < len(v) and math.isfinite(v[i])}
        try:
            grasps.append(Grasp(pose=T @ T_gripper_hand, joints={**joints, **per_grasp}))
        except ValueError as exc:
            raise InvalidGrasp(f"{path}: grasps/transforms[{i}]: {exc}") from exc
    return AcronymGrasps(
        grasps=grasps,
        object_scale=scale,
        object_file=object_file,
        gripper_type=gripper_type,
        success=success,
        qualities=qualities,
    )


def _gripper_to_hand(gripper_type: str | None) -> np.ndarray:
    """Our hand frame in the frame of an ACRONYM file's ``gripper/type``: the identity for ``panda`` (ACRONYM's
    gripper frame is our parallel-jaw hand frame) and unknown types; HERB ``hand_base`` → our Barrett hand frame."""
    if gripper_type == "barrett":
        from .geometry import invert
        from .hands.frames import root_link_pose

        return invert(root_link_pose("barrett"))
    return np.eye(4)


def read_grasps(path: str | Path) -> list[Grasp]:
    """Grasps from our JSON file or an ACRONYM-style HDF5 file (detected by its signature), in file order."""
    path = Path(path)
    if not path.exists():
        raise InvalidGrasp(f"grasp file {path} does not exist")
    if is_hdf5(path):
        return read_acronym(path).grasps
    return read_json_grasps(path)


def write_grasps(
    path: str | Path,
    grasps: list[Grasp],
    *,
    format: str | None = None,
    object_file: str | None = None,
    object_scale: float = 1.0,
    success: np.ndarray | list[int] | None = None,
) -> None:
    """Write grasps as our JSON file, or (``format="acronym"`` or an .h5/.hdf5 name) as ACRONYM-style HDF5.

    The ACRONYM writer stores ``grasps/transforms``, ``object/scale``, ``object/file`` (if given), ``gripper/type``
    ``panda`` and ``gripper/configuration`` (half the first grasp's ``opening``, default 0.04 m), and
    ``grasps/qualities/flex/object_in_gripper`` when ``success`` is given.
    """
    path = Path(path)
    fmt = format or ("acronym" if path.suffix.lower() in HDF5_SUFFIXES else "json")
    if fmt == "json":
        path.write_text(json.dumps([g.to_json() for g in grasps], indent=1) + "\n")
        return
    if fmt != "acronym":
        raise ValueError(f"unknown grasp file format {fmt!r} (json | acronym)")
    import h5py

    openings = {o for g in grasps if (o := g.joints.get("opening")) is not None}
    if len(openings) > 1:
        raise InvalidGrasp("ACRONYM files hold one gripper configuration; the grasps have different openings")
    opening = openings.pop() if openings else 0.08
    with h5py.File(path, "w") as fh:
        fh.create_dataset(
            "grasps/transforms", data=np.array([g.pose for g in grasps], dtype=np.float64).reshape(-1, 4, 4)
        )
        if success is not None:
            flags = np.asarray(success, dtype=np.int64)
            if flags.shape != (len(grasps),):
                raise ValueError("success must have one flag per grasp")
            fh.create_dataset("grasps/qualities/flex/object_in_gripper", data=flags)
        fh["gripper/type"] = np.bytes_("panda")
        fh["gripper/configuration"] = np.array([opening / 2.0])
        fh["object/scale"] = float(object_scale)
        if object_file is not None:
            fh["object/file"] = np.bytes_(object_file)

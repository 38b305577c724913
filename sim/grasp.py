"""The grasp: a hand pose relative to the object plus the preshape joint values before closing (seed, Section I)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .geometry import check_rigid


@dataclass(frozen=True)
class Grasp:
    """A pre-grasp.

    ``pose`` is the 4×4 transform of the hand frame expressed in the object's *mesh* frame (metres): the frame of the
    mesh file as loaded and scaled to metres, before any resting-pose transform. The hand frame's +Z is the approach
    direction (out of the palm toward the object).

    ``joints`` maps the hand's preshape DOF names to values (Barrett ``spread`` in radians, parallel jaw ``opening``
    in metres); missing names take the hand's defaults.

    ``targets`` optionally maps *finger* joint names to target angles (rad) or positions (m) at which closing stops
    — the per-grasp "target joint angles" of seed Section V-A; they bound the closing only when the trial settings
    say so (``TrialSettings.use_grasp_targets``, on in the ``"paper"`` profile).
    """

    pose: np.ndarray
    joints: dict[str, float] = field(default_factory=dict)
    targets: dict[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "pose", check_rigid(self.pose))
        object.__setattr__(self, "joints", {str(k): float(v) for k, v in dict(self.joints).items()})
        object.__setattr__(self, "targets", {str(k): float(v) for k, v in dict(self.targets or {}).items()})

    def to_json(self) -> dict:
        """The grasp as our JSON grasp-file entry: ``{"pose": 4×4 list, "joints": {...}}`` (+ ``"targets"`` if any)."""
        out: dict = {"pose": self.pose.tolist(), "joints": dict(self.joints)}
        if self.targets:
            out["targets"] = dict(self.targets)
        return out

    @classmethod
    def from_json(cls, data: dict) -> Grasp:
        return cls(
            pose=np.asarray(data["pose"], dtype=float),
            joints=data.get("joints") or {},
            targets=data.get("targets") or {},
        )

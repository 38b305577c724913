"""The hand file: what a URDF does not say about a hand, in TOML, validated with pydantic.

A hand is a URDF (links, joints, collision and visual geometry) plus this file: which URDF it describes, the hand
frame (+Z = approach, origin on the palm) relative to a URDF link, the closing motors (driven joint, v0, τm,
break-away), mimic joints the URDF lacks, the preshape DOFs with their ranges, the TCP, the sampler's default
preshapes, the Measure-B hold rule, and the source of every number. README "Your own hand" has a complete example;
``sim/hands/data/*/*.hand.toml`` are the built-in hands.

Units: metres, radians, kilograms, seconds, newtons; a motor's ``v0`` and ``tau_m`` are per unit of its coordinate θ
(rad/s and N·m for a revolute driven joint of ratio 1, m/s and N for a prismatic one).
"""

from __future__ import annotations

import tomllib
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from ..errors import InvalidHand

Vec3 = tuple[float, float, float]
Name = Annotated[str, Field(min_length=1, max_length=100)]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class FrameSpec(_Strict):
    """The hand frame as a pose (``xyz`` m, URDF ``rpy`` rad) in the frame of URDF link ``link``; the link must be
    rigidly attached (fixed joints only) to the URDF's root link."""

    link: Name
    xyz: Vec3 = (0.0, 0.0, 0.0)
    rpy: Vec3 = (0.0, 0.0, 0.0)
    source: str = ""


class TcpSpec(_Strict):
    """The grasp centre: a URDF link's origin (``link``) or a height along hand +Z (``z_m``)."""

    link: str | None = None
    z_m: float | None = None
    source: str = ""

    @model_validator(mode="after")
    def _one(self) -> TcpSpec:
        if (self.link is None) == (self.z_m is None):
            raise ValueError("give exactly one of link or z_m")
        return self


class MimicSpec(_Strict):
    """``q = multiplier · q[joint] + offset`` (overrides or adds to the URDF's ``<mimic>``)."""

    joint: Name
    multiplier: float = 1.0
    offset: float = 0.0
    source: str = ""


class MotorFileSpec(_Strict):
    """One closing motor (seed III-A, v = v0 (1 − τ/τm)): ``joints`` maps each driven joint to dq/dθ; joints that
    mimic a driven joint are driven too, with ratio × multiplier."""

    name: Name
    finger: Name
    joints: dict[str, float] = Field(min_length=1)
    v0: float = Field(gt=0)
    tau_m: float = Field(gt=0)
    breakaway_joint: str | None = None
    breakaway_torque: float | None = Field(default=None, gt=0)
    breakaway_speedup: float = Field(default=1.0, gt=0)
    torque_split: Literal["even", "load"] = "even"
    source: str = ""

    @model_validator(mode="after")
    def _breakaway(self) -> MotorFileSpec:
        if (self.breakaway_joint is None) != (self.breakaway_torque is None):
            raise ValueError("breakaway_joint and breakaway_torque go together")
        if any(r == 0 for r in self.joints.values()):
            raise ValueError("a joint ratio of 0 drives nothing")
        return self


class PreshapeFileSpec(_Strict):
    """A preshape DOF: ``joints`` maps the joints it sets to their ratio (q = ratio · value); mimic joints follow."""

    joints: dict[str, float] = Field(min_length=1)
    lower: float
    upper: float
    default: float
    unit: Literal["rad", "m"]
    source: str = ""

    @model_validator(mode="after")
    def _range(self) -> PreshapeFileSpec:
        if not (self.lower <= self.default <= self.upper):
            raise ValueError(f"needs lower <= default <= upper, got {self.lower}, {self.default}, {self.upper}")
        return self


class LinkCollisionSpec(_Strict):
    """How a link's collision meshes become convex: ``hull`` (the convex hull reduced to within ``tolerance_m``),
    ``as_is`` (the mesh as the URDF gives it, for collision meshes published as convex; the engine collides
    it as a triangle mesh either way), or ``split`` (cut by the planes z = ``split_z_m`` of the
    link frame, each cell's hull of the mesh vertices and an even, seeded surface sample)."""

    mode: Literal["hull", "as_is", "split"] = "hull"
    tolerance_m: float | None = Field(default=None, ge=0, le=0.01)
    split_z_m: tuple[float, ...] = ()
    source: str = ""


class CollisionSpec(_Strict):
    hull_tolerance_m: float = Field(default=0.001, ge=0, le=0.01)
    ignore_pairs: tuple[tuple[str, str], ...] = ()
    links: dict[str, LinkCollisionSpec] = {}
    source: str = ""


class HoldRuleSpec(_Strict):
    full_links: int = Field(default=3, ge=1)
    half_links: int = Field(default=2, ge=1)
    full_requires: tuple[str, ...] = ()
    description: str = "seed III-B: >= 3 contact links -> 1, 2 -> 0.5"


class HandFile(_Strict):
    """A hand file (see the module docstring)."""

    format: Literal[1] = 1
    name: Annotated[str, Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")]
    description: str = ""
    urdf: Name
    fingers: tuple[str, ...] = Field(min_length=1)
    frame: FrameSpec
    motors: tuple[MotorFileSpec, ...] = Field(min_length=1)
    preshape: dict[str, PreshapeFileSpec] = Field(min_length=1)
    mimic: dict[str, MimicSpec] = {}
    tcp: TcpSpec | None = None
    palm_z_m: float = 0.0
    approach_depth_m: float | None = Field(default=None, gt=0)
    default_preshapes: tuple[dict[str, float], ...] = ()
    collision: CollisionSpec = CollisionSpec()
    hold_rule: HoldRuleSpec = HoldRuleSpec()
    masses_kg: dict[str, float] = {}
    sources: dict[str, str] = {}

    @field_validator("masses_kg")
    @classmethod
    def _masses(cls, v: dict[str, float]) -> dict[str, float]:
        bad = [k for k, m in v.items() if not m > 0]
        if bad:
            raise ValueError(f"masses must be positive: {bad}")
        return v

    @model_validator(mode="after")
    def _preshapes(self) -> HandFile:
        for i, pre in enumerate(self.default_preshapes):
            unknown = set(pre) - set(self.preshape)
            if unknown:
                raise ValueError(f"default_preshapes[{i}] names unknown preshape DOFs {sorted(unknown)}")
            for k, v in pre.items():
                d = self.preshape[k]
                if not (d.lower <= v <= d.upper):
                    raise ValueError(f"default_preshapes[{i}].{k} = {v} is outside [{d.lower}, {d.upper}]")
        return self


def _location(loc: tuple[int | str, ...]) -> str:
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out or "(top level)"


def parse_hand_file(data: bytes, file: str = "hand.toml") -> HandFile:
    """Validate hand-file TOML ``data``; errors name ``file``, the key and the defect."""
    try:
        raw = tomllib.loads(data.decode("utf-8"))
    except UnicodeDecodeError:
        raise InvalidHand(f"{file}: file: not UTF-8 text") from None
    except tomllib.TOMLDecodeError as e:
        raise InvalidHand(f"{file}: TOML: {e}") from None
    try:
        return HandFile.model_validate(raw)
    except ValidationError as e:
        parts = [f"{_location(err['loc'])}: {err['msg']}" for err in e.errors()[:5]]
        raise InvalidHand(f"{file}: " + "; ".join(parts)) from None

"""Request and response models of the REST API (families ``XCreate`` / ``XPublic`` / ``XsPublic``).

Units are in the field names where they are not SI (``e_p_mm``, ``e_r_deg``); poses are ``T_obj_hand`` in the
object mesh frame (metres), quaternions (w, x, y, z) with w ≥ 0. Defaults are the seed's (Kim et al., IEEE T-RO
2013): Section III-C (100 samples, e_p = 5 mm, e_R = 5°) and Section VI (1000 candidates, early termination after
the nominal trial and after 10 perturbed trials below 0.9, selection "DcU+DbU": DbU ≥ 0.9, top 30 by DcU).
"""

from __future__ import annotations

from datetime import datetime
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class SamplingSettings(_Strict):
    n_candidates: int = Field(1000, ge=1, le=100_000, description="grasp candidates to sample (seed VI: 1000)")
    seed: int = Field(0, ge=0, le=2**63 - 1, description="job seed; candidate i uses default_rng([seed, i])")


class UncertaintySettings(_Strict):
    e_p_mm: float = Field(5.0, ge=0.0, le=100.0, description="expected positional error, mm (seed III-C: 5)")
    e_r_deg: float = Field(5.0, ge=0.0, le=90.0, description="expected rotational error, degrees (seed III-C: 5)")
    n_samples: int = Field(100, ge=1, le=10_000, description="perturbed trials per candidate (seed III-C: 100)")


class EarlyTerminationSettings(_Strict):
    enabled: bool = True
    stage2_samples: int = Field(10, ge=1, le=10_000, description="perturbed trials before the stage-2 check (seed VI: 10)")
    stage2_threshold: float = Field(0.9, ge=0.0, le=1.0, description="drop if their mean B is below this (seed VI: 0.9)")


class SelectionSettings(_Strict):
    rule: str = Field("DcU|DbU>=0.9", min_length=1, max_length=200,
                      description='"ORDER|FILTER": top_n by ORDER among candidates passing FILTER (seed VI "DcU+DbU")')
    top_n: int = Field(30, ge=1, le=100_000)

    @field_validator("rule")
    @classmethod
    def _parse_rule(cls, rule: str) -> str:
        try:
            from sim.selection import SelectionRule  # pure; the grammar lives with the science
        except ImportError:
            return rule
        try:
            SelectionRule.parse(rule, top_n=1)
        except Exception as exc:  # the parser's own error type; the message says what is wrong
            raise ValueError(f"invalid selection rule: {exc}") from exc
        return rule


class JobCreate(_Strict):
    """``POST /v1/jobs``: every group is optional but ``object_id`` and ``hand``."""

    object_id: int = Field(ge=1)
    hand: str = Field(min_length=1, max_length=100, examples=["barrett"])
    sampling: SamplingSettings = Field(default_factory=SamplingSettings)
    uncertainty: UncertaintySettings = Field(default_factory=UncertaintySettings)
    early_termination: EarlyTerminationSettings = Field(default_factory=EarlyTerminationSettings)
    selection: SelectionSettings = Field(default_factory=SelectionSettings)

    def settings_json(self) -> dict[str, Any]:
        """The groups as stored in ``jobs.settings`` (defaults filled)."""
        return self.model_dump(mode="json", exclude={"object_id", "hand"})


class Links(BaseModel):
    model_config = ConfigDict(extra="allow")
    self: str


class ObjectPublic(BaseModel):
    id: int
    name: str
    sha256: str = Field(description="hash of the canonical mesh (metres)")
    source_sha256: str | None = Field(None, description="hash of the uploaded bytes")
    units_in: str
    n_vertices: int
    n_faces: int
    volume_m3: float | None
    extents_m: list[float] | None
    mass_kg: float
    mu_hand: float
    mu_table: float
    com_m: list[float] | None
    inertia_kgm2: list[list[float]] | None
    T_world_obj: list[list[float]] | None
    is_convex: bool | None
    created_at: datetime
    links: Links


class ObjectsPublic(BaseModel):
    data: list[ObjectPublic]
    count: int


class JobCounts(BaseModel):
    candidates_planned: int
    candidates_done: int
    stopped_nominal: int = Field(description="early termination: nominal trial failed")
    stopped_stage2: int = Field(description="early termination: first perturbed trials below the threshold")
    ran_full: int = Field(description="candidates that got all perturbed trials")
    candidates_failed: int


JobStatusLiteral = Literal["queued", "running", "succeeded", "failed", "canceled"]


class JobPublic(BaseModel):
    id: str
    status: JobStatusLiteral
    object_id: int
    hand: str
    settings: dict[str, Any]
    seed: int
    counts: JobCounts
    trials_done: int
    trials_planned: int = Field(description="worst case (no early termination)")
    progress: float = Field(description="candidates done / planned, 0..1")
    trials_per_s: float | None
    eta_s: float | None = Field(description="estimated seconds to completion from the candidate rate")
    error: dict[str, Any] | None
    grasp_set_id: int | None
    executor: str | None
    created_at: datetime
    started_at: datetime | None
    finished_at: datetime | None
    links: Links


class JobsPublic(BaseModel):
    data: list[JobPublic]
    count: int


class GraspPose(BaseModel):
    position_m: list[float] = Field(description="hand origin in the object mesh frame, m")
    quaternion_wxyz: list[float]
    matrix: list[list[float]] = Field(description="T_obj_hand, 4x4")


class GraspScores(BaseModel):
    sa: float | None = None
    sau: float | None = None
    sau_se: float | None = None
    da: float | None = None
    dau: float | None = None
    dau_se: float | None = None
    db: float | None = None
    dbu: float | None = None
    dbu_se: float | None = None
    dc: float | None = None
    dcu: float | None = None
    dcu_se: float | None = None


class GraspPublic(BaseModel):
    rank: int | None = Field(None, description="1 = best (in a grasp set); None in planner queries")
    candidate_id: int
    job_id: str
    candidate_index: int
    pose: GraspPose
    joints: dict[str, Any]
    scores: GraspScores
    trials_run: int
    stopped_early: str | None


class GraspsPublic(BaseModel):
    data: list[GraspPublic]
    count: int


class GraspSetPublic(BaseModel):
    id: int
    job_id: str
    object_id: int
    hand: str
    rule: dict[str, Any]
    n_members: int
    created_at: datetime
    grasps: list[GraspPublic]
    links: Links


class HandPublic(BaseModel):
    name: str
    version: str
    description: str | None
    joint_names: list[str] | None


class HandsPublic(BaseModel):
    data: list[HandPublic]
    count: int


class Health(BaseModel):
    status: Literal["ok", "degraded"]
    database: bool
    redis: bool | None = Field(description="None when no Redis is configured (embedded executor)")
    executor: str

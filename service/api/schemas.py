"""Request and response models of the REST API (families ``XCreate`` / ``XPublic`` / ``XsPublic``).

Units are in the field names where they are not SI (``e_p_mm``, ``e_r_deg``); poses are ``T_obj_hand`` in the
object mesh frame (metres), quaternions (w, x, y, z) with w ≥ 0. Defaults are the seed's (Kim et al., IEEE T-RO
2013): Section III-C (100 samples, e_p = 5 mm, e_R = 5°) and Section VI (1000 candidates, early termination after
the nominal trial and after 10 perturbed trials below 0.9, selection "DcU+DbU": DbU ≥ 0.9, top 30 by DcU).
"""

from __future__ import annotations

from datetime import datetime
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from worker.spec import JobSpec


class JobCreate(JobSpec):
    """``POST /v1/jobs``: every group is optional but ``object_id`` and ``hand`` (the worker's :class:`JobSpec`;
    the limits and the ``sim`` settings it builds are checked on submit, before the 202)."""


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
    stopped_prefilter: int = Field(0, description="static pre-filter: no two opposing fingers touched the object")
    stopped_nominal: int = Field(description="early termination: nominal trial failed")
    stopped_stage2: int = Field(description="early termination: first perturbed trials below the threshold")
    ran_full: int = Field(description="candidates that got all perturbed trials")
    candidates_failed: int
    trials_infeasible: int = Field(
        0,
        description="perturbed trials whose retreat pose collided (never simulated; "
        "left out of DbU/DcU unless uncertainty.infeasible_as_failure)",
    )


class SelectedGrasp(BaseModel):
    """A grasp-set member in the job status (the full set is at ``links.grasp_set``)."""

    rank: int
    candidate_index: int
    dbu: float | None
    dcu: float | None
    p_success: float | None
    p_success_ci95: list[float] | None


class CandidateFailure(BaseModel):
    candidate_index: int
    status: str
    stopped_early: str | None
    reason: str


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
    friction: dict[str, Any] | None = Field(
        None,
        description="the friction the job's trials use, recorded when the job is planned (null before): "
        "mu_hand (hand–object) and mu_table (object–table) Coulomb coefficients, where each comes "
        "from ('object' = the object's stored values, 'trial settings' = the job's trial "
        "overrides) and the friction model ('cone' | 'pyramid')",
    )
    sampler: dict[str, Any] | None = Field(
        None,
        description="how the candidates were sampled, recorded when the job is planned (null before): method "
        "('openrave' | 'antipodal'), requested, returned, merged_duplicates (near-duplicates merged "
        "before simulation), approach_directions (distinct within 30°)",
    )
    failures: list[CandidateFailure] = Field(
        default_factory=list, description="candidates that failed or diverged (first 20; GET one job)"
    )
    selected: list[SelectedGrasp] = Field(
        default_factory=list, description="the grasp set's first 10 members (GET one job, once succeeded)"
    )
    grasp_set_id: int | None
    explanation: dict[str, Any] | None = Field(
        None,
        description="GET one job: why a succeeded job's grasp set has fewer grasps than top_n (null otherwise) — "
        "summary, stages (candidates per step), best (highest Db/Dc/DbU/DcU seen), hints",
    )
    executor: str | None
    callback: dict[str, Any] | None = Field(
        None,
        description="GET one job with a callback_url: its delivery — url, state (pending | delivered | failed), "
        "attempts, last_status (HTTP), last_error, delivered_at",
    )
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
    p_success: float | None = Field(
        None,
        description="share of the counted perturbed trials that held the object (B > 0); None when none was counted",
    )
    p_success_ci95: list[float] | None = Field(None, description="Wilson 95 % interval [low, high] of p_success")
    n_infeasible: int = Field(0, description="perturbed trials whose retreat pose collided (left out by default)")
    trials_run: int
    stopped_early: str | None
    provenance: dict[str, Any] | None = Field(
        None,
        description="how the candidate was made: sampler ('openrave' | 'antipodal'), face, point (m, object "
        "frame), approach (unit, object frame), roll_rad, standoff_m, standoff_mode, preshape, "
        "contact2 / width_m (antipodal), and prefilter {passed, fingers, links, reason} once "
        "evaluated",
    )
    record: dict[str, Any] | None = Field(
        None,
        description="what a planner executes, stored at evaluation time (null for grasps evaluated before records "
        "existed): poses in the object mesh frame (m) as {matrix (4x4), position_m, quaternion_xyzw (x, y, z, w)}: "
        "pre_grasp and grasp (T_obj_hand; pre_grasp = grasp moved approach_distance_m back along -approach), "
        "approach_direction (unit), approach_distance_m, standoff_m (palm face to the object along the approach), "
        "lift {direction, distance_m}, preshape, pre_grasp_joints (rad / m by joint name), pre_grasp_width_m "
        "(parallel jaw), and nominal: the unperturbed trial's final_joints, final_width_m (jaw), "
        "object_pose_in_hand_final (T_hand_obj), hand_pose_final (T_obj_hand), contact_links, lifted, measure_b, "
        "measure_c, approach_stop, failure (null unless infeasible/diverged)",
    )


class PlannerGraspPublic(GraspPublic):
    """A planner-query row: the grasp with its newest score and where that score comes from."""

    object_id: int
    hand: str
    grasp_key: str | None = Field(
        None, description="identity of the grasp across jobs: pose and joints rounded to 1e-6, hashed"
    )
    evaluated_at: datetime | None = Field(None, description="when this score was written")
    seed: int = Field(description="the job seed; candidate i's trials use numpy default_rng([seed, i])")
    settings_hash: str | None = Field(
        None, description="sha256 of the job's scoring settings (profile, trial, uncertainty, early_termination)"
    )
    profile: str | None = Field(None, description="the job's trial-settings profile")
    software_versions: dict[str, Any] | None = Field(
        None, description="versions of graspset and its physics stack that submitted and ran the job"
    )


class GraspsPublic(BaseModel):
    """A page of the planner query."""

    data: list[PlannerGraspPublic]
    count: int = Field(
        description="rows matching the query over all pages, counted up to count_limit: when more match, count is "
        "count_limit and count_is_lower_bound is true"
    )
    count_is_lower_bound: bool = Field(
        False, description="true when more than count_limit rows match (count is then a lower bound)"
    )
    limit: int
    offset: int
    next_cursor: str | None = Field(None, description="pass as cursor= for the next page; null on the last page")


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


class GraspFilePublic(BaseModel):
    """An uploaded grasp file; its grasps become a refinement job's candidates (in file order)."""

    id: int
    name: str
    format: Literal["json", "acronym"]
    n_grasps: int
    size_bytes: int
    sha256: str = Field(description="hash of the uploaded bytes")
    object_scale: float = Field(
        description="an ACRONYM file's object/scale: its poses are in the mesh frame scaled by this (1 for JSON)"
    )
    object_file: str | None
    gripper_type: str | None
    created_at: datetime
    links: Links


class GraspFilesPublic(BaseModel):
    data: list[GraspFilePublic]
    count: int


class HandPublic(BaseModel):
    name: str
    version: str
    description: str | None
    joint_names: list[str] | None = Field(description="the preshape DOF names, in order")
    id: str | None = Field(None, description="the hand's name (built-in) or sha256:<content hash> (uploaded)")
    source: Literal["built-in", "upload"] | None = None
    preshape_dofs: dict[str, dict[str, Any]] | None = Field(
        None, description="per preshape DOF: lower, upper, default (rad or m) and unit"
    )
    details: dict[str, Any] | None = Field(None, description="uploaded hands: links, finger joints, motors, TCP")


class HandsPublic(BaseModel):
    data: list[HandPublic]
    count: int


class Health(BaseModel):
    status: Literal["ok", "degraded"]
    database: bool
    redis: bool | None = Field(description="None when no Redis is configured (embedded executor)")
    executor: str
    stuck_jobs: int | None = Field(
        None,
        description="queued/running jobs with no progress for stuck_after_s (None when the database is unreachable)",
    )
    stuck_job_ids: list[str] = Field(default_factory=list, description="up to 20 of them, oldest first")

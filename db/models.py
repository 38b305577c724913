"""SQLAlchemy 2.x models of the grasp-set store (portable: SQLite and PostgreSQL).

Units are SI (metres, kilograms, radians, seconds) unless a column name says otherwise. Poses are in the
object *mesh* frame (see docs/CONTRACTS.md, "Frames"): ``T_obj_hand`` = pose of the hand frame in the object
mesh frame. Quaternions are (w, x, y, z) with w ≥ 0 in columns; the JSON grasp records (``Candidate.record``) name
theirs ``quaternion_xyzw`` (scalar last).

Idempotency: every row a worker writes has a natural unique key (job + candidate index, candidate + trial
index, job for a grasp set, set + rank for members), so a retried chunk can never duplicate rows.
"""

from __future__ import annotations

import enum
import uuid
from datetime import UTC, datetime
from typing import Any

import sqlalchemy as sa
from sqlalchemy import String, Text, false
from sqlalchemy.dialects import postgresql
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column, relationship

# Deterministic constraint names on both dialects (Alembic batch mode on SQLite needs them).
NAMING_CONVENTION = {
    "ix": "ix_%(column_0_label)s",
    "uq": "uq_%(table_name)s_%(column_0_N_name)s",
    "ck": "ck_%(table_name)s_%(constraint_name)s",
    "fk": "fk_%(table_name)s_%(column_0_name)s_%(referred_table_name)s",
    "pk": "pk_%(table_name)s",
}

JSONType = sa.JSON().with_variant(postgresql.JSONB(), "postgresql")
BigId = sa.BigInteger().with_variant(sa.Integer(), "sqlite")


class UTCDateTime(sa.types.TypeDecorator):
    """A timezone-aware UTC timestamp on both dialects (SQLite stores naive ISO strings)."""

    impl = sa.DateTime(timezone=True)
    cache_ok = True

    def process_bind_param(self, value: datetime | None, dialect) -> datetime | None:
        if value is None:
            return None
        if value.tzinfo is None:
            value = value.replace(tzinfo=UTC)
        value = value.astimezone(UTC)
        return value.replace(tzinfo=None) if dialect.name == "sqlite" else value

    def process_result_value(self, value: datetime | None, dialect) -> datetime | None:
        if value is None:
            return None
        return value.replace(tzinfo=UTC) if value.tzinfo is None else value.astimezone(UTC)


def utcnow() -> datetime:
    return datetime.now(UTC)


def new_job_id() -> str:
    """A job id: 32 lowercase hex digits (valid as an RQ job id too)."""
    return uuid.uuid4().hex


class JobStatus(str, enum.Enum):
    """Job status values shared by the DB, the API and the dashboard."""

    queued = "queued"
    running = "running"
    succeeded = "succeeded"
    failed = "failed"
    canceled = "canceled"

    @property
    def is_terminal(self) -> bool:
        return self in (JobStatus.succeeded, JobStatus.failed, JobStatus.canceled)


TERMINAL_STATUSES = (JobStatus.succeeded, JobStatus.failed, JobStatus.canceled)


class ChunkStatus(str, enum.Enum):
    """A chunk (a slice of a job's candidates that one queue entry evaluates)."""

    queued = "queued"
    running = "running"
    succeeded = "succeeded"
    failed = "failed"
    canceled = "canceled"


class CandidateStatus(str, enum.Enum):
    """``pending`` = planned, not evaluated; ``done`` = scores written; ``failed`` = evaluation raised (error JSON)."""

    pending = "pending"
    done = "done"
    failed = "failed"


def _enum(cls: type[enum.Enum], name: str) -> sa.Enum:
    return sa.Enum(
        cls,
        name=name,
        native_enum=False,
        create_constraint=True,
        length=16,
        values_callable=lambda e: [m.value for m in e],
        validate_strings=True,
    )


class Base(DeclarativeBase):
    metadata = sa.MetaData(naming_convention=NAMING_CONVENTION)
    type_annotation_map = {dict[str, Any]: JSONType, list[Any]: JSONType, datetime: UTCDateTime()}  # noqa: RUF012


class Object(Base):
    """An object: its canonical mesh (bytes, in metres) and physical properties.

    ``mesh_bytes`` holds the validated mesh scaled to metres in ``mesh_format`` (e.g. ``"ply"``), so any
    worker host can rebuild the ObjectModel without shared disk; ``sha256`` is the ObjectModel's hash of the
    canonical mesh. An object's identity is its mesh *and* its physical properties (:data:`OBJECT_IDENTITY`): the
    same mesh uploaded twice with the same mass, frictions, units and resting rule is one object, with any of them
    different another one (migration 0004).
    """

    __tablename__ = "objects"
    __table_args__ = (
        sa.UniqueConstraint("sha256", "mass_kg", "mu_hand", "mu_table", "units_in", "rest", name="uq_objects_identity"),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    sha256: Mapped[str] = mapped_column(sa.String(64), index=True)
    name: Mapped[str] = mapped_column(sa.String(200), default="object")
    units_in: Mapped[str] = mapped_column(sa.String(8), default="m")  # units of the uploaded file
    mesh_format: Mapped[str] = mapped_column(sa.String(16), default="ply")  # format of mesh_bytes
    mesh_bytes: Mapped[bytes] = mapped_column(sa.LargeBinary)
    source_sha256: Mapped[str | None] = mapped_column(sa.String(64), index=True)  # hash of the uploaded bytes
    n_vertices: Mapped[int] = mapped_column(default=0)
    n_faces: Mapped[int] = mapped_column(default=0)
    volume_m3: Mapped[float | None]
    extents_m: Mapped[list[Any] | None]  # bounding-box extents [3], m
    mass_kg: Mapped[float]
    mu_hand: Mapped[float] = mapped_column(default=0.5)  # hand–object μ; default = seed Table II Pop-Tarts (static)
    mu_table: Mapped[float] = mapped_column(default=0.3)  # object–table μ; default = seed Table II Pop-Tarts (static)
    com_m: Mapped[list[Any] | None]  # [3], mesh frame
    inertia_kgm2: Mapped[list[Any] | None]  # 3×3 about the COM, mesh axes
    rest: Mapped[str] = mapped_column(sa.String(32), default="as-is")  # resting-pose rule
    T_world_obj: Mapped[list[Any] | None]  # 4×4 resting pose on the table
    is_convex: Mapped[bool | None]
    info: Mapped[dict[str, Any] | None]  # anything else (repair log …)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)


class Hand(Base):
    """A hand known to the service: built-in (``barrett``, ``parallel_jaw``, ``robotiq_2f85``; built from the files
    in ``sim/hands/data``) or uploaded (URDF + hand file + meshes in :class:`HandPackage`)."""

    __tablename__ = "hands"

    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(sa.String(100), unique=True)
    version: Mapped[str] = mapped_column(sa.String(40), default="1")
    description: Mapped[str | None] = mapped_column(sa.Text)
    joint_names: Mapped[list[Any] | None]  # preshape DOF order
    spec: Mapped[dict[str, Any] | None]  # engine-neutral summary / URDF hash
    created_at: Mapped[datetime] = mapped_column(default=utcnow)


class HandPackage(Base):
    """The files of an uploaded hand (URDF, hand file, meshes) as one zip archive, keyed by their content hash
    (``sim.hands.loader.content_hash``). Workers on any host build the hand from this row, not from local disk."""

    __tablename__ = "hand_packages"

    id: Mapped[int] = mapped_column(primary_key=True)
    hand_id: Mapped[int] = mapped_column(sa.ForeignKey("hands.id", ondelete="CASCADE"), unique=True)
    sha256: Mapped[str] = mapped_column(sa.String(64), unique=True)
    archive: Mapped[bytes] = mapped_column(sa.LargeBinary)  # zip of the package files (relative paths)
    n_files: Mapped[int]
    size_bytes: Mapped[int]  # unpacked
    created_at: Mapped[datetime] = mapped_column(default=utcnow)


class Job(Base):
    """A grasp-set generation job. The SQL row is the source of truth for its state (Redis only carries work).

    ``settings`` is the job body as submitted (after defaults are filled), e.g. ``{"sampling": {...},
    "uncertainty": {"e_p_mm", "e_r_deg", "n_samples"}, "early_termination": {...}, "selection": {...}}``.
    Counters are updated in the same transaction as each candidate's result, so they are exact.
    ``trials_planned`` is the worst case (every candidate runs all trials); early termination makes
    ``trials_done`` end below it.
    """

    __tablename__ = "jobs"

    id: Mapped[str] = mapped_column(sa.String(32), primary_key=True, default=new_job_id)
    idempotency_key: Mapped[str | None] = mapped_column(sa.String(200), unique=True)
    object_id: Mapped[int] = mapped_column(sa.ForeignKey("objects.id"), index=True)
    hand_id: Mapped[int] = mapped_column(sa.ForeignKey("hands.id"))
    settings: Mapped[dict[str, Any]]
    status: Mapped[JobStatus] = mapped_column(_enum(JobStatus, "job_status"), default=JobStatus.queued, index=True)
    seed: Mapped[int] = mapped_column(sa.BigInteger, default=0)
    chunk_size: Mapped[int] = mapped_column(default=10)
    n_chunks: Mapped[int] = mapped_column(default=0)
    candidates_planned: Mapped[int] = mapped_column(default=0)
    candidates_done: Mapped[int] = mapped_column(default=0)  # evaluated (any outcome)
    stopped_prefilter: Mapped[int] = mapped_column(default=0)  # static pre-filter: no two opposing fingers touch
    stopped_nominal: Mapped[int] = mapped_column(default=0)  # early termination: nominal trial failed
    stopped_stage2: Mapped[int] = mapped_column(default=0)  # early termination: first perturbed trials < threshold
    ran_full: Mapped[int] = mapped_column(default=0)  # got all N perturbed trials
    candidates_failed: Mapped[int] = mapped_column(default=0)  # infeasible or evaluation error
    trials_planned: Mapped[int] = mapped_column(sa.BigInteger, default=0)
    trials_done: Mapped[int] = mapped_column(sa.BigInteger, default=0)
    trials_infeasible: Mapped[int] = mapped_column(sa.BigInteger, default=0, server_default="0")  # retreat collided
    progress: Mapped[float] = mapped_column(default=0.0)  # candidates_done / candidates_planned, 0..1
    error: Mapped[dict[str, Any] | None]  # problem-style {"type", "title", "detail", ...}
    software_versions: Mapped[dict[str, Any] | None]
    executor: Mapped[str | None] = mapped_column(sa.String(16))  # "rq" | "local"
    # db.keys.settings_hash / profile_of of ``settings`` (migration 0005): the planner query filters by them.
    settings_hash: Mapped[str | None] = mapped_column(sa.String(64), index=True)
    profile: Mapped[str | None] = mapped_column(sa.String(16))
    cancel_requested: Mapped[bool] = mapped_column(default=False)
    created_at: Mapped[datetime] = mapped_column(default=utcnow, index=True)
    started_at: Mapped[datetime | None]
    finished_at: Mapped[datetime | None]
    updated_at: Mapped[datetime] = mapped_column(default=utcnow, onupdate=utcnow)

    object: Mapped[Object] = relationship(lazy="raise")
    hand: Mapped[Hand] = relationship(lazy="raise")
    grasp_set: Mapped[GraspSet | None] = relationship(back_populates="job", lazy="raise", uselist=False)


class Chunk(Base):
    """A contiguous slice ``[start, stop)`` of a job's candidate indices, run as one queue entry."""

    __tablename__ = "chunks"
    __table_args__ = (sa.UniqueConstraint("job_id", "index"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    job_id: Mapped[str] = mapped_column(sa.ForeignKey("jobs.id", ondelete="CASCADE"))
    index: Mapped[int]
    start: Mapped[int]
    stop: Mapped[int]
    status: Mapped[ChunkStatus] = mapped_column(_enum(ChunkStatus, "chunk_status"), default=ChunkStatus.queued)
    attempts: Mapped[int] = mapped_column(default=0)
    worker: Mapped[str | None] = mapped_column(sa.String(200))
    queue_job_id: Mapped[str | None] = mapped_column(sa.String(100))
    error: Mapped[dict[str, Any] | None]
    started_at: Mapped[datetime | None]
    finished_at: Mapped[datetime | None]
    heartbeat_at: Mapped[datetime | None]


#: The planner scores with a newest-score index ``ix_candidates_latest_<col>`` (the API's order and threshold columns).
LATEST_INDEX_COLUMNS = ("dcu", "dbu", "p_success", "p_success_lo")


class Candidate(Base):
    """One grasp candidate of a job and, once evaluated, its scores under the eight methods (seed V-A).

    Non-U scores (sa, da, db, dc) come from the nominal trial; U scores (sau, dau, dbu, dcu) are Monte-Carlo
    means over perturbed trials with their standard errors (``*_se``). A score is NULL when that method was
    not run (e.g. early termination stopped the candidate before its perturbed trials).
    """

    __tablename__ = "candidates"
    __table_args__ = (
        sa.UniqueConstraint("job_id", "index"),
        sa.Index("ix_candidates_topn_dbu", "object_id", "hand_id", "dbu"),
        sa.Index("ix_candidates_topn_dcu", "object_id", "hand_id", "dcu"),
        sa.Index("ix_candidates_job_status", "job_id", "status"),
        # The planner query (migration 0005): one grasp's scores across jobs, and the top-N of the newest scores.
        # Each newest-score index also holds the other three planner scores (migration 0007), so the threshold
        # filters are checked, and the total counted, from the index alone.
        sa.Index("ix_candidates_grasp_key", "object_id", "hand_id", "grasp_key", "evaluated_at"),
        *(
            sa.Index(
                f"ix_candidates_latest_{col}",
                "object_id",
                "hand_id",
                col,
                "id",
                *(other for other in LATEST_INDEX_COLUMNS if other != col),
                sqlite_where=sa.text("is_latest = 1"),
                postgresql_where=sa.text("is_latest"),
            )
            for col in LATEST_INDEX_COLUMNS
        ),
    )

    id: Mapped[int] = mapped_column(BigId, primary_key=True)
    job_id: Mapped[str] = mapped_column(sa.ForeignKey("jobs.id", ondelete="CASCADE"))
    index: Mapped[int]
    chunk_index: Mapped[int]
    object_id: Mapped[int] = mapped_column(sa.ForeignKey("objects.id"))  # denormalised for the planner query
    hand_id: Mapped[int] = mapped_column(sa.ForeignKey("hands.id"))
    status: Mapped[CandidateStatus] = mapped_column(
        _enum(CandidateStatus, "candidate_status"), default=CandidateStatus.pending
    )
    px: Mapped[float]
    py: Mapped[float]
    pz: Mapped[float]
    qw: Mapped[float]
    qx: Mapped[float]
    qy: Mapped[float]
    qz: Mapped[float]
    pose: Mapped[list[Any]]  # the same T_obj_hand as a 4×4 nested list
    joints: Mapped[dict[str, Any]]  # preshape DOF values (rad / m) by name
    sa: Mapped[float | None]
    sau: Mapped[float | None]
    sau_se: Mapped[float | None]
    da: Mapped[float | None]
    dau: Mapped[float | None]
    dau_se: Mapped[float | None]
    db: Mapped[float | None]
    dbu: Mapped[float | None]
    dbu_se: Mapped[float | None]
    dc: Mapped[float | None]
    dcu: Mapped[float | None]
    dcu_se: Mapped[float | None]
    # Success probability (issue 8): share of the counted perturbed trials that held the object (B > 0) and its
    # Wilson 95 % interval [p_success_lo, p_success_hi]; NULL when no perturbed trial was counted (migration 0002).
    p_success: Mapped[float | None]
    p_success_lo: Mapped[float | None]
    p_success_hi: Mapped[float | None]
    # (String/Text, not sa.String/sa.Text, below: the column `sa` above shadows the module in this class body)
    trials_run: Mapped[int] = mapped_column(default=0)  # dynamic trials incl. the nominal one
    stopped_early: Mapped[str | None] = mapped_column(String(16))  # None | nominal | stage2 | infeasible
    n_diverged: Mapped[int] = mapped_column(default=0)
    n_infeasible: Mapped[int] = mapped_column(default=0, server_default="0")  # perturbed trials whose retreat collided
    failure_reason: Mapped[str | None] = mapped_column(Text)  # infeasible / diverged / error reason
    result: Mapped[dict[str, Any] | None]  # extra per-method detail (trial counts …)
    provenance: Mapped[dict[str, Any] | None]  # sampler, ray / surface point, approach, roll, standoff, preshape,
    # and (once evaluated) the pre-filter's verdict
    # What a planner executes (migration 0004; NULL for candidates evaluated before it): pre-grasp and grasp hand
    # poses, approach, pre-grasp and final joints and the final object-in-hand pose of the nominal trial, contact
    # links (sim.grasp_record.GraspRecord JSON).
    record: Mapped[dict[str, Any] | None]
    wall_time_s: Mapped[float | None]
    worker: Mapped[str | None] = mapped_column(String(200))
    evaluated_at: Mapped[datetime | None]
    # db.keys.grasp_key of pose + joints: the same grasp in every job (migration 0005).
    grasp_key: Mapped[str | None] = mapped_column(String(32))
    # True on the newest evaluated ("done") row of each (object, hand, grasp_key): the planner's distinct grasps.
    is_latest: Mapped[bool] = mapped_column(default=False, server_default=false())


class Trial(Base):
    """One dynamic trial of a candidate (optional rows). ``trial_index`` 0 is the nominal (unperturbed) trial,
    1…N the perturbed ones in sampling order. ``perturbation`` = [dx, dy, dz (m), rx, ry, rz (rotation vector,
    rad)] in the object mesh frame, NULL for the nominal trial."""

    __tablename__ = "trials"
    __table_args__ = (sa.UniqueConstraint("candidate_id", "trial_index"),)

    id: Mapped[int] = mapped_column(BigId, primary_key=True)
    candidate_id: Mapped[int] = mapped_column(sa.ForeignKey("candidates.id", ondelete="CASCADE"))
    trial_index: Mapped[int]
    perturbation: Mapped[list[Any] | None]
    b: Mapped[float | None]
    c: Mapped[float | None]
    c_max: Mapped[float | None]
    a: Mapped[float | None]
    diverged: Mapped[str | None] = mapped_column(sa.Text)
    infeasible: Mapped[bool] = mapped_column(default=False)
    # Optional (job setting ``records.per_trial``): this trial's hand pose, final joints, final object-in-hand pose
    # and contact links (sim.grasp_record.trial_record JSON).
    record: Mapped[dict[str, Any] | None]


class GraspSet(Base):
    """The selected, ranked grasps of a job (one per job). ``rule`` = ``{"rule": "DcU|DbU>=0.9", "top_n": 30}``."""

    __tablename__ = "grasp_sets"

    id: Mapped[int] = mapped_column(primary_key=True)
    job_id: Mapped[str] = mapped_column(sa.ForeignKey("jobs.id", ondelete="CASCADE"), unique=True)
    object_id: Mapped[int] = mapped_column(sa.ForeignKey("objects.id"), index=True)
    hand_id: Mapped[int] = mapped_column(sa.ForeignKey("hands.id"))
    rule: Mapped[dict[str, Any]]
    n_members: Mapped[int] = mapped_column(default=0)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)

    job: Mapped[Job] = relationship(back_populates="grasp_set", lazy="raise")
    members: Mapped[list[GraspSetMember]] = relationship(order_by="GraspSetMember.rank", lazy="raise")


class GraspSetMember(Base):
    """Rank ``rank`` (1 = best) of a grasp set → a candidate."""

    __tablename__ = "grasp_set_members"
    __table_args__ = (sa.UniqueConstraint("grasp_set_id", "rank"), sa.UniqueConstraint("grasp_set_id", "candidate_id"))

    id: Mapped[int] = mapped_column(primary_key=True)
    grasp_set_id: Mapped[int] = mapped_column(sa.ForeignKey("grasp_sets.id", ondelete="CASCADE"))
    rank: Mapped[int]
    candidate_id: Mapped[int] = mapped_column(BigId, sa.ForeignKey("candidates.id", ondelete="CASCADE"))

    candidate: Mapped[Candidate] = relationship(lazy="raise")


#: The columns that make an object's identity (the unique key ``uq_objects_identity``).
OBJECT_IDENTITY = ("sha256", "mass_kg", "mu_hand", "mu_table", "units_in", "rest")
#: Their column defaults, for lookups by identity when a caller leaves one out.
OBJECT_IDENTITY_DEFAULTS = {"mu_hand": 0.5, "mu_table": 0.3, "units_in": "m", "rest": "as-is"}


class GraspFile(Base):
    """An uploaded grasp file (our JSON or ACRONYM HDF5) whose grasps a refinement job scores as its candidates.

    ``grasps`` holds the parsed grasps in file order, ``[{"pose": 4×4 T_obj_hand (m), "joints": {...},
    "targets": {...}}]``; ``sha256`` is the hash of the uploaded bytes (the same file uploaded twice is one row).
    ``object_scale`` is an ACRONYM file's ``object/scale`` (the poses are in the mesh frame scaled by it).
    """

    __tablename__ = "grasp_files"

    id: Mapped[int] = mapped_column(primary_key=True)
    sha256: Mapped[str] = mapped_column(sa.String(64), unique=True)
    name: Mapped[str] = mapped_column(sa.String(200), default="grasps")
    format: Mapped[str] = mapped_column(sa.String(16))  # "json" | "acronym"
    n_grasps: Mapped[int]
    size_bytes: Mapped[int]
    object_scale: Mapped[float] = mapped_column(default=1.0)
    object_file: Mapped[str | None] = mapped_column(sa.Text)
    gripper_type: Mapped[str | None] = mapped_column(sa.String(100))
    grasps: Mapped[list[Any]]
    created_at: Mapped[datetime] = mapped_column(default=utcnow)


class CallbackState(str, enum.Enum):
    """A job-completion callback: ``pending`` until POSTed with a 2xx answer (``delivered``) or given up."""

    pending = "pending"
    delivered = "delivered"
    failed = "failed"


class JobCallback(Base):
    """The completion callback of a job (``callback_url`` of the job body): POSTed once the job is terminal, with
    retries and backoff (``next_attempt_at``) until a 2xx answer or ``callback_max_attempts``."""

    __tablename__ = "job_callbacks"
    __table_args__ = (sa.Index("ix_job_callbacks_due", "state", "next_attempt_at"),)

    job_id: Mapped[str] = mapped_column(sa.ForeignKey("jobs.id", ondelete="CASCADE"), primary_key=True)
    url: Mapped[str] = mapped_column(sa.Text)
    state: Mapped[CallbackState] = mapped_column(_enum(CallbackState, "callback_state"), default=CallbackState.pending)
    attempts: Mapped[int] = mapped_column(default=0)
    next_attempt_at: Mapped[datetime] = mapped_column(default=utcnow)
    last_status: Mapped[int | None]  # HTTP status of the last attempt (None: no answer)
    last_error: Mapped[str | None] = mapped_column(sa.Text)
    delivered_at: Mapped[datetime | None]
    created_at: Mapped[datetime] = mapped_column(default=utcnow)


# The per-method score columns, in the seed's order (Section V-A).
SCORE_COLUMNS = ("sa", "sau", "da", "dau", "db", "dbu", "dc", "dcu")

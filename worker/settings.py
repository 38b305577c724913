"""THE settings object of every graspset process (API, CLI, workers): pydantic-settings, env prefix ``GRASPSET_``.

``sim`` and ``db`` never read the environment; they receive values from here. Build it with
:func:`get_settings` (cached) or ``Settings(**overrides)`` in tests and CLI commands.
"""

from __future__ import annotations

import os
from functools import lru_cache
from pathlib import Path

from pydantic import Field, SecretStr, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict


def _default_cache_dir() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "graspset"


def usable_cores() -> int:
    """The cores this process may run on (its CPU affinity, which a container's cpuset limits; ``os.cpu_count()``
    counts the host's), at least 1: the default number of embedded worker processes."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # not Linux
        return max(1, os.cpu_count() or 1)


class Settings(BaseSettings):
    """Configuration; each field is read from ``GRASPSET_<FIELD>`` (e.g. ``GRASPSET_DATABASE_URL``)."""

    model_config = SettingsConfigDict(env_prefix="GRASPSET_", env_file=".env", extra="ignore")

    # --- stores
    data_dir: Path = Field(
        Path("./graspset-data"), description="directory shared by API and workers (artefacts; the default SQLite file)"
    )
    database_url: str = Field(
        "",
        description="SQLAlchemy URL: postgresql+psycopg://… or a SQLite file; empty = sqlite:///<data_dir>/graspset.db",
    )
    redis_url: str | None = Field(None, description="Redis for the RQ executor; unset = embedded local processes")
    auto_migrate: bool = Field(True, description="apply the Alembic migrations when a process opens the DB")

    # --- jobs and queueing
    queue_name: str = "graspset"
    chunk_size: int = Field(10, ge=1, description="candidates per queue entry")
    job_timeout_s: int = Field(
        4 * 3600,
        ge=10,
        description="RQ job_timeout of one chunk (s); a timed-out chunk is "
        "retried and skips the candidates already written",
    )
    result_ttl_s: int = Field(600, ge=0, description="how long RQ keeps a finished entry (s); results live in SQL")
    failure_ttl_s: int = Field(7 * 24 * 3600, ge=60, description="how long RQ keeps a failed entry (s)")
    retry_max: int = Field(
        3,
        ge=0,
        description="RQ retries of a chunk (crash, lost worker, bug); database and "
        "Redis outages do not spend them (see transient_retry_window_s)",
    )
    retry_backoff_base_s: float = Field(
        0.5, ge=0, description="first backoff delay ceiling (s); doubles per attempt, full jitter (worker.retry)"
    )
    retry_backoff_cap_s: float = Field(10.0, ge=0, description="largest backoff delay (s)")
    transient_retry_window_s: float = Field(
        300.0,
        ge=0,
        description="a step retries a database/Redis outage in-process this "
        "long (s) before handing it back to the queue (which "
        "re-runs it without spending retry_max)",
    )
    crash_retry_base_s: float = Field(
        1.0,
        ge=0,
        description="a queue entry retried after a crash waits up to base·2^(attempt-1) s (full jitter) before it runs",
    )
    crash_retry_cap_s: float = Field(30.0, ge=0, description="largest wait before a crash retry (s)")
    reaper_interval_s: float = Field(10.0, gt=0, description="StartedJobRegistry.cleanup() period (s)")
    redis_reconnect_cap_s: float = Field(
        10.0, gt=0, description="largest wait between a worker's attempts to reach Redis again after an outage (s)"
    )
    stuck_after_s: float = Field(
        900.0,
        gt=0,
        description="/healthz reports a queued/running job as stuck when "
        "neither it nor any of its chunks moved for this long",
    )
    api_reaper: bool = Field(
        True,
        description="the API process also runs the reaper/reconciler (RQ mode), behind "
        "the same Redis lock as the workers, so jobs recover with no worker "
        "left alive to do it",
    )
    reconcile_interval_s: float = Field(30.0, gt=0, description="DB ↔ queue reconciliation period (s)")
    job_monitoring_interval_s: int = Field(
        10,
        ge=1,
        description="RQ heartbeat period; a dead worker's chunk expires "
        "after this + 60 s, then the reaper re-queues it",
    )
    worker_max_jobs: int = Field(
        100, ge=1, description="a `graspset worker` process exits (and is restarted) after this many chunks"
    )
    max_trials_per_job: int = Field(
        2_000_000, ge=1, description="n_candidates × (1 + n_samples) ceiling checked at submit (422 above it)"
    )
    max_trial_sim_s: float = Field(
        60.0, gt=0, description="ceiling on one trial's simulated time (closing timeout + settle + lift + hold), s"
    )
    max_trial_steps: int = Field(
        1_000_000, ge=1, description="ceiling on one trial's integration steps (simulated time / dt)"
    )
    keep_trials: bool = Field(True, description="store per-trial rows")
    cancel_check_interval_s: float = Field(1.0, ge=0, description="how often a running chunk polls the cancel flag")
    tail_split_min_s: float = Field(
        5.0,
        ge=0,
        description="when a chunk finishes and no chunk of its job is left in the queue, the largest running chunk "
        "gives the later half of its pending candidates to a new chunk if that half is expected (mean measured "
        "candidate time) to take at least this long (s); 0 splits whenever a candidate can move",
    )
    tail_split: bool = Field(True, description="split the tail of a job across idle workers (tail_split_min_s)")

    # --- embedded mode
    local_workers: int = Field(
        default_factory=usable_cores, ge=1, description="embedded worker processes (one per core)"
    )
    local_max_tasks_per_child: int = Field(50, ge=1, description="local pool processes are recycled after this")

    # --- sim caches
    cache_dir: Path = Field(
        default_factory=_default_cache_dir, description="local disk cache (convex decompositions of objects)"
    )

    # --- API (used by service/)
    max_upload_bytes: int = Field(50 * 1024 * 1024, ge=1024, description="mesh upload body limit (413 above)")
    max_faces: int = Field(
        500_000, ge=4, description="face limit of an uploaded mesh (declared counts are checked before parsing)"
    )
    upload_parse_memory_bytes: int = Field(
        1024 * 1024 * 1024,
        ge=64 * 1024 * 1024,
        description="address space an upload's parser child may add (RLIMIT_AS); above it the upload is a 413",
    )
    upload_parse_timeout_s: float = Field(
        30.0, gt=0, description="wall-clock limit of an upload's parser child (422 parse-timeout above it)"
    )
    max_hand_upload_bytes: int = Field(
        50 * 1024 * 1024,
        ge=1024,
        description="hand package body limit (POST /v1/hands; 413 above; at most max_upload_bytes applies)",
    )
    max_hand_files: int = Field(200, ge=2, description="files in one hand package (413 above)")
    max_hand_unpacked_bytes: int = Field(
        200 * 1024 * 1024, ge=1024, description="a hand package's unpacked size (413 above, checked while unpacking)"
    )
    hand_build_timeout_s: float = Field(
        120.0, gt=0, description="wall-clock limit of building an uploaded hand once (422 above)"
    )
    max_json_bytes: int = Field(
        1024 * 1024, ge=1024, description="body limit of every other POST/PUT/PATCH (JSON job bodies, forms); 413 above"
    )
    api_keys_read: list[str] = Field(default_factory=list, description="X-API-Key values allowed to read")
    api_keys_submit: list[str] = Field(
        default_factory=list, description="keys allowed to submit and read; both lists empty = open API"
    )
    trusted_proxies: list[str] = Field(
        default_factory=list,
        description="peer IPs whose X-Forwarded-Proto/-Host are believed (a TLS "
        "proxy): the dashboard cookie is Secure when it says https",
    )
    allowed_origins: list[str] = Field(
        default_factory=list, description="extra browser origins allowed to POST/DELETE (CSRF check); own origin always"
    )
    cookie_secure: bool | None = Field(
        None,
        description="force the dashboard cookie's Secure flag on/off; None = "
        "from the request (https, or a trusted proxy's header)",
    )
    session_secret: SecretStr | None = Field(
        None, description="HMAC secret of dashboard session tokens; unset = derived from the API keys"
    )
    session_ttl_s: float = Field(12 * 3600, gt=0, description="lifetime of a dashboard session (s)")
    host: str = "127.0.0.1"
    port: int = 8000

    # --- job-completion callbacks (callback_url of a job body; delivered by the API process)
    callback_allowed_hosts: list[str] = Field(
        default_factory=list,
        description="hosts a job's callback_url may name (exact, or '*.example.org' for its subdomains); empty = "
        "callbacks refused at submit",
    )
    callback_max_attempts: int = Field(8, ge=1, description="POST attempts of a callback before it is given up")
    callback_backoff_base_s: float = Field(
        1.0, ge=0, description="wait before the second attempt (s); doubles per attempt, full jitter"
    )
    callback_backoff_cap_s: float = Field(300.0, ge=0, description="largest wait between callback attempts (s)")
    callback_timeout_s: float = Field(10.0, gt=0, description="HTTP timeout of one callback POST (s)")
    callback_poll_interval_s: float = Field(1.0, gt=0, description="how often the API looks for callbacks due (s)")
    callback_secret: SecretStr | None = Field(
        None,
        description="if set, each callback carries X-Graspset-Signature: sha256=<HMAC-SHA256 of the body, hex>",
    )

    @model_validator(mode="after")
    def _fill_defaults(self) -> Settings:
        if not self.database_url:
            self.database_url = f"sqlite:///{Path(self.data_dir).resolve() / 'graspset.db'}"
        if self.redis_url == "":
            self.redis_url = None
        return self

    @property
    def embedded(self) -> bool:
        """True when no Redis is configured (local process pool executor)."""
        return not self.redis_url


_process_settings: Settings | None = None


def use_settings(settings: Settings) -> None:
    """Make ``settings`` this process's settings: :func:`get_settings` returns them from now on, here and in the
    processes forked or started from here afterwards (RQ work-horses, local pool processes). For processes
    configured on the command line (``graspset worker --db …``), instead of rewriting the environment."""
    global _process_settings
    _process_settings = settings
    get_settings.cache_clear()


@lru_cache(maxsize=1)
def get_settings() -> Settings:
    """The process-wide settings: those given to :func:`use_settings`, else read once from the environment /
    ``.env``."""
    return _process_settings if _process_settings is not None else Settings()

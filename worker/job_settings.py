"""The job body (what a client submits), with the seed's defaults. Pydantic, no ``sim`` import (the API uses it).

Defaults follow the seed (Kim et al. 2013): 1000 candidates and N = 100 samples (Section VI), e_p = 5 mm and
e_R = 5° (Section III-C), early termination after the nominal trial and after 10 perturbed trials with a 0.9
threshold (Section VI), selection "DcU among DbU ≥ 0.9", top 30 (Section VI).
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

#: Key of ``jobs.settings`` under which the worker's plan step records what the job's trials actually use, beside
#: the submitted body: ``{"friction": {"mu_hand", "mu_table", "mu_hand_source", "mu_table_source", "model"}}`` (see
#: ``sim.trial_settings.TrialSettings.effective_friction``). Not part of a request; idempotent re-posts ignore it.
EFFECTIVE_KEY = "effective"


class _Group(BaseModel):
    model_config = ConfigDict(extra="forbid")


class Sampling(_Group):
    n_candidates: int = Field(1000, ge=1, le=100_000, description="grasp candidates to sample and evaluate")
    seed: int = Field(0, ge=0, le=2**63 - 1, description="job seed: candidates and every trial derive from it")


class Uncertainty(_Group):
    e_p_mm: float = Field(5.0, ge=0, le=100, description="expected positional error (mm), half-normal")
    e_r_deg: float = Field(5.0, ge=0, le=90, description="expected rotational error (deg), half-normal")
    n_samples: int = Field(100, ge=0, le=10_000, description="perturbed trials per candidate")
    infeasible_as_failure: bool = Field(
        False,
        description="count perturbed trials whose retreat pose collides as "
        "failures (B = C = 0) instead of leaving them out",
    )


class EarlyTermination(_Group):
    enabled: bool = True
    stage2_samples: int = Field(10, ge=1, le=10_000, description="perturbed trials before the stage-2 check")
    stage2_threshold: float = Field(0.9, ge=0, le=1, description="mean B required to continue past stage 2")
    prefilter: bool = Field(
        True,
        description="static pre-filter before the nominal trial: a kinematic closing must "
        "touch the object with two opposing fingers (or a finger and the palm)",
    )


class Selection(_Group):
    rule: str = Field("DcU|DbU>=0.9", description="order-by method | filters, e.g. 'DcU|DbU>=0.9'")
    top_n: int = Field(30, ge=1, le=100_000)


#: The trial-settings profiles (``sim.trial_settings.PROFILES``; named here so the API needs no ``sim`` import).
TRIAL_PROFILES = ("default", "paper")


class JobSettings(_Group):
    """The settings groups of a job; ``object_id`` and ``hand`` live beside them in the request body."""

    profile: Literal["default", "paper"] = Field(
        "default",
        description="trial settings profile: 'default' (the hand as built: break-away on, closing to "
        "stall) or 'paper' (seed Section V-A: break-away off, per-grasp target joint angles); "
        "the 'trial' overrides apply on top",
    )

    sampling: Sampling = Field(default_factory=Sampling)
    uncertainty: Uncertainty = Field(default_factory=Uncertainty)
    early_termination: EarlyTermination = Field(default_factory=EarlyTermination)
    selection: Selection = Field(default_factory=Selection)
    trial: dict[str, Any] = Field(
        default_factory=dict, description="overrides of sim.trial_settings.TrialSettings fields (SI units)"
    )
    sampler: dict[str, Any] = Field(
        default_factory=dict, description="overrides of sim.sampler.SamplerSettings fields (SI units)"
    )
    chunk_size: int | None = Field(None, ge=1, le=10_000, description="candidates per queue entry")


class JobRequest(JobSettings):
    """``POST /v1/jobs`` body: ``object_id``, ``hand`` and the optional settings groups."""

    object_id: int
    hand: str

    def settings(self) -> JobSettings:
        return JobSettings.model_validate(self.model_dump(exclude={"object_id", "hand"}))

"""The job body a client submits (:class:`JobSpec`), checked whole at submit time, and the ``sim`` settings it builds.

A :class:`JobSpec` is ``object_id`` + ``hand`` + the settings groups of :class:`JobSettings` (sampling, uncertainty,
early termination, selection, trial and sampler overrides). Validation happens in two steps, both before the job row
is written, so a bad body is a 422 before the 202: pydantic checks types and ranges (and the selection rule's
grammar), then :meth:`JobSettings.check` checks the limits (:mod:`worker.limits`) and builds every ``sim`` settings
object the worker will build (:class:`sim.trial_settings.TrialSettings` with the profile, :class:`sim.sampler.
SamplerSettings`, :class:`sim.evaluation.EvaluationPolicy`, :class:`sim.selection.SelectionRule`). The worker builds
them from the stored body with :meth:`JobSettings.from_stored`. Defaults come from :mod:`worker.defaults`.

Only pure-Python ``sim`` modules are imported (no dartpy), so the API process can use this module.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from . import defaults

if TYPE_CHECKING:
    from sim.evaluation import EvaluationPolicy
    from sim.sampler import SamplerSettings
    from sim.selection import SelectionRule
    from sim.trial_settings import TrialSettings

    from .settings import Settings

#: Key of ``jobs.settings`` under which the worker's plan step records what the job's trials actually use, beside
#: the submitted body: ``{"friction": {"mu_hand", "mu_table", "mu_hand_source", "mu_table_source", "model"}}`` (see
#: ``sim.trial_settings.TrialSettings.effective_friction``). Not part of a request; idempotent re-posts ignore it.
EFFECTIVE_KEY = "effective"

TRIAL_PROFILES = defaults.TRIAL_PROFILES


class _Group(BaseModel):
    model_config = ConfigDict(extra="forbid")


class Sampling(_Group):
    n_candidates: int = Field(
        defaults.N_CANDIDATES, ge=1, le=100_000, description="grasp candidates to sample and evaluate"
    )
    seed: int = Field(
        defaults.SEED, ge=0, le=2**63 - 1, description="job seed: candidates and every trial derive from it"
    )


class Uncertainty(_Group):
    e_p_mm: float = Field(defaults.E_P_MM, ge=0, le=100, description="expected positional error (mm), half-normal")
    e_r_deg: float = Field(defaults.E_R_DEG, ge=0, le=90, description="expected rotational error (deg), half-normal")
    n_samples: int = Field(defaults.N_SAMPLES, ge=0, le=10_000, description="perturbed trials per candidate")
    infeasible_as_failure: bool = Field(
        defaults.INFEASIBLE_AS_FAILURE,
        description="count perturbed trials whose retreat pose collides as failures (B = C = 0) instead of leaving "
        "them out",
    )


class EarlyTermination(_Group):
    enabled: bool = defaults.EARLY_TERMINATION
    stage2_samples: int = Field(
        defaults.STAGE2_SAMPLES, ge=1, le=10_000, description="perturbed trials before the stage-2 check"
    )
    stage2_threshold: float = Field(
        defaults.STAGE2_THRESHOLD, ge=0, le=1, description="mean B required to continue past stage 2"
    )
    stopping: Literal["seed", "sprt", "beta"] = Field(
        defaults.STOPPING,
        description="how the perturbed trials stop: 'seed' (nominal fail, then mean B of the first stage2_samples "
        "below stage2_threshold), 'sprt' (Wald's sequential test of p >= p_star at error rates alpha, beta with an "
        "indifference band of ±sprt_delta) or 'beta' (uniform-prior Beta posterior: stop when P(p >= p_star) >= "
        "1 - alpha or <= beta); p = share of perturbed trials that hold the object",
    )
    p_star: float = Field(defaults.P_STAR, gt=0, lt=1, description="sequential rules: the success probability tested")
    alpha: float = Field(defaults.ALPHA, gt=0, lt=0.5, description="sequential rules: accept-error rate / bound")
    beta: float = Field(defaults.BETA, gt=0, lt=0.5, description="sequential rules: reject-error rate / bound")
    sprt_delta: float = Field(
        defaults.SPRT_DELTA, gt=0, lt=0.5, description="SPRT: half-width of the indifference band"
    )
    stop_on_accept: bool = Field(
        defaults.STOP_ON_ACCEPT,
        description="sequential rules: also stop early when the candidate is accepted (false: accepted candidates run "
        "all samples, so their stored scores are full-N)",
    )
    prefilter: bool = Field(
        defaults.PREFILTER,
        description="static pre-filter before the nominal trial: a kinematic closing must touch the object with two "
        "opposing fingers (or a finger and the palm)",
    )


class Records(_Group):
    per_trial: bool = Field(
        defaults.RECORDS_PER_TRIAL,
        description="also store each trial's executable record (its hand pose, final joints, final object-in-hand "
        "pose, contact links) on its trial row; every candidate's record of its nominal trial is always stored",
    )


class Selection(_Group):
    rule: str = Field(defaults.SELECTION_RULE, description="order-by method | filters, e.g. 'DcU|DbU>=0.9'")
    top_n: int = Field(defaults.TOP_N, ge=1, le=100_000)


class GraspFileRef(_Group):
    """A refinement job's candidates: the grasps of an uploaded grasp file (POST /v1/grasp-files), in file order
    (candidate i = grasp i of the file)."""

    id: int = Field(ge=1, le=2**63 - 1, description="id of an uploaded grasp file (POST /v1/grasp-files)")
    limit: int | None = Field(None, ge=1, le=100_000, description="score only the first K grasps of the file")


class JobSettings(_Group):
    """The settings groups of a job; ``object_id`` and ``hand`` live beside them in the request body."""

    profile: Literal["default", "paper"] = Field(
        defaults.PROFILE,
        description="trial settings profile: 'default' (the hand as built: break-away on, closing to "
        "stall) or 'paper' (seed Section V-A: break-away off, per-grasp target joint angles); "
        "the 'trial' overrides apply on top",
    )

    sampling: Sampling = Field(default_factory=Sampling)
    uncertainty: Uncertainty = Field(default_factory=Uncertainty)
    early_termination: EarlyTermination = Field(default_factory=EarlyTermination)
    selection: Selection = Field(default_factory=Selection)
    records: Records = Field(default_factory=Records)
    trial: dict[str, Any] = Field(
        default_factory=dict, description="overrides of sim.trial_settings.TrialSettings fields (SI units)"
    )
    sampler: dict[str, Any] = Field(
        default_factory=dict, description="overrides of sim.sampler.SamplerSettings fields (SI units)"
    )
    chunk_size: int | None = Field(None, ge=1, le=10_000, description="candidates per queue entry")
    grasp_file: GraspFileRef | None = Field(
        None,
        description="a refinement job: score the grasps of this grasp file instead of sampling candidates "
        "(sampling.n_candidates and sampler are then left out; sampling.seed still seeds the trials)",
    )

    @classmethod
    def from_stored(cls, stored: Mapping[str, Any]) -> JobSettings:
        """The settings of a stored job body (``jobs.settings``: the request plus :data:`EFFECTIVE_KEY`); groups
        missing from bodies stored by older versions take today's defaults. Raises ``pydantic.ValidationError``."""
        body = {k: v for k, v in stored.items() if k not in ("object_id", "hand", "callback_url", EFFECTIVE_KEY)}
        return cls.model_validate({k: v for k, v in body.items() if v is not None or k == "chunk_size"})

    # --- the sim settings objects (imported lazily: pure-Python modules, no dartpy)
    def trial_settings(self) -> TrialSettings:
        """The dynamic-trial settings: the profile with the ``trial`` overrides on top."""
        from sim.trial_settings import TrialSettings

        return TrialSettings.profile(self.profile, **self.trial)

    def sampler_settings(self) -> SamplerSettings:
        from sim.sampler import SamplerSettings

        return SamplerSettings(**self.sampler)

    def evaluation_policy(self, keep_trials: bool = True) -> EvaluationPolicy:
        """How many trials each candidate gets (seed Sections III-C and VI); errors in SI (m, rad)."""
        from sim.evaluation import EvaluationPolicy

        unc, et = self.uncertainty, self.early_termination
        return EvaluationPolicy(
            n_samples=unc.n_samples,
            e_p_m=unc.e_p_mm / 1000.0,
            e_r_rad=math.radians(unc.e_r_deg),
            early_termination=et.enabled,
            stage2_samples=et.stage2_samples,
            stage2_threshold=et.stage2_threshold,
            prefilter=et.prefilter,
            stopping=et.stopping,
            p_star=et.p_star,
            alpha=et.alpha,
            beta=et.beta,
            sprt_delta=et.sprt_delta,
            stop_on_accept=et.stop_on_accept,
            keep_trials=keep_trials,
            infeasible_as_failure=unc.infeasible_as_failure,
        )

    def selection_rule(self) -> SelectionRule:
        from sim.selection import SelectionRule

        return SelectionRule.parse(self.selection.rule, top_n=self.selection.top_n)

    def check(self, settings: Settings) -> None:
        """Raise :class:`worker.errors.JobLimitError` listing every problem: the limits of :mod:`worker.limits`
        (``settings`` holds the job-level ceilings), then each ``sim`` settings object that cannot be built."""
        from sim.errors import InvalidSettings

        from .errors import JobLimitError
        from .limits import check_job

        check_job(self.model_dump(mode="json"), settings)
        errors: list[dict[str, Any]] = []
        for loc, build in (
            ("trial", self.trial_settings),
            ("sampler", self.sampler_settings),
            ("uncertainty", self.evaluation_policy),
            ("selection", self.selection_rule),
        ):
            try:
                build()
            except (TypeError, ValueError, InvalidSettings) as exc:
                errors.append({"loc": [loc], "msg": f"{type(exc).__name__}: {exc}"})
        if errors:
            raise JobLimitError(errors)


class JobSpec(JobSettings):
    """``POST /v1/jobs`` body (and ``graspset generate``'s job): ``object_id``, ``hand`` and the optional settings
    groups. The selection rule's grammar is checked here (a pydantic error), the rest by :meth:`check`."""

    object_id: int = Field(ge=1, le=2**63 - 1, description="id of an uploaded object (POST /v1/objects)")
    hand: str = Field(min_length=1, max_length=200, description="hand name (GET /v1/hands)")
    callback_url: str | None = Field(
        None,
        min_length=1,
        max_length=2000,
        description="POSTed the job's final JSON (GET /v1/jobs/{id}) when the job ends, with retries and backoff; its "
        "host must be in the server's GRASPSET_CALLBACK_ALLOWED_HOSTS",
    )

    @model_validator(mode="before")
    @classmethod
    def _refinement_has_no_sampling(cls, data: Any) -> Any:
        if isinstance(data, Mapping) and data.get("grasp_file") is not None:
            sampling = data.get("sampling") or {}
            if (isinstance(sampling, Mapping) and "n_candidates" in sampling) or data.get("sampler"):
                raise ValueError(
                    "a refinement job (grasp_file) takes its candidates from the file: leave out "
                    "sampling.n_candidates and sampler (grasp_file.limit scores only the first K grasps)"
                )
        return data

    @model_validator(mode="after")
    def _check_rule(self) -> JobSpec:
        try:
            self.selection_rule()
        except Exception as exc:  # the parser's own error; its message says what is wrong
            raise ValueError(f"invalid selection rule: {exc}") from exc
        return self

    def settings(self) -> JobSettings:
        return JobSettings.model_validate(self.model_dump(exclude={"object_id", "hand", "callback_url"}))

    def stored_settings(self) -> dict[str, Any]:
        """What ``jobs.settings`` holds for this body (:func:`worker.commands.create_job`)."""
        out = {"object_id": self.object_id, "hand": self.hand, **self.settings().model_dump(mode="json")}
        if out.get("grasp_file") is None:
            out.pop("grasp_file", None)  # bodies of sampled jobs stay as they were before refinement jobs
        if self.callback_url is not None:
            out["callback_url"] = self.callback_url
        return out

    def with_candidates(self, n: int) -> JobSpec:
        """This body with ``sampling.n_candidates = n`` (a refinement job: the grasps it takes from its file)."""
        return self.model_copy(update={"sampling": self.sampling.model_copy(update={"n_candidates": int(n)})})


def check_callback_url(url: str, allowed_hosts: list[str]) -> None:
    """Raise :class:`worker.errors.CallbackNotAllowed` unless ``url`` is an http(s) URL whose host is in
    ``allowed_hosts`` (exact names, case-insensitive; ``*.example.org`` allows its subdomains)."""
    from urllib.parse import urlsplit

    from .errors import CallbackNotAllowed

    try:
        parts = urlsplit(url)
        host = (parts.hostname or "").lower()
        parts.port  # noqa: B018 - raises ValueError for a malformed port
    except ValueError as exc:
        raise CallbackNotAllowed(f"callback_url is not a valid URL: {exc}") from exc
    if parts.scheme not in ("http", "https") or not host:
        raise CallbackNotAllowed("callback_url must be an http:// or https:// URL with a host")
    if parts.username or parts.password:
        raise CallbackNotAllowed("callback_url must not carry credentials")
    for allowed in (h.lower() for h in allowed_hosts):
        if host == allowed or (allowed.startswith("*.") and host.endswith(allowed[1:])):
            return
    raise CallbackNotAllowed(
        f"callback host {host!r} is not allowed; the server accepts "
        + (", ".join(allowed_hosts) if allowed_hosts else "no callback hosts")
        + " (GRASPSET_CALLBACK_ALLOWED_HOSTS)"
    )


def check_grasps_for_hand(hand: str, file_format: str, grasps: list[dict[str, Any]]) -> None:
    """Raise :class:`worker.errors.GraspsDoNotFitHand` when a grasp file's grasps cannot be run with ``hand``: an
    ACRONYM file holds Franka gripper base frames (the ``parallel_jaw`` hand only), and every grasp's joints must
    be the hand's preshape DOFs within their limits. Hands ``sim.hands`` does not build here are not checked."""
    from sim.errors import SimError
    from sim.hands import get_hand

    from .errors import GraspsDoNotFitHand

    if file_format == "acronym" and hand != "parallel_jaw":
        raise GraspsDoNotFitHand(
            [
                {
                    "loc": ["grasp_file"],
                    "msg": "an ACRONYM file's poses are Franka gripper base frames: use hand 'parallel_jaw'",
                }
            ]
        )
    try:
        spec = get_hand(hand)
    except (SimError, KeyError, ValueError):
        return
    errors: list[dict[str, Any]] = []
    for i, g in enumerate(grasps):
        try:
            spec.resolve_joints(g.get("joints") or {})
        except SimError as exc:
            errors.append({"loc": ["grasp_file", "grasps", i], "msg": str(exc)})
            if len(errors) >= 20:
                break
    if errors:
        raise GraspsDoNotFitHand(errors)


def submitted_settings(stored: Mapping[str, Any]) -> dict[str, Any]:
    """A stored job body without what the worker added (:data:`EFFECTIVE_KEY`): the body as submitted."""
    return {k: v for k, v in stored.items() if k != EFFECTIVE_KEY}

"""``graspset generate | serve | worker | jobs | db``: the service from the command line.

``generate`` runs one whole job embedded (the SQLite file and local worker processes by default; RQ when a Redis
URL is configured, then ``graspset worker`` processes must be running) and prints the grasp set. Heavy imports
(sim, the web stack, rq) happen inside the handlers so ``graspset --help`` stays fast.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from worker import defaults
from worker.defaults import TRIAL_PROFILES

EXIT_INVALID_INPUT = 2

#: ``generate`` asks for confirmation (interactive) or ``--yes`` when the worst-case estimate exceeds this (s).
CONFIRM_ABOVE_S = 15 * 60.0
#: Calibration of the cost estimate: at most this many nominal trials, stopping once this much time was spent (s).
CALIBRATION_TRIALS = 3
CALIBRATION_BUDGET_S = 4.0
#: Seconds between plain progress lines on stderr when it is not a terminal (``--progress-every``).
PROGRESS_EVERY_S = 10.0


def register(subparsers: argparse._SubParsersAction) -> None:
    _register_generate(subparsers)
    _register_serve(subparsers)
    _register_worker(subparsers)
    _register_jobs(subparsers)
    _register_db(subparsers)


# ------------------------------------------------------------------------------------------------ shared helpers
def _add_store_args(p: argparse.ArgumentParser, redis: bool = True) -> None:
    p.add_argument(
        "--db",
        metavar="URL",
        help="SQLAlchemy database URL (default: GRASPSET_DATABASE_URL or sqlite:///<GRASPSET_DATA_DIR>/graspset.db)",
    )
    if redis:
        p.add_argument(
            "--redis",
            metavar="URL",
            help="Redis URL for the RQ executor (default: GRASPSET_REDIS_URL; unset = embedded local processes)",
        )


def _settings(args: argparse.Namespace, **extra: Any):
    """The process settings (environment / .env), with command-line overrides."""
    from worker.settings import Settings

    overrides = {k: v for k, v in extra.items() if v is not None}
    if getattr(args, "db", None):
        overrides["database_url"] = args.db
    if getattr(args, "redis", None):
        overrides["redis_url"] = args.redis
    return Settings(**overrides)


def _err(message: str) -> None:
    print(f"graspset: error: {message}", file=sys.stderr)


# ------------------------------------------------------------------------------------------------------ generate
def _register_generate(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "generate",
        help="generate a grasp set for one mesh (embedded: SQLite + local processes)",
        description="Ingest MESH, run a whole grasp-set job and print the ranked grasp set.",
    )
    p.add_argument("mesh", metavar="MESH", type=Path, help="mesh file (STL, OBJ, PLY, OFF, GLB, DAE)")
    p.add_argument("--mass", type=float, required=True, metavar="KG", help="object mass, kg")
    p.add_argument(
        "--hand",
        required=True,
        help="hand: a name (barrett, parallel_jaw, robotiq_2f85, or an uploaded one) or an uploaded hand's sha256 id",
    )
    p.add_argument("--units", default="m", choices=("m", "cm", "mm", "in"), help="unit of the mesh file (default m)")
    p.add_argument(
        "--mu-hand",
        type=float,
        default=0.5,
        help="hand–object friction (default 0.5: Kim et al. 2013, Table II Pop-Tarts; mug 0.47)",
    )
    p.add_argument(
        "--mu-table",
        type=float,
        default=0.3,
        help="object–table friction (default 0.3: Kim et al. 2013, Table II Pop-Tarts; mug 0.19)",
    )
    p.add_argument("--name", help="object name (default: the file name)")
    p.add_argument(
        "--allow-multiple-bodies",
        action="store_true",
        help="accept pieces more than 0.5 mm apart as one rigid object (touching or overlapping pieces, "
        "e.g. a convex decomposition, are one body without it)",
    )
    p.add_argument(
        "--candidates",
        type=int,
        default=defaults.N_CANDIDATES,
        metavar="N",
        help=f"candidates (Kim et al. 2013, VI: {defaults.N_CANDIDATES})",
    )
    p.add_argument(
        "--samples",
        type=int,
        default=defaults.N_SAMPLES,
        metavar="N",
        help=f"perturbed trials per candidate (Kim et al. 2013: {defaults.N_SAMPLES})",
    )
    p.add_argument("--seed", type=int, default=defaults.SEED, metavar="S", help=f"job seed (default {defaults.SEED})")
    p.add_argument(
        "--e-p-mm",
        type=float,
        default=defaults.E_P_MM,
        help=f"expected position error, mm (Kim et al. 2013, III-C: {defaults.E_P_MM:g})",
    )
    p.add_argument(
        "--e-r-deg",
        type=float,
        default=defaults.E_R_DEG,
        help=f"expected rotation error, degrees (Kim et al. 2013, III-C: {defaults.E_R_DEG:g})",
    )
    p.add_argument("--no-early-termination", action="store_true", help="run every trial of every candidate")
    p.add_argument(
        "--records-per-trial",
        action="store_true",
        help="store every trial's executable record (hand pose, final joints, object-in-hand pose, contact links), "
        "not only each candidate's nominal one (the job's records.per_trial)",
    )
    p.add_argument(
        "--stopping",
        choices=defaults.STOPPING_RULES,
        default=defaults.STOPPING,
        help="when a candidate's perturbed trials stop: seed (Kim et al. 2013, Section VI: mean B of the first 10 "
        "below 0.9), sprt (Wald's sequential test of p >= 0.9 at 5 %% error rates) or beta (Beta posterior) "
        f"(default {defaults.STOPPING})",
    )
    p.add_argument(
        "--profile",
        choices=TRIAL_PROFILES,
        default=defaults.PROFILE,
        help="trial settings profile: default (the hand as built) or paper (Kim et al. 2013, Section V-A: break-away "
        "off, per-grasp target joint angles)",
    )
    p.add_argument(
        "--infeasible-as-failure",
        action="store_true",
        help="count perturbed trials whose retreat pose collides as failures (default: left out)",
    )
    p.add_argument(
        "--rule", default=defaults.SELECTION_RULE, help=f'selection rule (default "{defaults.SELECTION_RULE}")'
    )
    p.add_argument("--top-n", type=int, default=defaults.TOP_N, help=f"grasp-set size (default {defaults.TOP_N})")
    p.add_argument("--chunk-size", type=int, metavar="N", help="candidates per work item (default: settings)")
    p.add_argument("--workers", type=int, metavar="N", help="local worker processes (default: one per usable core)")
    _add_store_args(p)
    p.add_argument(
        "--json",
        action="store_true",
        help='print {"job_id", "grasp_set", "counts", "wall_time_s"} as JSON instead of a table',
    )
    p.add_argument("--timeout", type=float, metavar="S", help="give up (and cancel the job) after S seconds")
    p.add_argument(
        "--yes",
        "-y",
        action="store_true",
        help=f"start without asking even if the estimate exceeds {CONFIRM_ABOVE_S / 60:g} min",
    )
    p.add_argument(
        "--progress-every",
        type=float,
        default=PROGRESS_EVERY_S,
        metavar="S",
        help=f"when stderr is not a terminal, print a progress line every S seconds "
        f"(default {PROGRESS_EVERY_S:g}; 0 = none)",
    )
    p.set_defaults(handler=cmd_generate)


def cmd_generate(args: argparse.Namespace) -> int:
    from worker import commands
    from worker.errors import AppError
    from worker.runtime import get_database

    t0 = time.monotonic()
    if not args.mesh.is_file():
        _err(f"no such mesh file: {args.mesh}")
        return EXIT_INVALID_INPUT
    settings = _settings(args, local_workers=args.workers)
    db = get_database(settings.database_url, migrate=settings.auto_migrate)
    obj = _ingest(db, args)
    if obj is None:
        return EXIT_INVALID_INPUT
    try:
        spec = _job_spec(args, obj.id)
    except ValueError as exc:  # pydantic.ValidationError: say which setting is wrong
        _err(f"invalid job settings: {exc}")
        return EXIT_INVALID_INPUT
    if not _cost_accepted(obj, args, settings):
        return 1
    executor = commands.make_executor(settings, database_url=settings.database_url, n_workers=args.workers)
    try:
        try:
            job, _ = commands.submit(db, executor, spec, settings=settings)
        except AppError as exc:  # unknown hand, job limits
            _err(str(exc))
            return EXIT_INVALID_INPUT
        job = _wait_with_progress(
            db, executor, job.id, quiet=args.json, timeout_s=args.timeout, every_s=args.progress_every
        )
    finally:
        executor.close()
    return _report(db, job, args, wall_time_s=time.monotonic() - t0, settings=settings)


def _ingest(db, args: argparse.Namespace):
    """The ``objects`` row of the mesh file (None after printing why the mesh is invalid)."""
    from service.ingest import file_type_from_name, ingest_object
    from sim.errors import InvalidMesh

    try:
        return ingest_object(
            db,
            args.mesh.read_bytes(),
            file_type=file_type_from_name(args.mesh.name),
            units=args.units,
            mass_kg=args.mass,
            mu_hand=args.mu_hand,
            mu_table=args.mu_table,
            name=args.name or args.mesh.stem,
            allow_multiple_bodies=args.allow_multiple_bodies,
        ).object
    except InvalidMesh as exc:
        _err(f"invalid mesh {args.mesh} ({exc.defect}): {exc.message}")
        return None


def _job_spec(args: argparse.Namespace, object_id: int):
    """The job body of the flags (:class:`worker.spec.JobSpec`; ``pydantic.ValidationError`` if one is out of range)."""
    from worker.spec import JobSpec

    request: dict[str, Any] = {
        "object_id": object_id,
        "hand": args.hand,
        "profile": args.profile,
        "sampling": {"n_candidates": args.candidates, "seed": args.seed},
        "uncertainty": {
            "e_p_mm": args.e_p_mm,
            "e_r_deg": args.e_r_deg,
            "n_samples": args.samples,
            "infeasible_as_failure": args.infeasible_as_failure,
        },
        "early_termination": {"enabled": not args.no_early_termination, "stopping": args.stopping},
        "selection": {"rule": args.rule, "top_n": args.top_n},
        "records": {"per_trial": args.records_per_trial},
    }
    if args.chunk_size:
        request["chunk_size"] = args.chunk_size
    return JobSpec.model_validate(request)


def _cost_accepted(obj, args: argparse.Namespace, settings) -> bool:
    """Print the cost estimate; above :data:`CONFIRM_ABOVE_S` ask (interactive, no ``--yes``). True = start."""
    estimate = estimate_cost(
        obj,
        args.hand,
        settings,
        n_candidates=args.candidates,
        n_samples=args.samples,
        workers=_worker_count(settings, args.workers),
    )
    print(estimate.describe(), file=sys.stderr)
    if estimate.worst_s is None or estimate.worst_s <= CONFIRM_ABOVE_S or args.yes:
        return True
    if not (sys.stdin.isatty() and sys.stderr.isatty()):
        print("graspset: (not interactive: starting without asking; pass --yes to silence this note)", file=sys.stderr)
        return True
    if _confirm(f"This job may take up to {_duration(estimate.worst_s)}. Start it? [y/N] "):
        return True
    _err("not started (pass --yes to start without asking, or lower --candidates / --samples)")
    return False


def _duration(seconds: float) -> str:
    """A duration for people: "45 s", "12 min", "3.2 h"."""
    if seconds < 90:
        return f"{seconds:.0f} s"
    if seconds < 5400:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"


def _confirm(question: str) -> bool:
    print(question, end="", file=sys.stderr, flush=True)
    try:
        return input().strip().lower() in ("y", "yes")
    except EOFError:
        return False


def _worker_count(settings, requested: int | None) -> int:
    """Processes that will run the job: the local pool's size, or the RQ workers registered now (at least 1)."""
    if not settings.redis_url:
        return max(1, int(requested or settings.local_workers))
    try:
        from redis import Redis
        from rq import Worker

        conn = Redis.from_url(settings.redis_url, socket_timeout=3, socket_connect_timeout=3)
        try:
            return max(1, len(Worker.all(connection=conn)))
        finally:
            conn.close()
    except Exception:  # noqa: BLE001 - the estimate is advice; the submit reports a real Redis problem
        return 1


@dataclass(frozen=True)
class CostEstimate:
    """What a job will cost: worst-case trials (every candidate runs all samples) and time at the measured rate."""

    n_candidates: int
    n_samples: int
    workers: int
    s_per_trial: float | None  # wall seconds per trial measured here on this object and hand (None: not measured)
    measured_trials: int

    @property
    def worst_trials(self) -> int:
        return self.n_candidates * (1 + self.n_samples)

    @property
    def worst_s(self) -> float | None:
        """Worst-case wall time (s) = trials × s/trial / workers."""
        return None if self.s_per_trial is None else self.worst_trials * self.s_per_trial / self.workers

    def describe(self) -> str:
        head = (
            f"estimate: {self.n_candidates} candidates × (1 + {self.n_samples}) trials = {self.worst_trials} "
            f"trials at most"
        )
        if self.worst_s is None:
            return head + " (could not time a trial here to estimate the duration)"
        return (
            f"{head}; {self.s_per_trial:.2f} s per trial (measured on {self.measured_trials} trial"
            f"{'s' if self.measured_trials != 1 else ''} here) / {self.workers} worker"
            f"{'s' if self.workers != 1 else ''} → up to {_duration(self.worst_s)} plus the workers' start-up. "
            f"Early termination usually stops most candidates after the nominal trial or the first 10 "
            f"perturbed ones, so the job is often several times faster."
        )


def estimate_cost(
    obj_row, hand_name: str, settings, *, n_candidates: int, n_samples: int, workers: int
) -> CostEstimate:
    """Time up to ``CALIBRATION_TRIALS`` nominal trials of sampled candidates on this object and hand.

    Loads the object as a worker does (its convex decomposition goes into ``settings.cache_dir``, so the workers
    start warm). Any failure leaves ``s_per_trial`` None: the estimate is advice, never a reason to refuse a job.
    """
    try:
        import numpy as np

        from sim.hands import get_hand
        from sim.sampler import SamplerSettings, sample_candidates
        from sim.trial import run_trial
        from sim.trial_settings import TrialSettings
        from worker.sim_inputs import load_object_model

        model = load_object_model(obj_row, settings)
        hand = get_hand(hand_name)
        grasps = sample_candidates(model, hand, CALIBRATION_TRIALS, np.random.default_rng(0), SamplerSettings())
        times: list[float] = []
        t0 = time.monotonic()
        for g in grasps:
            t = time.monotonic()
            run_trial(model, hand, g, TrialSettings())
            times.append(time.monotonic() - t)
            if time.monotonic() - t0 > CALIBRATION_BUDGET_S:
                break
        rate = sum(times) / len(times) if times else None
        return CostEstimate(n_candidates, n_samples, workers, rate, len(times))
    except Exception:  # noqa: BLE001 - see the docstring
        return CostEstimate(n_candidates, n_samples, workers, None, 0)


def _progress_line(job) -> str:
    from db.queries import job_rate

    rate, eta = job_rate(job)
    status = str(getattr(job.status, "value", job.status))
    text = (
        f"graspset: job {job.id[:8]} {status}: {job.candidates_done}/{job.candidates_planned or '?'} candidates, "
        f"{job.trials_done} trials"
    )
    if rate:
        text += f", {rate:.1f} trials/s"
    if eta:
        text += f", about {_duration(eta)} left"
    return text


def _wait_with_progress(
    db, executor, job_id: str, *, quiet: bool, timeout_s: float | None, every_s: float = PROGRESS_EVERY_S
):
    """Poll the job to a terminal state with a rich progress bar on stderr (a terminal), or a plain progress line
    every ``every_s`` seconds (not a terminal: logs, pipes, CI); Ctrl-C cancels the job."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from db.queries import get_job, job_rate
    from worker import commands

    console = Console(stderr=True)
    progress = Progress(
        TextColumn("[bold]job {task.fields[job]}[/] {task.fields[status]}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("candidates · {task.fields[trials]} trials · {task.fields[rate]}"),
        TimeElapsedColumn(),
        console=console,
        disable=quiet or not console.is_terminal,
        transient=False,
    )
    plain = not console.is_terminal and every_s > 0
    last_line = [time.monotonic()]
    with progress:
        task = progress.add_task("job", total=None, job=job_id[:8], status="queued", trials=0, rate="")

        def on_progress(job) -> None:
            if plain:
                now = time.monotonic()
                terminal = str(getattr(job.status, "value", job.status)) in ("succeeded", "failed", "canceled")
                if now - last_line[0] >= every_s or terminal:
                    last_line[0] = now
                    print(_progress_line(job), file=sys.stderr, flush=True)
            rate, eta = job_rate(job)
            text = f"{rate:.1f} trials/s" + (f", ETA {eta:.0f} s" if eta else "") if rate else ""
            progress.update(
                task,
                total=job.candidates_planned or None,
                completed=job.candidates_done,
                status=str(getattr(job.status, "value", job.status)),
                trials=job.trials_done,
                rate=text,
            )

        try:
            return commands.wait_for_job(db, job_id, timeout_s=timeout_s, poll_s=0.5, on_progress=on_progress)
        except (KeyboardInterrupt, TimeoutError) as exc:
            console.print(
                f"[yellow]{'interrupted' if isinstance(exc, KeyboardInterrupt) else exc}: canceling job {job_id}[/]"
            )
            commands.cancel(db, executor, job_id)
            with db.session() as s:
                return get_job(s, job_id)


def _report(db, job, args, *, wall_time_s: float, settings) -> int:
    from db.models import JobStatus
    from db.queries import grasp_set_id_for_job
    from service import views
    from service.explain import explain_job

    with db.session() as s:
        gs_id = grasp_set_id_for_job(s, job.id)
        grasp_set = views.grasp_set_public(s, gs_id) if gs_id is not None else None
        explanation = explain_job(s, job)
    status = JobStatus(job.status)
    # The same keys as the API's job "counts", plus the trial totals.
    counts = {
        **views.job_counts(job).model_dump(),
        "trials_done": job.trials_done,
        "trials_planned": job.trials_planned,
    }
    grasps = [g.model_dump(mode="json") for g in grasp_set.grasps] if grasp_set else []
    if args.json:
        print(
            json.dumps(
                {
                    "job_id": job.id,
                    "status": status.value,
                    "grasp_set_id": gs_id,
                    "grasp_set": grasps,
                    "counts": counts,
                    "wall_time_s": round(wall_time_s, 3),
                    "database_url": _safe_url(settings.database_url),
                    "error": job.error,
                    "explanation": explanation,
                }
            )
        )
    else:
        _print_table(job, grasp_set, counts, wall_time_s, settings, explanation)
    return 0 if status == JobStatus.succeeded else 1


def _safe_url(url: str) -> str:
    import sqlalchemy as sa

    return sa.engine.make_url(url).render_as_string(hide_password=True)


def _ci95(se: float | None) -> str:
    return "" if se is None or not math.isfinite(se) else f" ± {1.96 * se:.3f}"


def _fmt(v: float | None) -> str:
    return "—" if v is None else f"{v:.3f}"


def _fmt_p(p: float | None, ci: list[float] | None) -> str:
    """``0.90 [0.60, 0.98]``: the success probability and its Wilson 95 % interval (— when none)."""
    return "—" if p is None or ci is None else f"{p:.2f} [{ci[0]:.2f}, {ci[1]:.2f}]"


def _print_table(job, grasp_set, counts: dict, wall_time_s: float, settings, explanation: dict | None = None) -> None:
    from rich.console import Console
    from rich.table import Table

    console = Console(width=None if sys.stdout.isatty() else 140)  # no wrapping of the table in pipes and logs
    status = getattr(job.status, "value", job.status)
    if grasp_set is not None and grasp_set.grasps:
        table = Table(
            title=f"grasp set {grasp_set.id} — rule {grasp_set.rule.get('rule', grasp_set.rule)}, "
            f"{grasp_set.n_members} grasps (hand {grasp_set.hand})"
        )
        for col in (
            "rank",
            "cand.",
            "DbU ± 95% CI",
            "DcU ± 95% CI",
            "p held [95% CI]",
            "Db",
            "Dc",
            "position (mm)",
            "quaternion (w,x,y,z)",
        ):
            table.add_column(col, justify="right" if col not in ("position (mm)", "quaternion (w,x,y,z)") else "left")
        for g in grasp_set.grasps:
            sc = g.scores
            pos = ", ".join(f"{1000 * v:.1f}" for v in g.pose.position_m)
            quat = ", ".join(f"{v:.3f}" for v in g.pose.quaternion_wxyz)
            table.add_row(
                str(g.rank),
                str(g.candidate_index),
                _fmt(sc.dbu) + _ci95(sc.dbu_se),
                _fmt(sc.dcu) + _ci95(sc.dcu_se),
                _fmt_p(g.p_success, g.p_success_ci95),
                _fmt(sc.db),
                _fmt(sc.dc),
                pos,
                quat,
            )
        console.print(table)
    console.print(
        f"job {job.id}: {status} in {wall_time_s:.1f} s — {counts['candidates_done']}/"
        f"{counts['candidates_planned']} candidates, {counts['trials_done']} trials "
        f"(worst case {counts['trials_planned']}); {counts['stopped_prefilter']} dropped by the "
        f"pre-filter; early termination: {counts['stopped_nominal']} at the "
        f"nominal trial, {counts['stopped_stage2']} at stage 2; {counts['ran_full']} ran all samples; "
        f"{counts['trials_infeasible']} perturbed trials infeasible (retreat pose collides)",
        soft_wrap=True,
    )
    if job.error:
        console.print(f"[red]error:[/] {job.error.get('detail', job.error)}", soft_wrap=True)
    if explanation:
        from rich.markup import escape

        from service.explain import format_explanation

        for line in format_explanation(explanation):
            console.print(escape(line), soft_wrap=True)
    if grasp_set is not None:
        console.print(
            "DbU / DcU: mean Measure B / C over the perturbed trials (Kim et al. 2013). B: 1 = held by ≥ 3 "
            "links, 0.5 = 2 links, 0 = dropped. C: 1 = did not move in the hand, 0 = moved ≥ 5 cm or 30°; a "
            "drop scores C ≈ 0.5 (the object stays behind but does not turn), so read C with B.",
            soft_wrap=True,
        )
    where = _safe_url(settings.database_url)
    console.print(
        f"stored in {where} (job {job.id}" + (f", grasp set {grasp_set.id})" if grasp_set else ")"), soft_wrap=True
    )


# ------------------------------------------------------------------------------------------------------- serve
def _register_serve(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("serve", help="run the REST API (uvicorn); embedded executor when no Redis is configured")
    p.add_argument("--host", help="bind address (default: GRASPSET_HOST or 127.0.0.1)")
    p.add_argument("--port", type=int, help="port (default: GRASPSET_PORT or 8000)")
    p.add_argument("--workers", type=int, metavar="N", help="local worker processes in embedded mode")
    p.add_argument("--no-dashboard", action="store_true", help="serve the API only")
    p.add_argument("--log-level", default="info", choices=("critical", "error", "warning", "info", "debug"))
    _add_store_args(p)
    p.set_defaults(handler=cmd_serve)


def cmd_serve(args: argparse.Namespace) -> int:
    import uvicorn

    from service.app import create_app

    settings = _settings(args, local_workers=args.workers)
    app = create_app(settings, dashboard=not args.no_dashboard)
    mode = f"RQ on {_safe_url(settings.redis_url)}" if settings.redis_url else "embedded local processes"
    print(
        f"graspset API on http://{args.host or settings.host}:{args.port or settings.port} "
        f"(db {_safe_url(settings.database_url)}, executor: {mode})",
        file=sys.stderr,
    )
    uvicorn.run(app, host=args.host or settings.host, port=args.port or settings.port, log_level=args.log_level)
    return 0


# ------------------------------------------------------------------------------------------------------ worker
def _register_worker(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("worker", help="run an RQ worker (needs a Redis URL); re-registers every K jobs")
    p.add_argument(
        "--max-jobs",
        type=int,
        metavar="K",
        help="re-register the worker after K chunks (default: GRASPSET_WORKER_MAX_JOBS)",
    )
    p.add_argument("--burst", action="store_true", help="exit when the queue is empty")
    p.add_argument("--name", help="worker name prefix (default: graspset-<hostname>-<pid>)")
    p.add_argument(
        "--check",
        action="store_true",
        help="health check: exit 0 if a worker of this host is registered in Redis, else 1",
    )
    _add_store_args(p)
    p.set_defaults(handler=cmd_worker)


def cmd_worker(args: argparse.Namespace) -> int:
    """An RQ worker on the project's queue (JSON serializer, reaper thread); every chunk runs in a freshly forked
    work-horse process and the worker re-registers every ``--max-jobs`` chunks (:func:`worker.rq_worker.run`)."""
    settings = _settings(args, worker_max_jobs=args.max_jobs)
    if not settings.redis_url:
        _err(
            "graspset worker needs a Redis URL (--redis or GRASPSET_REDIS_URL); "
            "without one, `graspset serve` / `generate` run the work in local processes"
        )
        return EXIT_INVALID_INPUT
    if args.check:
        return _worker_check(settings, args.name)
    import logging

    from worker.rq_worker import run
    from worker.settings import use_settings

    use_settings(settings)  # the job functions in the forked work-horses read get_settings(): these, with the flags

    logging.basicConfig(level=logging.WARNING, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    return run(settings, burst=args.burst, name=args.name)


def _worker_name_prefix(name: str | None) -> str:
    import socket

    return name or f"graspset-{socket.gethostname()}"  # worker.rq_worker's default naming


def _worker_check(settings, name: str | None) -> int:
    from redis import Redis
    from rq import Worker

    prefix = _worker_name_prefix(name)
    from worker.rq_worker import STARTING_KEY

    conn = Redis.from_url(settings.redis_url, socket_timeout=5, socket_connect_timeout=5)
    try:
        names = [w.name for w in Worker.all(connection=conn)]
        starting = [k.decode() for k in conn.scan_iter(match=f"{STARTING_KEY}{prefix}*", count=100)]
    except Exception as exc:  # noqa: BLE001 - unreachable Redis = unhealthy
        _err(f"cannot list workers: {exc}")
        return 1
    finally:
        conn.close()
    # A worker that has started (its marker) but is still importing and warming up counts as up.
    return 0 if any(n.startswith(prefix) for n in names) or starting else 1


# -------------------------------------------------------------------------------------------------------- jobs
def _register_jobs(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("jobs", help="list jobs (newest first)")
    p.add_argument(
        "--status",
        action="append",
        choices=("queued", "running", "succeeded", "failed", "canceled"),
        help="only jobs in this status (repeatable)",
    )
    p.add_argument("--limit", type=int, default=20)
    p.add_argument("--json", action="store_true")
    p.add_argument("--wide", action="store_true", help="full job ids and trials/s (wider than 80 columns)")
    _add_store_args(p, redis=False)
    p.set_defaults(handler=cmd_jobs)


def cmd_jobs(args: argparse.Namespace) -> int:
    from service import views
    from worker.runtime import get_database

    settings = _settings(args)
    db = get_database(settings.database_url, migrate=settings.auto_migrate)
    with db.session() as s:
        rows = [views.job_public(r) for r in views.job_rows(s, status=args.status, limit=args.limit)]
    if args.json:
        print(json.dumps([r.model_dump(mode="json") for r in rows]))
        return 0
    print_jobs_table(rows, _safe_url(settings.database_url), wide=args.wide)
    return 0


def print_jobs_table(rows: list, where: str, *, wide: bool = False, console=None) -> None:
    """The ``jobs`` table. Narrow (default) fits 80 columns: the first 8 characters of each job id, no trials/s,
    creation time without the year. ``wide``: full ids and trials/s."""
    from rich.console import Console
    from rich.table import Table

    console = console or Console()
    table = Table(
        title=f"jobs in {where}",
        box=None,
        pad_edge=False,
        title_justify="left",
        header_style="bold",
        caption=None if wide or not rows else "job ids shortened to 8 characters: --wide or --json for the full ids",
        caption_justify="left",
    )
    cols = (
        ["job", "status", "obj", "hand", "candidates", "trials"] + (["trials/s"] if wide else []) + ["set", "created"]
    )
    for col in cols:
        table.add_column(
            col, no_wrap=True, justify="right" if col in ("obj", "candidates", "trials", "trials/s", "set") else "left"
        )
    for r in rows:
        cells = [
            r.id if wide else r.id[:8],
            r.status,
            str(r.object_id),
            r.hand,
            f"{r.counts.candidates_done}/{r.counts.candidates_planned}",
            str(r.trials_done),
        ]
        if wide:
            cells.append("" if r.trials_per_s is None else f"{r.trials_per_s:.1f}")
        cells += [
            "" if r.grasp_set_id is None else str(r.grasp_set_id),
            r.created_at.strftime("%Y-%m-%d %H:%M:%S" if wide else "%m-%d %H:%M"),
        ]
        table.add_row(*cells)
    console.print(table, soft_wrap=wide)


# ---------------------------------------------------------------------------------------------------------- db
def _register_db(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("db", help="database maintenance")
    dsub = p.add_subparsers(dest="db_command", metavar="ACTION")
    dsub.required = True
    up = dsub.add_parser("upgrade", help="apply the Alembic migrations (idempotent)")
    _add_store_args(up, redis=False)
    up.set_defaults(handler=cmd_db_upgrade)


def cmd_db_upgrade(args: argparse.Namespace) -> int:
    from db.migrate import upgrade

    settings = _settings(args)
    revision = upgrade(settings.database_url)
    print(f"{_safe_url(settings.database_url)} is at revision {revision}")
    return 0

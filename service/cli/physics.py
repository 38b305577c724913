"""``graspset trial`` (one dynamic grasping trial) and ``graspset score`` (score a grasp file under uncertainty).

Both load the mesh with explicit units, place it on the table and build the hand as the library does; ``sim`` is
imported inside the handlers so ``graspset --help`` stays fast. Invalid input (mesh, grasp, settings) prints one
line naming the defect and exits with status 2.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from worker import defaults

HANDS = ("barrett", "parallel_jaw", "robotiq_2f85")
EXIT_INVALID_INPUT = 2


def _hand_arg(text: str) -> str:
    """A built-in hand's name or a ``*.hand.toml`` file (a hand of your own, see ``graspset hands check``)."""
    if text in HANDS or (text.endswith(".hand.toml") and Path(text).is_file()):
        return text
    raise argparse.ArgumentTypeError(f"{text!r} is neither a built-in hand ({', '.join(HANDS)}) nor a *.hand.toml file")


def _positive_float(text: str) -> float:
    value = float(text)
    if not math.isfinite(value) or value <= 0:
        raise argparse.ArgumentTypeError(f"must be a positive number, not {text}")
    return value


def _nonneg_float(text: str) -> float:
    value = float(text)
    if not math.isfinite(value) or value < 0:
        raise argparse.ArgumentTypeError(f"must be a number ≥ 0, not {text}")
    return value


def _positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be an integer ≥ 1, not {text}")
    return value


def _nonneg_int(text: str) -> int:
    value = int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be an integer ≥ 0, not {text}")
    return value


def _add_object_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("mesh", type=Path, help="object mesh file (STL, OBJ, PLY, OFF, GLB/GLTF, DAE)")
    p.add_argument("--mass", type=_positive_float, required=True, metavar="KG", help="object mass in kg")
    p.add_argument(
        "--hand", type=_hand_arg, required=True, help=f"robot hand: {', '.join(HANDS)} or a *.hand.toml file"
    )
    p.add_argument("--units", choices=("m", "cm", "mm", "in"), default="m", help="unit of the mesh file (default m)")
    p.add_argument(
        "--mu-hand",
        type=_nonneg_float,
        default=0.5,
        metavar="MU",
        help="hand–object friction (default 0.5: Kim et al. 2013, Table II Pop-Tarts; mug 0.47)",
    )
    p.add_argument(
        "--mu-table",
        type=_nonneg_float,
        default=0.3,
        metavar="MU",
        help="object–table friction (default 0.3: Kim et al. 2013, Table II Pop-Tarts; mug 0.19)",
    )
    p.add_argument(
        "--rest",
        choices=("as-is", "stable"),
        default="as-is",
        help="resting pose: the mesh as given (+Z up) or its most probable stable pose",
    )
    p.add_argument(
        "--allow-multiple-bodies",
        action="store_true",
        help="accept pieces more than 0.5 mm apart as one rigid object (touching or overlapping pieces, "
        "e.g. a convex decomposition, are one body without it)",
    )
    p.add_argument(
        "--cache-dir",
        type=Path,
        help="where convex decompositions are cached (default: the workers' cache, GRASPSET_CACHE_DIR or "
        "~/.cache/graspset)",
    )
    p.add_argument(
        "--e-p-mm",
        type=_nonneg_float,
        default=defaults.E_P_MM,
        help="expected position error in mm (half-normal, default 5, Kim et al. 2013, III-C)",
    )
    p.add_argument(
        "--e-r-deg",
        type=_nonneg_float,
        default=defaults.E_R_DEG,
        help="expected rotation error in degrees (half-normal, default 5, Kim et al. 2013, III-C)",
    )
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")


PROFILES = ("default", "paper")  # sim.trial_settings.PROFILES (kept here so --help does not import sim)


def _add_trial_arguments(p: argparse.ArgumentParser) -> None:
    """The dynamic-trial options shared by ``trial``, ``score``, ``methods`` and ``analyze``."""
    p.add_argument(
        "--profile",
        choices=PROFILES,
        default="default",
        help="trial settings profile: default (the hand as built: break-away on, close to stall) or "
        'paper (seed Section V-A: break-away off, each grasp\'s "targets" bound the closing)',
    )
    p.add_argument(
        "--approach-mm",
        type=_nonneg_float,
        default=None,
        metavar="MM",
        help="retreat along the hand's -Z the guarded approach starts from (default 50)",
    )


def _trial_settings(args: argparse.Namespace, **changes):
    """The ``TrialSettings`` of the command line: ``--profile`` with ``--approach-mm`` and ``changes`` on top."""
    from sim.trial_settings import TrialSettings

    if getattr(args, "approach_mm", None) is not None:
        changes["approach_distance_m"] = args.approach_mm / 1000.0
    return TrialSettings.profile(getattr(args, "profile", "default"), **changes)


def register(subparsers: argparse._SubParsersAction) -> None:
    trial = subparsers.add_parser(
        "trial",
        help="run one dynamic grasping trial and print its result",
        description="Run one dynamic grasping trial (Kim et al. 2013, Section III-A) of a grasp.",
    )
    _add_object_arguments(trial)
    _add_trial_arguments(trial)
    trial.add_argument(
        "--grasp",
        type=Path,
        required=True,
        metavar="GRASP.json",
        help='one grasp: {"pose": 4×4 hand in the object mesh frame, "joints": {...}}',
    )
    trial.add_argument(
        "--perturb-seed",
        type=_nonneg_int,
        default=None,
        metavar="S",
        help="perturb the relative pose by one random pose error drawn with this seed",
    )
    trial.set_defaults(handler=run_trial_command)

    score = subparsers.add_parser(
        "score",
        help="score every grasp of a file under pose uncertainty",
        description="Score grasps by Monte Carlo dynamic trials with early termination "
        "(Kim et al. 2013, Sections III-C and VI): DbU, DcU and their standard errors.",
    )
    _add_object_arguments(score)
    _add_trial_arguments(score)
    score.add_argument(
        "--grasps", type=Path, required=True, metavar="FILE", help="our JSON grasp file or an ACRONYM-style HDF5 file"
    )
    score.add_argument(
        "--samples",
        type=_nonneg_int,
        default=defaults.N_SAMPLES,
        metavar="N",
        help=f"perturbed trials per grasp (default {defaults.N_SAMPLES})",
    )
    score.add_argument(
        "--prefilter",
        action="store_true",
        help="skip grasps whose kinematic closing does not touch with two opposing fingers (jobs do "
        "this by default; off here so every grasp of the file is scored)",
    )
    score.add_argument("--seed", type=int, default=0, metavar="S", help="seed; grasp i uses default_rng([S, i])")
    score.add_argument("--limit", type=_nonneg_int, default=None, metavar="K", help="score only the first K grasps")
    score.add_argument(
        "--mesh-scale",
        type=_positive_float,
        default=None,
        metavar="FACTOR",
        help="multiply the mesh by this after --units (default: an ACRONYM file's object/scale, else 1)",
    )
    score.add_argument("--no-early-termination", action="store_true", help="always run all N perturbed trials")
    score.add_argument(
        "--stage2-threshold",
        type=float,
        default=0.9,
        help="stop a grasp whose first 10 perturbed trials average B below this (default 0.9)",
    )
    score.add_argument(
        "--stopping",
        choices=defaults.STOPPING_RULES,
        default=defaults.STOPPING,
        help="when a grasp's perturbed trials stop: seed (--stage2-threshold), sprt (Wald's sequential test of "
        f"p >= 0.9 at 5 %% error rates) or beta (Beta posterior) (default {defaults.STOPPING})",
    )
    score.add_argument(
        "--infeasible-as-failure",
        action="store_true",
        help="count perturbed trials whose retreat pose collides as failures, B = C = 0 (default: "
        "leave them out of the means and report their count and share)",
    )
    score.add_argument(
        "--workers",
        type=_positive_int,
        default=None,
        metavar="N",
        help="score on N local worker processes as a refinement job (stored in --db like `graspset generate`; "
        "the same numbers); default: in this process",
    )
    score.add_argument(
        "--db",
        metavar="URL",
        help="with --workers: the database the job is stored in (default: GRASPSET_DATABASE_URL or "
        "sqlite:///<GRASPSET_DATA_DIR>/graspset.db)",
    )
    score.set_defaults(handler=run_score_command)


# ----------------------------------------------------------------------------------------------------------- shared
def _fail(command: str, exc: Exception) -> int:
    from sim.errors import InvalidMesh

    if isinstance(exc, InvalidMesh):
        text = f"invalid mesh ({exc.defect}): {exc.message}"
    else:
        kind = {"InvalidGrasp": "invalid grasp", "InvalidSettings": "invalid settings", "InvalidHand": "invalid hand"}
        text = f"{kind.get(type(exc).__name__, type(exc).__name__)}: {exc}"
    print(f"graspset {command}: error: {text}", file=sys.stderr)
    return EXIT_INVALID_INPUT


def _cache_dir(args: argparse.Namespace) -> Path:
    """``--cache-dir``, else the process settings' (the same cache the workers use)."""
    if args.cache_dir is not None:
        return args.cache_dir.expanduser()
    from worker.settings import get_settings

    return get_settings().cache_dir


def _load_object(args: argparse.Namespace, scale: float = 1.0):
    from sim.objects import load_mesh, prepare_object

    mesh = load_mesh(args.mesh, units=args.units, scale=scale, allow_multiple_bodies=args.allow_multiple_bodies)
    return prepare_object(
        mesh,
        mass_kg=args.mass,
        mu_hand=args.mu_hand,
        mu_table=args.mu_table,
        rest=args.rest,
        cache_dir=_cache_dir(args),
        name=args.mesh.stem,
    )


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, (np.floating, float)):
        v = float(value)
        return v if math.isfinite(v) else None
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    if hasattr(value, "to_json"):
        return _jsonable(value.to_json())
    return value


def _print_json(data: Any) -> None:
    sys.stdout.write(json.dumps(_jsonable(data), allow_nan=False) + "\n")


def _fmt_p(p: float | None, ci: Any) -> str:
    """Success probability with its 95 % interval, e.g. ``1.00 [0.72, 1.00]`` (``—`` when there is none)."""
    if p is None or ci is None:
        return "—"
    lo, hi = ci
    return f"{p:.2f} [{lo:.2f}, {hi:.2f}]"


def _fmt(value: Any, digits: int = 3) -> str:
    if value is None:
        return "—"
    if isinstance(value, float):
        return f"{value:.{digits}f}"
    return str(value)


# ------------------------------------------------------------------------------------------------------------ trial
def run_trial_command(args: argparse.Namespace) -> int:
    from sim.errors import SimError
    from sim.grasp_io import read_json_grasps

    try:
        settings = _trial_settings(args)
        grasps = read_json_grasps(args.grasp)
        if len(grasps) != 1:
            from sim.errors import InvalidGrasp

            raise InvalidGrasp(f"{args.grasp}: expected exactly one grasp, found {len(grasps)}")
        from .hands import resolve_hand

        hand = resolve_hand(args.hand)
        hand.resolve_joints(grasps[0].joints)
        obj = _load_object(args)
    except (SimError, ValueError) as exc:
        return _fail("trial", exc)

    from sim.trial import run_trial
    from sim.uncertainty import perturbation_matrix, sample_error

    perturbation, error = None, None
    if args.perturb_seed is not None:
        dp, dr = sample_error(
            np.random.default_rng(args.perturb_seed), args.e_p_mm / 1000.0, math.radians(args.e_r_deg)
        )
        perturbation = perturbation_matrix(dp, dr, obj.com)
        error = {"seed": args.perturb_seed, "translation_m": dp.tolist(), "rotvec_rad": dr.tolist()}
    result = run_trial(obj, hand, grasps[0], settings, perturbation=perturbation)
    out = dict(result.to_json())
    out["perturbation"] = error
    out["object"] = {
        "name": obj.name,
        "sha256": obj.sha256,
        "mass_kg": obj.mass_kg,
        "is_convex": obj.is_convex,
        "collision_pieces": len(obj.collision_pieces),
    }
    if args.json:
        _print_json(out)
    else:
        _print_trial_table(out)
    return 0


def _print_trial_table(out: dict) -> None:
    from rich.console import Console
    from rich.table import Table

    table = Table(title="graspset trial", show_header=False)
    table.add_column("field", style="bold")
    table.add_column("value")
    for key in (
        "measure_b",
        "measure_c",
        "measure_c_max",
        "lifted",
        "infeasible",
        "infeasible_reason",
        "diverged",
        "approach_start_m",
        "approach_shortfall_m",
        "approach_stop",
        "sim_time_s",
        "wall_time_s",
    ):
        if key in out:
            table.add_row(key, _fmt(_jsonable(out[key])))
    table.add_row("contact_links", ", ".join(out.get("contact_links") or []) or "—")
    if out.get("perturbation"):
        p = out["perturbation"]
        table.add_row(
            "perturbation",
            f"seed {p['seed']}: |Δp| = {np.linalg.norm(p['translation_m']) * 1e3:.2f} mm, "
            f"|ΔR| = {math.degrees(np.linalg.norm(p['rotvec_rad'])):.2f}°",
        )
    Console().print(table)


# ------------------------------------------------------------------------------------------------------------ score
SCORE_KEYS = (
    "dbu",
    "dcu",
    "dbu_se",
    "dcu_se",
    "trials_run",
    "stopped_early",
    "db",
    "dc",
    "dcu_max",
    "n_infeasible",
    "infeasible_share",
    "n_diverged",
    "p_success",
    "p_success_ci95",
)


def _read_grasp_file(args: argparse.Namespace, *, acronym_hand: str | None = None):
    """``(grasps, mesh scale, hand)`` from ``args.grasps`` (our JSON or ACRONYM HDF5), limited to ``args.limit`` and
    checked against the hand's preshape DOFs. ``acronym_hand``: the only hand an ACRONYM file may be used with
    (its poses are Franka gripper base frames). ``args.mesh_scale``, when given, overrides the file's object scale.
    """
    from sim.errors import InvalidGrasp, SimError
    from sim.grasp_io import is_hdf5, read_acronym, read_json_grasps

    from .hands import resolve_hand

    if not args.grasps.exists():
        raise InvalidGrasp(f"grasp file {args.grasps} does not exist")
    scale = 1.0
    if is_hdf5(args.grasps):
        if acronym_hand is not None and args.hand != acronym_hand:
            raise InvalidGrasp(
                f"{args.grasps} is an ACRONYM file: its poses are Franka gripper base frames, use --hand {acronym_hand}"
            )
        data = read_acronym(args.grasps)
        grasps, scale = data.grasps, data.object_scale
    else:
        grasps = read_json_grasps(args.grasps)
    if getattr(args, "mesh_scale", None) is not None:
        scale = args.mesh_scale
    if args.limit is not None:
        grasps = grasps[: args.limit]
    hand = resolve_hand(args.hand)
    for i, g in enumerate(grasps):
        try:
            hand.resolve_joints(g.joints)
        except SimError as exc:
            raise InvalidGrasp(f"grasp {i}: {exc}") from exc
    return grasps, scale, hand


def run_score_command(args: argparse.Namespace) -> int:
    from sim.errors import SimError
    from sim.evaluation import EvaluationPolicy

    try:
        grasps, scale, hand = _read_grasp_file(args, acronym_hand="parallel_jaw")
        if args.workers is not None:
            return _score_on_workers(args, len(grasps), scale)
        policy = EvaluationPolicy(
            n_samples=args.samples,
            e_p_m=args.e_p_mm / 1000.0,
            e_r_rad=math.radians(args.e_r_deg),
            early_termination=not args.no_early_termination,
            stage2_threshold=args.stage2_threshold,
            stopping=args.stopping,
            keep_trials=False,
            infeasible_as_failure=args.infeasible_as_failure,
            prefilter=args.prefilter,
        )
        settings = _trial_settings(args)
        obj = _load_object(args, scale=scale)
    except (SimError, ValueError) as exc:
        return _fail("score", exc)

    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from sim.evaluation import candidate_rng, evaluate_grasp

    console = Console(stderr=True)
    progress = Progress(
        TextColumn("[bold]score[/]"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("grasps · {task.fields[trials]} trials"),
        TimeElapsedColumn(),
        console=console,
        disable=args.json or not console.is_terminal,
    )
    rows = []
    with progress:
        task = progress.add_task("score", total=len(grasps), trials=0)
        for i, grasp in enumerate(grasps):
            score = evaluate_grasp(obj, hand, grasp, settings=settings, policy=policy, rng=candidate_rng(args.seed, i))
            row: dict[str, Any] = {"index": i}
            row.update({k: getattr(score, k) for k in SCORE_KEYS})
            if row["p_success_ci95"] is not None:
                row["p_success_ci95"] = list(row["p_success_ci95"])
            rows.append(row)
            progress.update(task, advance=1, trials=sum(r["trials_run"] for r in rows))
            if not args.json and not console.is_terminal:
                print(
                    f"grasp {i + 1}/{len(grasps)}: DbU {_fmt(row['dbu'])} DcU {_fmt(row['dcu'])} "
                    f"p {_fmt_p(row['p_success'], row['p_success_ci95'])} "
                    f"({row['trials_run']} trials)",
                    file=sys.stderr,
                )
    _print_score_rows(args, rows)
    return 0


def _print_score_rows(args: argparse.Namespace, rows: list[dict]) -> None:
    if args.json:
        _print_json(rows)
    else:
        _print_score_table(rows)


def _score_on_workers(args: argparse.Namespace, n_grasps: int, scale: float) -> int:
    """``score --workers N``: the grasp file as a refinement job on N local worker processes (RQ when a Redis URL
    is configured), with ``generate``'s progress bar; prints the same rows as the in-process path (candidate i =
    grasp i, evaluated with ``default_rng([seed, i])``)."""
    from service.cli.jobs import _safe_url, _settings, _wait_with_progress
    from service.grasp_files import ingest_grasp_file
    from service.grasp_parse import InvalidGraspFile
    from service.ingest import file_type_from_name, ingest_object
    from sim.errors import InvalidGrasp
    from worker import commands
    from worker.errors import AppError
    from worker.runtime import get_database
    from worker.spec import JobSpec

    if args.rest != "as-is":
        raise ValueError("--rest stable is not available with --workers (jobs use the mesh as uploaded, +Z up)")
    settings = _settings(args, local_workers=args.workers)
    db = get_database(settings.database_url, migrate=settings.auto_migrate)
    if scale != 1.0:  # store the scaled mesh (an ACRONYM file's object/scale, or --mesh-scale)
        import io

        from sim.objects import load_mesh

        buf = io.BytesIO()
        load_mesh(args.mesh, units=args.units, scale=scale, allow_multiple_bodies=args.allow_multiple_bodies).export(
            buf, file_type="ply"
        )
        data, file_type, units = buf.getvalue(), "ply", "m"
    else:
        data, file_type, units = args.mesh.read_bytes(), file_type_from_name(args.mesh.name), args.units
    obj = ingest_object(
        db,
        data,
        file_type=file_type,
        units=units,
        mass_kg=args.mass,
        mu_hand=args.mu_hand,
        mu_table=args.mu_table,
        name=args.mesh.stem,
        allow_multiple_bodies=args.allow_multiple_bodies,
    ).object
    try:
        grasp_file, _ = ingest_grasp_file(db, args.grasps.read_bytes(), name=args.grasps.name)
    except InvalidGraspFile as exc:
        raise InvalidGrasp(str(exc)) from exc
    body: dict[str, Any] = {
        "object_id": obj.id,
        "hand": args.hand,
        "profile": args.profile,
        "grasp_file": {"id": grasp_file.id, "limit": args.limit or None},
        "sampling": {"seed": args.seed},
        "uncertainty": {
            "e_p_mm": args.e_p_mm,
            "e_r_deg": args.e_r_deg,
            "n_samples": args.samples,
            "infeasible_as_failure": args.infeasible_as_failure,
        },
        "early_termination": {
            "enabled": not args.no_early_termination,
            "stage2_threshold": args.stage2_threshold,
            "stopping": args.stopping,
            "prefilter": args.prefilter,
        },
        "selection": {"rule": "DbU", "top_n": max(1, n_grasps)},
        "chunk_size": max(1, min(settings.chunk_size, math.ceil(n_grasps / args.workers))),
    }
    if getattr(args, "approach_mm", None) is not None:
        body["trial"] = {"approach_distance_m": args.approach_mm / 1000.0}
    spec = JobSpec.model_validate(body)
    executor = commands.make_executor(settings, database_url=settings.database_url, n_workers=args.workers)
    try:
        try:
            job, _ = commands.submit(db, executor, spec, settings=settings)
        except AppError as exc:
            raise InvalidGrasp(str(exc)) from exc
        job = _wait_with_progress(db, executor, job.id, quiet=args.json, timeout_s=None)
    finally:
        executor.close()
    rows = _job_score_rows(db, job.id)
    _print_score_rows(args, rows)
    status = getattr(job.status, "value", job.status)
    print(f"graspset score: job {job.id} {status}, stored in {_safe_url(settings.database_url)}", file=sys.stderr)
    return 0 if status == "succeeded" else 1


def _job_score_rows(db, job_id: str) -> list[dict]:
    """``score --json`` rows (SCORE_KEYS) of a refinement job's candidates, in file order."""
    from db import queries

    with db.session() as s:
        cands = queries.list_candidates(s, job_id)
    rows = []
    for c in cands:
        extra = c.result or {}
        ci = None if c.p_success_lo is None else [c.p_success_lo, c.p_success_hi]
        row: dict[str, Any] = {"index": c.index, "dbu": c.dbu, "dcu": c.dcu, "dbu_se": c.dbu_se, "dcu_se": c.dcu_se}
        row |= {"trials_run": c.trials_run, "stopped_early": c.stopped_early, "db": c.db, "dc": c.dc}
        row |= {"dcu_max": extra.get("dcu_max"), "n_infeasible": c.n_infeasible}
        row |= {"infeasible_share": extra.get("infeasible_share"), "n_diverged": c.n_diverged}
        row |= {"p_success": c.p_success, "p_success_ci95": ci}
        rows.append(row)
    return rows


def _print_score_table(rows: list[dict]) -> None:
    from rich import box
    from rich.console import Console
    from rich.table import Table

    table = Table(title="graspset score", box=box.SIMPLE_HEAD, pad_edge=False)
    for col in ("#", "Db", "Dc", "DbU", "±SE", "DcU", "±SE", "p held [95% CI]", "trials", "infeas", "stopped"):
        table.add_column(
            col, justify="right" if col != "stopped" else "left", min_width=10 if col == "stopped" else None
        )
    for r in rows:
        table.add_row(
            str(r["index"]),
            _fmt(r["db"], 2),
            _fmt(r["dc"], 3),
            _fmt(r["dbu"]),
            _fmt(r["dbu_se"]),
            _fmt(r["dcu"]),
            _fmt(r["dcu_se"]),
            _fmt_p(r.get("p_success"), r.get("p_success_ci95")),
            str(r["trials_run"]),
            str(r.get("n_infeasible", "")),
            r["stopped_early"] or "",
        )
    Console(width=None if sys.stdout.isatty() else 140).print(table)  # no truncation in pipes and logs

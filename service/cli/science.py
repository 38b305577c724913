"""``graspset candidates`` (sample pre-grasps), ``graspset methods`` (all eight methods per grasp) and
``graspset analyze convergence|sensitivity|correlate|scatter`` (the analyses of Kim et al. 2013, Sections V–VI).

``sim`` is imported inside the handlers. Object loading, the shared object options and error reporting are those of
``graspset trial``/``score`` (:mod:`service.cli.physics`), so the same mesh flags mean the same thing everywhere.
Invalid input prints one line naming the defect and exits with status 2.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from worker import defaults

from .physics import (
    _add_object_arguments,
    _add_trial_arguments,
    _fail,
    _fmt,
    _fmt_p,
    _jsonable,
    _load_object,
    _nonneg_int,
    _positive_float,
    _print_json,
    _read_grasp_file,
    _trial_settings,
)


def _floats(text: str) -> tuple[float, ...]:
    try:
        values = tuple(float(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, not {text!r}") from None
    if not values or not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(f"expected comma-separated finite numbers, not {text!r}")
    return values


def _ints(text: str) -> tuple[int, ...]:
    try:
        return tuple(int(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, not {text!r}") from None


def _add_evaluation_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--grasps", type=Path, required=True, metavar="FILE", help="our JSON grasp file or ACRONYM HDF5")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="seed; grasp i uses default_rng([S, i])")
    p.add_argument("--limit", type=_nonneg_int, default=None, metavar="K", help="use only the first K grasps")
    _add_trial_arguments(p)
    p.add_argument(
        "--breakaway",
        choices=("on", "off"),
        default=None,
        help="dynamic trials: Barrett break-away (default: the profile's)",
    )
    p.add_argument(
        "--matrix-free",
        action="store_true",
        help="dynamic trials: DART's matrix-free contact solver (~10x faster on meshes, slight creep)",
    )


def register(subparsers: argparse._SubParsersAction) -> None:
    cand = subparsers.add_parser(
        "candidates",
        help="sample grasp candidates (OpenRAVE box-ray sampler) into a grasp file",
        description="Sample collision-free pre-grasps (Kim et al. 2013, Section VI; Berenson et al. 2007): "
        "rays on a grid over the padded bounding box, approach along the inward normal, positive standoffs × rolls × "
        "preshapes.",
    )
    _add_object_arguments(cand)
    cand.add_argument(
        "--n",
        type=_nonneg_int,
        default=defaults.N_CANDIDATES,
        help=f"number of candidates (default {defaults.N_CANDIDATES})",
    )
    cand.add_argument("--seed", type=int, default=0, metavar="S", help="seed of the random subset (default 0)")
    cand.add_argument(
        "--out", type=Path, required=True, metavar="FILE", help="grasp file to write (.json, or .h5 for ACRONYM)"
    )
    cand.add_argument("--grid-mm", type=_positive_float, default=20.0, help="ray grid spacing in mm (OpenRAVE 20)")
    cand.add_argument("--padding-mm", type=float, default=10.0, help="bounding-box padding in mm (OpenRAVE 10)")
    cand.add_argument("--standoffs-mm", type=_floats, default=(10.0, 25.0), help="comma-separated, > 0 (default 10,25)")
    cand.add_argument("--rolls-deg", type=_floats, default=(0.0, 90.0, 180.0, 270.0), help="default 0,90,180,270")
    cand.add_argument(
        "--standoff-mode",
        choices=("mixed", "palm", "first-contact"),
        default="mixed",
        help="palm: standoff from the palm surface to the ray hit (Kim et al. 2013, VI); first-contact: back-off "
        "after the open hand first touches (OpenRAVE grasper); mixed (default): palm ones first, "
        "topped up with first-contact ones when the palm pool is short",
    )
    cand.add_argument(
        "--preshapes",
        type=str,
        default=None,
        metavar="JSON",
        help='list of preshape dicts, e.g. \'[{"spread": 0}, {"spread": 1.047}]\' (default per hand)',
    )
    cand.set_defaults(handler=run_candidates_command)

    meth = subparsers.add_parser(
        "methods",
        help="compute Sa, SaU, Da, DaU, Db, DbU, Dc, DcU for every grasp of a file",
        description="All eight methods of Kim et al. 2013, Section V-A per grasp (static + Ferrari–Canny, "
        "dynamic trials, with and without pose uncertainty).",
    )
    _add_object_arguments(meth)
    _add_evaluation_arguments(meth)
    meth.add_argument(
        "--samples",
        type=_nonneg_int,
        default=defaults.N_SAMPLES,
        metavar="N",
        help=f"perturbed trials (default {defaults.N_SAMPLES})",
    )
    meth.add_argument(
        "--prefilter",
        action="store_true",
        help="skip candidates whose kinematic closing does not touch with two opposing fingers (jobs "
        "do this by default; off here so every method scores every grasp)",
    )
    meth.add_argument("--methods", default="all", help="'all' (default), 'default' (all but SaU) or e.g. 'sa,dbu'")
    meth.add_argument("--no-early-termination", action="store_true", help="always run all N perturbed trials")
    meth.add_argument("--trials", action="store_true", help="include the per-trial records in the JSON")
    meth.add_argument("--out", type=Path, default=None, metavar="FILE", help="also write the JSON rows to FILE")
    meth.set_defaults(handler=run_methods_command)

    an = subparsers.add_parser(
        "analyze",
        help="convergence, sensitivity, correlation and scatter/funnel analyses",
        description="The analyses of Kim et al. 2013, Sections V–VI, writing JSON and PNG to --out DIR.",
    )
    sub = an.add_subparsers(dest="analysis", metavar="ANALYSIS")
    sub.required = True

    conv = sub.add_parser("convergence", help="running score vs iterations over K processes (Fig. 2)")
    _add_object_arguments(conv)
    _add_evaluation_arguments(conv)
    conv.add_argument("--indices", type=_ints, default=None, help="which grasps of the file (default all)")
    conv.add_argument(
        "--processes", type=_nonneg_int, default=20, metavar="K", help="independent processes (default 20)"
    )
    conv.add_argument(
        "--iterations", type=_nonneg_int, default=1000, metavar="N", help="trials per process (default 1000)"
    )
    conv.add_argument(
        "--every", type=_nonneg_int, default=10, metavar="M", help="report every M iterations (default 10)"
    )
    conv.add_argument("--out", type=Path, required=True, metavar="DIR")
    conv.set_defaults(handler=run_analyze_command)

    sens = sub.add_parser("sensitivity", help="nine uncertainty settings × closing variants (Figs. 8, 9)")
    _add_object_arguments(sens)
    _add_evaluation_arguments(sens)
    sens.add_argument("--samples", type=_nonneg_int, default=100, metavar="N", help="perturbed trials per cell")
    sens.add_argument("--measured", type=Path, default=None, metavar="CSV", help="grasp_index,success_rate")
    sens.add_argument(
        "--target-joints",
        type=str,
        default=None,
        metavar="JSON",
        help="closing targets for the base variant, e.g. '{\"f1_proximal_joint\": 1.2}'",
    )
    sens.add_argument("--out", type=Path, required=True, metavar="DIR")
    sens.set_defaults(handler=run_analyze_command)

    corr = sub.add_parser(
        "correlate", help="Pearson r of each method vs measured success; ROC AUC and Brier of DbU (Fig. 6)"
    )
    corr.add_argument(
        "--scores", type=Path, required=True, metavar="FILE", help="JSON rows from `graspset methods --json`"
    )
    corr.add_argument("--measured", type=Path, required=True, metavar="CSV", help="grasp_index,success_rate")
    corr.add_argument("--success-threshold", type=float, default=0.5, help="measured rate counted as a success (0.5)")
    corr.add_argument("--out", type=Path, required=True, metavar="DIR")
    corr.set_defaults(handler=run_analyze_command)

    sc = sub.add_parser(
        "scatter", help="DbU–DcU scatter with selected sets (Fig. 13) and the early-termination funnel (Fig. 15)"
    )
    sc.add_argument(
        "--scores", type=Path, required=True, metavar="FILE", help="JSON rows from `graspset methods --json`"
    )
    sc.add_argument("--top-n", type=_nonneg_int, default=30, help="size of each selected set (default 30)")
    sc.add_argument(
        "--select",
        action="append",
        default=None,
        metavar="NAME=RULE",
        help="a selection to mark, e.g. 'DcU+DbU=DcU|DbU>=0.9' (repeatable; default Sa, SaU, DcU+DbU)",
    )
    sc.add_argument("--out", type=Path, required=True, metavar="DIR")
    sc.set_defaults(handler=run_analyze_command)


# ------------------------------------------------------------------------------------------------------- candidates
def run_candidates_command(args: argparse.Namespace) -> int:
    from sim.errors import InvalidSettings, SimError

    try:
        from sim.sampler import SamplerSettings

        from .hands import resolve_hand

        hand = resolve_hand(args.hand)
        preshapes = None
        if args.preshapes is not None:
            try:
                preshapes = tuple(json.loads(args.preshapes))
            except json.JSONDecodeError as exc:
                raise InvalidSettings(f"--preshapes is not JSON: {exc}") from None
            for p in preshapes:
                hand.resolve_joints(p)
        settings = SamplerSettings(
            grid_spacing_m=args.grid_mm / 1000.0,
            box_padding_m=args.padding_mm / 1000.0,
            standoffs_m=tuple(s / 1000.0 for s in args.standoffs_mm),
            rolls_rad=tuple(math.radians(r) for r in args.rolls_deg),
            preshapes=preshapes,
            standoff_mode=args.standoff_mode,
        )
        obj = _load_object(args)
    except (SimError, ValueError) as exc:
        return _fail("candidates", exc)

    import numpy as np

    from sim.grasp_io import write_grasps
    from sim.sampler import sample_candidate_pool

    pool = sample_candidate_pool(obj, hand, args.n, np.random.default_rng(args.seed), settings)
    write_grasps(args.out, [c.grasp for c in pool])
    faces: dict[str, int] = {}
    for c in pool:
        faces[c.face] = faces.get(c.face, 0) + 1
    summary = {"out": str(args.out), "requested": args.n, "written": len(pool), "seed": args.seed, "faces": faces}
    if args.json:
        _print_json(summary)
    else:
        short = "" if len(pool) >= args.n else f" (the pool had only {len(pool)} valid candidates)"
        print(
            f"wrote {len(pool)} candidates to {args.out}{short}; per box face: "
            + ", ".join(f"{k} {v}" for k, v in sorted(faces.items()))
        )
    return 0


# ---------------------------------------------------------------------------------------------------------- methods
def _load_grasps_for(args: argparse.Namespace):
    """(obj, hand, grasps, trial settings) for the evaluation commands, or an exit status."""
    grasps, scale, hand = _read_grasp_file(args)
    changes: dict = {"matrix_free": bool(args.matrix_free)}
    if args.breakaway is not None:
        changes["breakaway"] = args.breakaway == "on"
    settings = _trial_settings(args, **changes)
    return _load_object(args, scale=scale), hand, grasps, settings


def run_methods_command(args: argparse.Namespace) -> int:
    from sim.errors import SimError
    from sim.evaluation import EvaluationPolicy

    try:
        from sim.methods import parse_methods

        methods = parse_methods(args.methods)
        policy = EvaluationPolicy(
            n_samples=args.samples,
            e_p_m=args.e_p_mm / 1000.0,
            e_r_rad=math.radians(args.e_r_deg),
            early_termination=not args.no_early_termination,
            prefilter=args.prefilter,
        )
        obj, hand, grasps, settings = _load_grasps_for(args)
    except (SimError, ValueError) as exc:
        return _fail("methods", exc)

    from sim.engine import KinematicScene
    from sim.evaluation import candidate_rng
    from sim.methods import evaluate_candidate

    scene = KinematicScene(obj, hand) if {"sa", "sau"} & methods else None
    rows = []
    for i, grasp in enumerate(grasps):
        s = evaluate_candidate(
            obj,
            hand,
            grasp,
            settings=settings,
            policy=policy,
            rng=candidate_rng(args.seed, i),
            methods=methods,
            scene=scene,
        )
        row = {"grasp_index": i, **s.to_json()}
        if not args.trials:
            row.pop("trials")
        rows.append(row)
        if args.out is not None:  # rewritten after every grasp so a long run leaves its partial results
            _write_rows(args.out, rows)
        print(
            f"grasp {i + 1}/{len(grasps)}: Sa {_fmt(row['sa'])} DbU {_fmt(row['dbu'])} DcU {_fmt(row['dcu'])} "
            f"p {_fmt_p(row.get('p_success'), row.get('p_success_ci95'))} "
            f"({row['trials_run']} dynamic, {row['static_trials']} static, {row['wall_time_s']:.1f} s)",
            file=sys.stderr,
        )
    if args.out is not None:
        _write_rows(args.out, rows)
    if args.json:
        _print_json(rows)
    else:
        _print_methods_table(rows)
    return 0


def _write_rows(path: Path, rows: list[dict]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(_jsonable(rows), allow_nan=False) + "\n")
    tmp.replace(path)


def _print_methods_table(rows: list[dict]) -> None:
    from rich.console import Console
    from rich.table import Table

    table = Table(title="graspset methods")
    for col in ("#", "Sa", "SaU", "Da", "DaU", "Db", "DbU", "Dc", "DcU", "p held [95% CI]", "trials", "stopped"):
        table.add_column(col, justify="left" if col == "stopped" else "right")
    for r in rows:
        table.add_row(
            str(r["grasp_index"]),
            *(_fmt(r[k]) for k in ("sa", "sau", "da", "dau", "db", "dbu", "dc", "dcu")),
            _fmt_p(r.get("p_success"), r.get("p_success_ci95")),
            str(r["trials_run"]),
            r["stopped_early"] or "",
        )
    Console(width=None if sys.stdout.isatty() else 160).print(table)  # no truncation in pipes and logs


# ---------------------------------------------------------------------------------------------------------- analyze
def _read_rows(path: Path) -> list[dict]:
    from sim.errors import InvalidSettings

    try:
        rows = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise InvalidSettings(f"cannot read scores from {path}: {exc}") from None
    if not isinstance(rows, list) or not all(isinstance(r, dict) for r in rows):
        raise InvalidSettings(f"{path}: expected a JSON list of score rows (graspset methods --json)")
    return rows


def run_analyze_command(args: argparse.Namespace) -> int:
    from sim.errors import InvalidSettings, SimError

    kind = args.analysis
    try:
        if kind == "correlate":
            from sim.analysis.correlation import read_success_csv, run_correlate

            summary = run_correlate(
                _read_rows(args.scores),
                read_success_csv(args.measured),
                args.out,
                success_threshold=args.success_threshold,
            )
        elif kind == "scatter":
            from sim.analysis.scatter import DEFAULT_SELECTIONS, run_scatter

            if args.select:
                selections = {}
                for item in args.select:
                    name, sep, rule = item.partition("=")
                    if not sep or not name.strip():
                        raise InvalidSettings(f"--select wants NAME=RULE, not {item!r}")
                    selections[name.strip()] = {"rule": rule, "top_n": args.top_n}
            else:
                selections = {k: {**v, "top_n": args.top_n} for k, v in DEFAULT_SELECTIONS.items()}
            summary = run_scatter(_read_rows(args.scores), args.out, selections)
        else:
            obj, hand, grasps, settings = _load_grasps_for(args)
            e_p_m, e_r_rad = args.e_p_mm / 1000.0, math.radians(args.e_r_deg)
            if kind == "convergence":
                from sim.analysis.convergence import run_convergence

                indices = list(args.indices) if args.indices else list(range(len(grasps)))
                if any(i < 0 or i >= len(grasps) for i in indices):
                    raise InvalidSettings(f"--indices must be within 0..{len(grasps) - 1}")
                summary = run_convergence(
                    obj,
                    hand,
                    [grasps[i] for i in indices],
                    args.out,
                    settings=settings,
                    processes=args.processes,
                    iterations=args.iterations,
                    every=max(1, args.every),
                    e_p_m=e_p_m,
                    e_r_rad=e_r_rad,
                    seed=args.seed,
                    grasp_indices=indices,
                )
            else:
                import dataclasses

                from sim.analysis.correlation import read_success_csv
                from sim.analysis.sensitivity import run_sensitivity

                if args.target_joints:
                    try:
                        targets = json.loads(args.target_joints)
                    except json.JSONDecodeError as exc:
                        raise InvalidSettings(f"--target-joints is not JSON: {exc}") from None
                    settings = dataclasses.replace(
                        settings, target_joints=tuple((str(k), float(v)) for k, v in targets.items())
                    )
                measured = read_success_csv(args.measured) if args.measured else None
                summary = run_sensitivity(
                    obj,
                    hand,
                    grasps,
                    args.out,
                    settings=settings,
                    samples=args.samples,
                    seed=args.seed,
                    measured=measured,
                )
    except (SimError, ValueError) as exc:
        return _fail(f"analyze {kind}", exc)
    files = sorted(p.name for p in Path(args.out).iterdir() if p.suffix in (".json", ".png"))
    if getattr(args, "json", False):
        _print_json(summary)
    else:
        print(f"graspset analyze {kind}: wrote {', '.join(files)} to {args.out}")
    return 0

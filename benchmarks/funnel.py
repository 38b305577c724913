"""The candidate funnel of a default mug job, per hand: what the sampler gives, what the pre-filter drops, what early
termination stops, and how good the selected set is.

    .venv/bin/python benchmarks/funnel.py --json                         # 200 candidates per hand, N = 20
    .venv/bin/python benchmarks/funnel.py --json --samples 100           # the job default N (slow)
    .venv/bin/python benchmarks/funnel.py --json --no-prefilter          # the same candidates without the pre-filter

It runs the job's own steps in this process and a pool of worker processes (no queue, no database): candidates by the
job's sampler (``sim.sampler.sample_candidate_pool`` with the job's seed, default settings), each evaluated with
``candidate_rng(seed, i)`` under the job's evaluation policy (``worker.sim_inputs.evaluation_policy`` of a default body
with the given N), then the default selection rule ``DcU|DbU>=0.9`` top 30. Reported per hand: sampler summary (method,
merged near-duplicates, distinct approach directions), pre-filter rejects, nominal failures, stage-2 drops, full runs,
trials run, the share of pre-filter passers whose nominal trial held the object (B > 0; the issue's ≥ 60 % target), the
selected set's size and mean DbU / p_success, and wall time."""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

_STATE: dict = {}


def _mug():
    import tempfile

    from sim.objects import prepare_object
    from tests.conftest import make_mug

    # seed Table I: plastic mug 80 g; Table II: fingertip–mug 0.47, mug–table 0.19 (static). The convex
    # decomposition is cached on disk, as the workers' is, so the pool's processes do not each recompute it.
    cache = Path(tempfile.gettempdir()) / "graspset-benchmark-cache"
    return prepare_object(make_mug(), mass_kg=0.08, mu_hand=0.47, mu_table=0.19, name="mug", cache_dir=cache)


def _init(hand_name: str, body: dict) -> None:
    from sim.hands import get_hand
    from worker.sim_inputs import evaluation_policy as _policy
    from worker.sim_inputs import trial_settings as _trial_settings

    _STATE.update(
        obj=_mug(),
        hand=get_hand(hand_name),
        policy=_policy(body, keep_trials=False),
        settings=_trial_settings(body),
        seed=int(body["sampling"]["seed"]),
    )


def _evaluate(job: tuple[int, dict]) -> dict:
    import numpy as np

    from sim.evaluation import candidate_rng
    from sim.grasp import Grasp
    from sim.methods import evaluate_candidate

    i, g = job
    grasp = Grasp(np.asarray(g["pose"], float), g["joints"])
    s = evaluate_candidate(
        _STATE["obj"],
        _STATE["hand"],
        grasp,
        settings=_STATE["settings"],
        policy=_STATE["policy"],
        rng=candidate_rng(_STATE["seed"], i),
    )
    out = s.to_json()
    out.pop("trials", None)
    return out


def funnel_counts(stopped: list[str | None]) -> dict[str, int]:
    """The funnel of a job from its candidates' ``stopped_early`` values (None = ran all N perturbed trials), grouped
    as the job's own counters are (``db.queries``): a sequential reject is a stage-2 drop, an early accept a full
    run."""
    from db.queries import ACCEPTED_EARLY, DROPPED_AFTER_PERTURBED_TRIALS

    return {
        "candidates": len(stopped),
        "prefilter_rejects": stopped.count("prefilter"),
        "nominal_infeasible": stopped.count("infeasible"),
        "nominal_failures": stopped.count("nominal"),
        "stage2_drops": sum(s in DROPPED_AFTER_PERTURBED_TRIALS for s in stopped),
        "full_runs": sum(s is None or s in ACCEPTED_EARLY for s in stopped),
    }


def run_hand(hand_name: str, n: int, samples: int, workers: int, prefilter: bool, seed: int) -> dict:
    import numpy as np

    from sim.hands import get_hand
    from sim.sampler import SamplerSettings, sample_candidate_pool
    from sim.selection import SelectionRule

    body = {
        "sampling": {"n_candidates": n, "seed": seed},
        "uncertainty": {"n_samples": samples},
        "early_termination": {"enabled": True, "prefilter": prefilter},
    }
    t0 = time.perf_counter()
    summary: dict = {}
    pool = sample_candidate_pool(
        _mug(), get_hand(hand_name), n, np.random.default_rng(seed), SamplerSettings(), summary=summary
    )
    t_sample = time.perf_counter() - t0
    jobs = [(i, {"pose": c.grasp.pose.tolist(), "joints": dict(c.grasp.joints)}) for i, c in enumerate(pool)]
    with ProcessPoolExecutor(max_workers=workers, initializer=_init, initargs=(hand_name, body)) as ex:
        rows = list(ex.map(_evaluate, jobs, chunksize=4))
    wall = time.perf_counter() - t0
    stopped = [r["stopped_early"] for r in rows]
    passers = [r for r in rows if r["stopped_early"] != "prefilter"]
    nominal_held = [r for r in passers if (r.get("db") or 0.0) > 0.0]
    rule = SelectionRule.parse("DcU|DbU>=0.9", top_n=30)
    scored = [r for r in rows if r.get("dbu") is not None]
    selected = [scored[k] for k in rule.apply(scored)] if scored else []
    return {
        "hand": hand_name,
        "sampler": summary,
        "sample_s": round(t_sample, 2),
        **funnel_counts(stopped),
        "trials_run": int(sum(r["trials_run"] for r in rows)),
        "nominal_held_share_of_passers": (len(nominal_held) / len(passers)) if passers else None,
        "selected": len(selected),
        "selected_mean_dbu": float(np.mean([r["dbu"] for r in selected])) if selected else None,
        "selected_mean_p_success": float(np.mean([r["p_success"] for r in selected])) if selected else None,
        "best_dbu": max((r["dbu"] for r in scored), default=None),
        "wall_s": round(wall, 1),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--json", action="store_true", help="print only the JSON result")
    ap.add_argument("--candidates", type=int, default=200)
    ap.add_argument("--samples", type=int, default=20, help="perturbed trials per candidate (job default: 100)")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--hands", default="barrett,parallel_jaw")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--no-prefilter", action="store_true")
    args = ap.parse_args(argv)
    result = {
        "object": "generated mug, 80 g, mu 0.47 / 0.19",
        "samples": args.samples,
        "seed": args.seed,
        "prefilter": not args.no_prefilter,
        "hands": {},
    }
    for hand in args.hands.split(","):
        result["hands"][hand] = run_hand(
            hand, args.candidates, args.samples, args.workers, not args.no_prefilter, args.seed
        )
        if not args.json:
            print(json.dumps(result["hands"][hand], indent=2), file=sys.stderr)
    result["load_average"] = list(os.getloadavg())
    print(json.dumps(result, indent=None if args.json else 2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

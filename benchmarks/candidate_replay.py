"""Replay chosen candidates of the quick paper job's pool trial by trial: wall and simulated seconds, Measure B,
the phase start times and the fingers whose clutch tripped, per trial.

    .venv/bin/python benchmarks/candidate_replay.py --json --candidates 16,60,94 --samples 10

The pool is the quick job's (:mod:`benchmarks.paper_job`): the generated mug (80 g, μ 0.47 / 0.19), Barrett hand,
:func:`sim.sampler.sample_candidate_pool` of ``--pool`` candidates from ``default_rng(--seed)``; candidate ``i``
draws its perturbations from :func:`sim.evaluation.candidate_rng` (seed, i) as the job's workers do, so its first
``--samples`` perturbed trials are the job's. Each candidate runs its nominal and ``--samples`` perturbed trials
(no early termination) in this process, on the default trial settings. To compare two versions of the model on the
same trials, run a copy of this file placed in the other checkout (a ``git worktree``): it imports ``sim`` from the
checkout it sits in (``model_source`` in the JSON says which).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from typing import Any

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)


def replay(candidates: list[int], samples: int, pool_size: int, seed: int) -> dict:
    """Per-trial rows (candidate, trial index: 0 = nominal) and a summary of the wall seconds."""
    import numpy as np

    from benchmarks.stopping_rules import object_label
    from sim.evaluation import EvaluationPolicy, candidate_rng
    from sim.hands import get_hand
    from sim.methods import evaluate_candidate
    from sim.sampler import SamplerSettings, sample_candidate_pool
    from sim.trial import run_trial
    from sim.trial_settings import TrialSettings
    from tests.physics.known_grasps import physics_object

    obj, hand = physics_object("mug"), get_hand("barrett")
    pool = sample_candidate_pool(obj, hand, pool_size, np.random.default_rng(seed), SamplerSettings())
    rows: list[dict[str, Any]] = []
    current = {"candidate": -1, "trial": 0}

    def timed_trial(*args: Any, **kwargs: Any) -> Any:
        t0 = time.perf_counter()
        r = run_trial(*args, **kwargs)
        rows.append(
            {
                "candidate": current["candidate"],
                "trial": current["trial"],
                "wall_s": round(time.perf_counter() - t0, 3),
                "sim_s": round(r.sim_time_s, 3),
                "b": r.measure_b,
                "phases_s": {k: round(v, 3) for k, v in r.phase_times_s.items()},
                "breakaway_fingers": r.breakaway_fingers,
            }
        )
        current["trial"] += 1
        return r

    for i in candidates:
        current.update(candidate=i, trial=0)
        evaluate_candidate(
            obj,
            hand,
            pool[i].grasp,
            settings=TrialSettings.profile("default"),
            policy=EvaluationPolicy(n_samples=samples, early_termination=False, keep_trials=True),
            rng=candidate_rng(seed, i),
            methods=frozenset({"DbU", "DcU"}),
            trial_fn=timed_trial,
        )
    walls = [r["wall_s"] for r in rows]
    per_candidate = {
        str(i): {
            "trials": sum(1 for r in rows if r["candidate"] == i),
            "sum_wall_s": round(sum(r["wall_s"] for r in rows if r["candidate"] == i), 2),
            "mean_b": round(statistics.mean(r["b"] for r in rows if r["candidate"] == i), 4),
        }
        for i in candidates
    }
    return {
        "object": object_label("mug"),
        "pool": pool_size,
        "seed": seed,
        "samples": samples,
        "model_source": os.path.dirname(sys.modules["sim.trial"].__file__ or ""),
        "trials": len(rows),
        "sum_wall_s": round(sum(walls), 2),
        "median_wall_s": statistics.median(walls) if walls else None,
        "max_wall_s": max(walls, default=None),
        "per_candidate": per_candidate,
        "rows": rows,
        "load_average": list(os.getloadavg()),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print the JSON result")
    ap.add_argument("--candidates", default="16,60,94", help="comma-separated pool indices")
    ap.add_argument("--samples", type=int, default=10, help="perturbed trials per candidate (after the nominal)")
    ap.add_argument("--pool", type=int, default=100, help="pool size (the quick job's: 100)")
    ap.add_argument("--seed", type=int, default=1, help="the job's sampling seed")
    ap.add_argument("--out", default=None, help="also write the JSON here")
    args = ap.parse_args(argv)
    result = replay([int(c) for c in args.candidates.split(",")], args.samples, args.pool, args.seed)
    text = json.dumps(result, indent=1)
    if args.out:
        with open(args.out, "w") as f:
            f.write(text + "\n")
    if args.json:
        print(text)
    else:
        print(f"{result['trials']} trials, {result['sum_wall_s']} s, median {result['median_wall_s']} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""How the closing law's update rate changes perturbed-trial outcomes (Barrett hand, the object's five test grasps),
against the reference setting (dt 0.5 ms, law every step, full pieces, simulated free closing, full hold).

    .venv/bin/python benchmarks/closing_law_rate.py --json --object mug --per-grasp 10 \
        --out benchmarks/results/closing_law_rate_mug.json

Runs, each on the same seeded 5 mm / 5° perturbations (``per_grasp`` per test grasp): the reference; the defaults
with the law every 1, 2, 5, 10 and 20 integration steps (20 = the default's 100 Hz at dt 0.5 ms); the defaults with
the TorqueSwitch break-away off, with the law every step and every 20 steps; and the model before the break-away
fix (τm split evenly over a motor's joints, a trip on a single reading of the load) at every step and every 20.
Reported per run: trials held (B > 0), mean Measure B and C, mean B per test grasp, the share of trials whose B
equals the reference's on the same draw, the mean |C − C_ref|, wall seconds per trial, and the settings changed.

The question it answers: does the outcome depend on the law's rate? It did, through the break-away, when a trip
took one reading of the load at or above the break-away torque: at every step the law also saw the one-step
impulse of a rigid first touch (mug grasp 4: 1.2-1.9 N·m for one 0.5 ms step between zeros, against 0.5 N·m), at
100 Hz only whichever spike it sampled. The model now trips on a load held for ``breakaway_hold_s`` (docs/breakaway.md).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

#: (name, base, changes): base "reference" is ``TrialSettings.reference()``, "default" is ``TrialSettings()``.
RUNS: tuple[tuple[str, str, dict], ...] = (
    ("reference", "reference", {}),
    ("default, law every step", "default", {"control_every": 1}),
    ("default, law every 2 steps", "default", {"control_every": 2}),
    ("default, law every 5 steps", "default", {"control_every": 5}),
    ("default, law every 10 steps", "default", {"control_every": 10}),
    ("default (law every 20 steps)", "default", {}),
    ("default, no break-away, law every step", "default", {"breakaway": False, "control_every": 1}),
    ("default, no break-away", "default", {"breakaway": False}),
    ("model before, law every step", "default", {"torque_split": "even", "breakaway_hold_s": 0.0, "control_every": 1}),
    ("model before (law every 20 steps)", "default", {"torque_split": "even", "breakaway_hold_s": 0.0}),
)


def run(name: str, per_grasp: int, seed: int, base: str, changes: dict) -> dict:
    """Perturbed trials of the object's test grasps under one setting (the same draws for every setting)."""
    import numpy as np

    from sim.hands import get_hand
    from sim.trial import run_trial
    from sim.trial_settings import TrialSettings
    from sim.uncertainty import sample_perturbation
    from tests.physics.known_grasps import BARRETT_GRASP_SETS, physics_object

    obj, hand = physics_object(name), get_hand("barrett")
    settings = (TrialSettings.reference() if base == "reference" else TrialSettings()).replace(**changes)
    rng = np.random.default_rng(seed)
    bs: list[float] = []
    cs: list[float] = []
    per: list[float] = []
    t0 = time.perf_counter()
    for grasp in BARRETT_GRASP_SETS[name]:
        rs = [run_trial(obj, hand, grasp, settings, perturbation=sample_perturbation(rng)) for _ in range(per_grasp)]
        bs += [r.measure_b for r in rs]
        cs += [r.measure_c for r in rs]
        per.append(round(statistics.fmean(r.measure_b for r in rs), 3))
    return {
        "base": base,
        "changes": changes,
        "trials": len(bs),
        "held": sum(b > 0 for b in bs),
        "mean_b": round(statistics.fmean(bs), 3),
        "mean_c": round(statistics.fmean(cs), 3),
        "mean_b_per_grasp": per,
        "wall_s_per_trial": round((time.perf_counter() - t0) / len(bs), 3),
        "b": bs,
        "c": [round(c, 4) for c in cs],
    }


def against(r: dict, ref: dict) -> dict:
    """Trial-by-trial agreement of a run with the reference run on the same draws."""
    n = len(ref["b"])
    return {
        "b_equal_share": round(sum(a == b for a, b in zip(r["b"], ref["b"])) / n, 3),
        "mean_abs_c_diff": round(statistics.fmean(abs(a - b) for a, b in zip(r["c"], ref["c"])), 3),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--json", action="store_true", help="print only the JSON result")
    ap.add_argument("--object", choices=("box", "cylinder", "mug"), default="mug")
    ap.add_argument("--per-grasp", type=int, default=10, help="perturbed trials per test grasp and setting")
    ap.add_argument("--seed", type=int, default=23)
    ap.add_argument("--out", type=Path, default=None, help="also write the JSON here")
    args = ap.parse_args(argv)
    result: dict = {
        "object": args.object,
        "per_grasp": args.per_grasp,
        "seed": args.seed,
        "loadavg_before": [round(x, 2) for x in os.getloadavg()],
        "runs": {},
    }
    for label, base, changes in RUNS:
        result["runs"][label] = r = run(args.object, args.per_grasp, args.seed, base, changes)
        r.update(against(r, result["runs"]["reference"]))
        if not args.json:
            print(
                f"{label}: {r['held']}/{r['trials']} held, mean B {r['mean_b']}, "
                f"B = ref {r['b_equal_share']}, {r['wall_s_per_trial']} s/trial"
            )
    result["loadavg_after"] = [round(x, 2) for x in os.getloadavg()]
    text = json.dumps(result, indent=2)
    if args.out:
        args.out.write_text(text + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

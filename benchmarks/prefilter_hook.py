"""The pre-filter's hook rule, measured: on the generated mug (seed Table I/II: 80 g, μ 0.47 / 0.19), sample Barrett
candidates with the job's sampler, run the pre-filter without the rule, run the nominal dynamic trial of every passer,
and count, per closing angle, how many of the candidates the rule would reject held the mug (Measure B > 0).

    .venv/bin/python benchmarks/prefilter_hook.py --json                              # default sampler, 200
    .venv/bin/python benchmarks/prefilter_hook.py --json --standoffs 0.005,0.01       # a standoff variant
    .venv/bin/python benchmarks/prefilter_hook.py --json --standoff-mode first-contact

``sim.static_grasp.PREFILTER_HOOK_RAD`` (100°) was chosen from four such runs (docs/prefilter.md).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

ANGLES_DEG = (90.0, 95.0, 100.0, 105.0, 110.0)
_STATE: dict = {}


def _init() -> None:
    from funnel import _mug

    from sim.engine import KinematicScene
    from sim.hands import get_hand

    _STATE["obj"], _STATE["hand"] = _mug(), get_hand("barrett")
    _STATE["scene"] = KinematicScene(_STATE["obj"], _STATE["hand"])


def _evaluate(job: dict) -> dict:
    import numpy as np

    from sim.grasp import Grasp
    from sim.static_grasp import StaticSettings, prefilter
    from sim.trial import run_trial

    obj, hand, scene = _STATE["obj"], _STATE["hand"], _STATE["scene"]
    g = Grasp(np.asarray(job["pose"], float), job["joints"])
    passed = prefilter(scene, hand, g, StaticSettings(prefilter_hook_rad=None)).passed
    out = {"passed": passed}
    if passed:
        out["hook_at"] = {
            str(a): not prefilter(scene, hand, g, StaticSettings(prefilter_hook_rad=math.radians(a))).passed
            for a in ANGLES_DEG
        }
        out["held"] = run_trial(obj, hand, g).measure_b > 0.0
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--json", action="store_true", help="print only the JSON result")
    ap.add_argument("--candidates", type=int, default=200)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--standoffs", default=None, help="comma-separated standoffs in m (default: the sampler's)")
    ap.add_argument("--standoff-mode", default=None, choices=("palm", "first-contact", "mixed"))
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    args = ap.parse_args(argv)

    import numpy as np
    from funnel import _mug

    from sim.hands import get_hand
    from sim.sampler import SamplerSettings, sample_candidate_pool

    changes: dict = {}
    if args.standoffs:
        changes["standoffs_m"] = tuple(float(x) for x in args.standoffs.split(","))
    if args.standoff_mode:
        changes["standoff_mode"] = args.standoff_mode
    settings = SamplerSettings(**changes)
    pool = sample_candidate_pool(
        _mug(), get_hand("barrett"), args.candidates, np.random.default_rng(args.seed), settings
    )
    jobs = [{"pose": c.grasp.pose.tolist(), "joints": dict(c.grasp.joints)} for c in pool]
    with ProcessPoolExecutor(max_workers=args.workers, initializer=_init) as ex:
        rows = list(ex.map(_evaluate, jobs, chunksize=4))
    passers = [r for r in rows if r["passed"]]
    by_angle = {}
    for a in ANGLES_DEG:
        rejected = [r for r in passers if r["hook_at"][str(a)]]
        kept = [r for r in passers if not r["hook_at"][str(a)]]
        by_angle[f"{a:.0f}"] = {
            "rejected": len(rejected),
            "rejected_held": sum(r["held"] for r in rejected),
            "kept": len(kept),
            "kept_held_share": (sum(r["held"] for r in kept) / len(kept)) if kept else None,
        }
    result = {
        "object": "generated mug, 80 g, mu 0.47 / 0.19",
        "hand": "barrett",
        "seed": args.seed,
        "sampler": {"standoffs_m": list(settings.standoffs_m), "standoff_mode": settings.standoff_mode},
        "candidates": len(rows),
        "passers_without_rule": len(passers),
        "held_share_without_rule": (sum(r["held"] for r in passers) / len(passers)) if passers else None,
        "hook_rule_by_angle_deg": by_angle,
        "load_average": list(os.getloadavg()),
    }
    print(json.dumps(result, indent=None if args.json else 2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

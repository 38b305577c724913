"""Wall seconds per dynamic trial (Barrett hand on the box, cylinder and mug test grasps) at the default settings
and at the reference setting (dt 0.5 ms, controller every step, full collision pieces), trials per second with 1 and
2 worker processes, and the peak RSS per process.

    .venv/bin/python benchmarks/trial_speed.py --json            # prints the JSON the acceptance check reads
    .venv/bin/python benchmarks/trial_speed.py --json --approach-mm 0   # trials start at the pre-grasp (no retreat)
    .venv/bin/python benchmarks/trial_speed.py --json --friction pyramid   # DART's box as is (before issue 8)
    .venv/bin/python benchmarks/trial_speed.py --json --perturbed 4        # + 4 perturbed trials per grasp, both

Each object's grasp set is its five test grasps (``BARRETT_GRASP_SETS`` in tests/physics/known_grasps.py);
``outcomes`` lists each grasp's Measure B in that order. Also reported (extra keys): CPU seconds, whether the
outcomes match, the 2-over-1 process scaling and the load average the run saw (the VM is shared).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import sys
import time
from concurrent.futures import ProcessPoolExecutor

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)


OBJECTS = ("box", "cylinder", "mug")


def _run(name: str, settings, repeats: int):
    """Median/max wall (and CPU) seconds over the object's test grasps, each run ``repeats`` times."""
    from sim.hands import get_hand
    from sim.trial import run_trial
    from tests.physics.known_grasps import BARRETT_GRASP_SETS, physics_object

    obj = physics_object(name)
    hand = get_hand("barrett")
    walls, cpus, outcomes = [], [], []
    for grasp in BARRETT_GRASP_SETS[name]:
        for _ in range(repeats):
            t0, c0 = time.perf_counter(), time.process_time()
            r = run_trial(obj, hand, grasp, settings)
            walls.append(time.perf_counter() - t0)
            cpus.append(time.process_time() - c0)
        outcomes.append(r.measure_b)
    return {
        "median_s": statistics.median(walls),
        "max_s": max(walls),
        "outcomes": outcomes,
        "cpu_median_s": statistics.median(cpus),
        "trials": len(walls),
    }


def _perturbed(name: str, settings, per_grasp: int, seed: int = 11) -> dict:
    """Outcome statistics over ``per_grasp`` perturbed trials (5 mm / 5°, seeded) of each of the object's test
    grasps: trials held (B > 0), mean B and C, median wall and CPU seconds."""
    import numpy as np

    from sim.hands import get_hand
    from sim.trial import run_trial
    from sim.uncertainty import sample_perturbation
    from tests.physics.known_grasps import BARRETT_GRASP_SETS, physics_object

    obj, hand, rng = physics_object(name), get_hand("barrett"), np.random.default_rng(seed)
    walls, cpus, bs, cs = [], [], [], []
    for grasp in BARRETT_GRASP_SETS[name]:
        for _ in range(per_grasp):
            delta = sample_perturbation(rng)
            t0, c0 = time.perf_counter(), time.process_time()
            r = run_trial(obj, hand, grasp, settings, perturbation=delta)
            walls.append(time.perf_counter() - t0)
            cpus.append(time.process_time() - c0)
            bs.append(r.measure_b)
            cs.append(r.measure_c)
    return {
        "trials": len(bs),
        "held": sum(b > 0 for b in bs),
        "mean_b": statistics.fmean(bs),
        "mean_c": statistics.fmean(cs),
        "median_s": statistics.median(walls),
        "cpu_median_s": statistics.median(cpus),
    }


def _rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # Linux: kB


_CHANGES: dict = {}  # TrialSettings overrides of this run (--approach-mm), also set in the pool's processes


def _settings(**changes):
    from sim.trial_settings import TrialSettings

    return TrialSettings(**{**_CHANGES, **changes})


def _worker_init(changes: dict | None = None) -> None:
    from sim.hands import get_hand
    from sim.trial import run_trial
    from tests.physics.known_grasps import BARRETT_GRASPS, physics_object

    if changes is not None:
        _CHANGES.update(changes)
    for name in OBJECTS:  # warm the caches (mesh shapes, reduced hulls) outside the timed part
        run_trial(physics_object(name), get_hand("barrett"), BARRETT_GRASPS[name], _settings())


def _worker_trial(job: tuple[str, int]) -> float:
    from sim.hands import get_hand
    from sim.trial import run_trial
    from tests.physics.known_grasps import BARRETT_GRASP_SETS, physics_object

    name, k = job
    grasps = BARRETT_GRASP_SETS[name]
    run_trial(physics_object(name), get_hand("barrett"), grasps[k % len(grasps)], _settings())
    return _rss_mb()


def _throughput(workers: int, n_trials: int) -> tuple[float, float]:
    jobs = [(OBJECTS[i % 3], i // 3) for i in range(n_trials)]
    with ProcessPoolExecutor(max_workers=workers, initializer=_worker_init, initargs=(dict(_CHANGES),)) as pool:
        list(pool.map(_worker_init_ping, range(workers * 2)))  # wait until every worker is initialised
        t0 = time.perf_counter()
        out = list(pool.map(_worker_trial, jobs))
        elapsed = time.perf_counter() - t0
    return n_trials / elapsed, max(out)


def _worker_init_ping(_: int) -> float:
    time.sleep(0.2)
    return _rss_mb()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--json", action="store_true", help="print only the JSON result")
    ap.add_argument("--repeats", type=int, default=2, help="default-setting runs of each test grasp (timing)")
    ap.add_argument("--throughput-trials", type=int, default=18, help="trials per throughput measurement")
    ap.add_argument(
        "--approach-mm",
        type=float,
        default=None,
        help="retreat of the guarded approach in mm (default: TrialSettings' 50 mm; the Barrett model "
        "before the rebuild needs 0, see tests/physics/known_grasps.py)",
    )
    ap.add_argument(
        "--friction",
        choices=("cone", "pyramid"),
        default="cone",
        help="TrialSettings.friction for every timed trial (default: the default setting's)",
    )
    ap.add_argument(
        "--perturbed",
        type=int,
        default=0,
        metavar="N",
        help="also run N perturbed trials of each test grasp under both settings and compare their "
        "statistics (held, mean B and C): perturbed outcomes are what a score is made of",
    )
    args = ap.parse_args(argv)
    if args.approach_mm is not None:
        _CHANGES["approach_distance_m"] = args.approach_mm / 1000.0
    _CHANGES["friction"] = args.friction

    from sim.trial_settings import TrialSettings

    _worker_init()  # warm caches in this process too, so both settings are timed on equal terms
    result: dict = {"objects": {}}
    for name in OBJECTS:
        d = _run(name, _settings(), args.repeats)
        ref = _run(name, TrialSettings.reference(**_CHANGES), 1)
        result["objects"][name] = {
            "default": d,
            "reference": ref,
            "speedup": ref["median_s"] / d["median_s"],
            "same_outcomes": d["outcomes"] == ref["outcomes"],
        }
        if args.perturbed > 0:
            result["objects"][name]["perturbed"] = {
                "default": _perturbed(name, _settings(), args.perturbed),
                "reference": _perturbed(name, TrialSettings.reference(**_CHANGES), args.perturbed),
            }
        if not args.json:
            print(name, json.dumps(result["objects"][name]), file=sys.stderr, flush=True)
    tps1, rss1 = _throughput(1, args.throughput_trials)
    tps2, rss2 = _throughput(2, args.throughput_trials)
    result["trials_per_s"] = {"1": tps1, "2": tps2}
    result["peak_rss_mb"] = max(rss1, rss2, _rss_mb())
    result["scaling_2_over_1"] = tps2 / tps1
    result["settings"] = {"default": _settings().to_json(), "reference": TrialSettings.reference(**_CHANGES).to_json()}
    result["load_average"] = list(os.getloadavg())
    print(json.dumps(result, indent=None if args.json else 2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Static trial + Measure A per candidate (methods Sa): median wall and CPU time on generated objects.

Wall time is what a user waits for; on a shared 2-core machine it includes time stolen by other processes, so the
process CPU time is reported too, with the 1-minute load average at the end.

The seed reports about 0.1 s per candidate for OpenRAVE's kinematic grasping + force-closure on its PC; our target
is a median ≤ 20 ms. Candidates come from :mod:`sim.sampler`; the timing covers :func:`close_static` plus
:func:`static_epsilon` only (one reused ``KinematicScene`` per object and hand, as the worker does).

    .venv/bin/python benchmarks/static_speed.py --json [--n 100] [--seed 0]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from sim.engine import KinematicScene  # noqa: E402
from sim.hands import get_hand  # noqa: E402
from sim.objects import prepare_object  # noqa: E402
from sim.sampler import SamplerSettings, sample_candidates  # noqa: E402
from sim.static_grasp import close_static, static_epsilon  # noqa: E402
from tests.conftest import make_box, make_cylinder, make_mug  # noqa: E402

#: A denser pool than the defaults: the Barrett's converging fingertips leave few collision-free palm-standoff
#: pre-grasps on small objects at the 20 mm grid.
DENSE = SamplerSettings(
    grid_spacing_m=0.01, rolls_rad=tuple(np.arange(8) * np.pi / 4), standoffs_m=(0.005, 0.01, 0.02, 0.03)
)
OBJECTS = {"box": (make_box, 0.3), "cylinder": (make_cylinder, 0.5), "mug": (make_mug, 0.08)}


def measure(name: str, hand_name: str, n: int, seed: int, cache_dir: Path) -> dict:
    make, mass = OBJECTS[name]
    obj = prepare_object(make(), mass_kg=mass, cache_dir=cache_dir)
    hand = get_hand(hand_name)
    scene = KinematicScene(obj, hand)
    grasps = sample_candidates(obj, hand, n, np.random.default_rng(seed), DENSE, scene=scene)
    times, cpu, eps, n_contacts = [], [], [], []
    for g in grasps:
        t0, c0 = time.perf_counter(), time.process_time()
        r = close_static(scene, hand, g)
        e = static_epsilon(obj, r)
        times.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
        eps.append(e)
        n_contacts.append(len(r.object_contacts))
    t = np.array(times) * 1e3
    return {
        "object": name,
        "hand": hand_name,
        "candidates": len(grasps),
        "median_ms": float(np.median(t)),
        "p90_ms": float(np.percentile(t, 90)),
        "max_ms": float(t.max()),
        "median_cpu_ms": float(np.median(cpu) * 1e3),
        "force_closure_fraction": float(np.mean(np.array(eps) > 0)),
        "median_object_contacts": float(np.median(n_contacts)),
    }


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--n", type=int, default=100, help="candidates per object and hand (default 100)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--objects", default="box,cylinder,mug")
    p.add_argument("--hands", default="barrett,parallel_jaw")
    p.add_argument("--cache-dir", type=Path, default=Path(os.path.expanduser("~/.cache/graspset/decompositions")))
    p.add_argument("--json", action="store_true")
    args = p.parse_args()
    rows = [
        measure(o, h, args.n, args.seed, args.cache_dir) for o in args.objects.split(",") for h in args.hands.split(",")
    ]
    out = {
        "rows": rows,
        "median_of_medians_ms": float(np.median([r["median_ms"] for r in rows])),
        "median_of_medians_cpu_ms": float(np.median([r["median_cpu_ms"] for r in rows])),
        "target_ms": 20.0,
        "load_average_1min": os.getloadavg()[0],
    }
    if args.json:
        print(json.dumps(out, indent=1))
    else:
        for r in rows:
            print(
                f"{r['object']:9s} {r['hand']:13s} n={r['candidates']:4d} median {r['median_ms']:6.2f} ms  "
                f"p90 {r['p90_ms']:6.2f} ms  force closure {100 * r['force_closure_fraction']:.0f} %"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Real scanned objects against the generated mug: convex decomposition seconds (first use and cached), piece count,
hull vertices, and seconds per dynamic trial of parallel-jaw grasps, per object, in one run.

    .venv/bin/python benchmarks/scanned_objects.py --json                    # the meshes in ../shared/meshes, if any
    .venv/bin/python benchmarks/scanned_objects.py --json --mesh scan.obj:0.12:m --grasps 8

For each object: ``sim.objects.load_mesh`` and ``prepare_object`` with an empty decomposition cache (CoACD runs:
``decomposition_s``), again with that cache (``cached_prepare_s``); ``--grasps`` candidates of the job's antipodal
sampler (seeded), each run as one nominal trial at the default trial settings (``trial_cpu_median_s``, CPU seconds:
the machine is shared). ``ratio_to_generated_mug`` compares the median with the generated mug's in the same run.
Objects whose file is missing are skipped and listed under ``skipped``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

SHARED = ROOT.parent / "shared" / "meshes"
#: (file, mass kg, units, μ hand, μ table): masses and friction from ../shared/meshes/README.md (seed Tables I/II, YCB).
DEFAULT_MESHES = (
    ("ycb_025_mug.dae", 0.118, "m", 0.47, 0.19),
    ("pybullet_mug.obj", 0.080, "m", 0.47, 0.19),
    ("fuze_bottle.dae", 0.595, "m", 0.5, 0.3),
    ("pop_tarts.dae", 0.175, "m", 0.5, 0.3),
)


def _measure(name: str, mesh, mass: float, mu_hand: float, mu_table: float, n_grasps: int, seed: int) -> dict:
    import numpy as np

    from sim.hands import get_hand
    from sim.objects import _DECOMPOSITION_MEMO, prepare_object
    from sim.sampler import SamplerSettings, sample_candidate_pool
    from sim.trial import run_trial

    hand = get_hand("parallel_jaw")
    with tempfile.TemporaryDirectory() as cache:
        _DECOMPOSITION_MEMO.clear()
        w0, c0 = time.perf_counter(), time.process_time()
        obj = prepare_object(mesh, mass_kg=mass, mu_hand=mu_hand, mu_table=mu_table, name=name, cache_dir=Path(cache))
        decomposition_s, decomposition_cpu_s = time.perf_counter() - w0, time.process_time() - c0
        _DECOMPOSITION_MEMO.clear()
        w0 = time.perf_counter()
        obj = prepare_object(mesh, mass_kg=mass, mu_hand=mu_hand, mu_table=mu_table, name=name, cache_dir=Path(cache))
        cached_s = time.perf_counter() - w0
    pool = sample_candidate_pool(obj, hand, n_grasps, np.random.default_rng(seed), SamplerSettings())
    cpu, wall, held = [], [], 0
    for c in pool:
        w0, c0 = time.perf_counter(), time.process_time()
        r = run_trial(obj, hand, c.grasp)
        cpu.append(time.process_time() - c0)
        wall.append(time.perf_counter() - w0)
        held += r.measure_b > 0
    return {
        "faces": int(len(mesh.faces)),
        "convex": bool(mesh.is_convex),
        "pieces": len(obj.collision_pieces),
        "hull_vertices": int(sum(len(p.vertices) for p in obj.collision_pieces)),
        "decomposition_s": round(decomposition_s, 2),
        "decomposition_cpu_s": round(decomposition_cpu_s, 2),
        "cached_prepare_s": round(cached_s, 3),
        "grasps": len(pool),
        "held": int(held),
        "trial_cpu_median_s": round(statistics.median(cpu), 3) if cpu else None,
        "trial_cpu_max_s": round(max(cpu), 3) if cpu else None,
        "trial_wall_median_s": round(statistics.median(wall), 3) if wall else None,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--json", action="store_true", help="print only the JSON result")
    ap.add_argument("--mesh", action="append", default=[], help="PATH:MASS_KG[:UNITS] (repeatable)")
    ap.add_argument("--grasps", type=int, default=8)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args(argv)

    from sim.errors import InvalidMesh
    from sim.objects import load_mesh
    from tests.conftest import make_mug

    todo: list[tuple[str, Path | None, float, str, float, float]] = [("generated_mug", None, 0.08, "m", 0.47, 0.19)]
    if args.mesh:
        for spec in args.mesh:
            path, mass, *units = spec.split(":")
            todo.append((Path(path).stem, Path(path), float(mass), units[0] if units else "m", 0.5, 0.3))
    else:
        todo += [(Path(f).stem, SHARED / f, m, u, mh, mt) for f, m, u, mh, mt in DEFAULT_MESHES]
    result: dict = {"hand": "parallel_jaw", "grasps_per_object": args.grasps, "objects": {}, "skipped": []}
    for name, path, mass, units, mu_hand, mu_table in todo:
        if path is not None and not path.exists():
            result["skipped"].append(str(path))
            continue
        try:
            mesh = make_mug() if path is None else load_mesh(path, units=units)
        except InvalidMesh as e:  # e.g. an open visual mesh: what an upload of it would answer
            result["objects"][name] = {"rejected": e.defect, "detail": str(e)}
            continue
        result["objects"][name] = _measure(name, mesh, mass, mu_hand, mu_table, args.grasps, args.seed)
        if not args.json:
            print(name, json.dumps(result["objects"][name]), file=sys.stderr)
    base = result["objects"]["generated_mug"]["trial_cpu_median_s"]
    for row in result["objects"].values():
        if "rejected" in row:
            continue
        row["ratio_to_generated_mug"] = (
            round(row["trial_cpu_median_s"] / base, 2) if base and row["trial_cpu_median_s"] else None
        )
    result["load_average"] = list(os.getloadavg())
    print(json.dumps(result, indent=None if args.json else 2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

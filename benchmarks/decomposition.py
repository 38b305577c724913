"""Convex decomposition: seconds, piece count, hull vertices and surface error per object and CoACD budget, in one run.

    .venv/bin/python benchmarks/decomposition.py --json                        # generated mug + ../shared/meshes
    .venv/bin/python benchmarks/decomposition.py --json --mesh scan.obj:m --budgets default,large_mesh

Each object is loaded with ``sim.objects.load_mesh`` (repaired as the service repairs it) and decomposed by CoACD with
each named budget (``BUDGETS``: the service's ``default`` and ``large_mesh`` parameter sets, plus variants with a
different piece cap), with no cache. Error of the pieces against the mesh, from 4000 seeded surface samples each way:

* ``mesh_to_pieces_p95_mm`` / ``_max_mm``: distance from points on the mesh's surface to the nearest piece surface
  (how far the collision geometry's surface is from the object's, where the object is);
* ``pieces_outside_p95_mm`` / ``_p99_mm``: how far points on the pieces' surfaces lie outside the mesh (hull excess a
  finger would touch before the real surface);
* ``volume_ratio``: Σ piece volume / mesh volume (> 1: the hulls fill concavities or overlap).

``service_budget`` names the set the service uses for that object (``sim.objects.coacd_params``). CoACD runs on
the calling thread's cores: the machine is shared, so compare within one run.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

SHARED = ROOT.parent / "shared" / "meshes"
DEFAULT_SCANS = ("ycb_025_mug.dae", "fuze_bottle.dae")


def budgets() -> dict[str, dict]:
    """The named CoACD parameter sets: the service's two, and each with other piece caps."""
    from sim.objects import COACD_LARGE_MESH_PARAMS, COACD_PARAMS

    return {
        "default": COACD_PARAMS,
        "large_mesh": COACD_LARGE_MESH_PARAMS,
        "large_mesh_48_pieces": {**COACD_LARGE_MESH_PARAMS, "max_convex_hull": 48},
        "large_mesh_64_pieces": {**COACD_LARGE_MESH_PARAMS, "max_convex_hull": 64},
    }


def surface_error(mesh, pieces, samples: int = 4000) -> dict:
    """The error measures of the module docstring (mm, seeded samples)."""
    import numpy as np
    import trimesh

    union = trimesh.util.concatenate(list(pieces))
    p, _ = trimesh.sample.sample_surface(mesh, samples, seed=1)
    _, d, _ = trimesh.proximity.closest_point(union, p)
    q, _ = trimesh.sample.sample_surface(union, samples, seed=2)
    outside = np.maximum(-trimesh.proximity.signed_distance(mesh, q), 0.0)  # trimesh: + inside
    return {
        "mesh_to_pieces_p95_mm": round(1e3 * float(np.percentile(d, 95)), 2),
        "mesh_to_pieces_max_mm": round(1e3 * float(d.max()), 2),
        "pieces_outside_p95_mm": round(1e3 * float(np.percentile(outside, 95)), 2),
        "pieces_outside_p99_mm": round(1e3 * float(np.percentile(outside, 99)), 2),
        "volume_ratio": round(float(sum(pc.volume for pc in pieces) / mesh.volume), 3),
    }


def decompose(mesh, params: dict) -> dict:
    """One CoACD run (``sim.objects.run_coacd``, uncached): seconds (wall and CPU), pieces, hull vertices and
    :func:`surface_error`."""
    from sim.objects import run_coacd

    t0, c0 = time.perf_counter(), time.process_time()
    pieces = run_coacd(mesh, params)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return {
        "decomposition_s": round(wall, 2),
        "decomposition_cpu_s": round(cpu, 2),
        "pieces": len(pieces),
        "hull_vertices": int(sum(len(pc.vertices) for pc in pieces)),
        **surface_error(mesh, pieces),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--json", action="store_true", help="print only the JSON result")
    ap.add_argument(
        "--mesh",
        action="append",
        default=[],
        help="PATH[:UNITS] (repeatable; default: the generated "
        "mug and, if present, " + ", ".join(DEFAULT_SCANS) + " from ../shared/meshes)",
    )
    ap.add_argument("--budgets", default=None, help="comma-separated names of BUDGETS (default: all)")
    ap.add_argument("--out", type=Path, default=None, help="also write the JSON here")
    args = ap.parse_args(argv)

    from sim.objects import COACD_PARAMS, coacd_params, load_mesh
    from tests.conftest import make_mug

    table = budgets()
    names = args.budgets.split(",") if args.budgets else list(table)
    unknown = [n for n in names if n not in table]
    if unknown:
        ap.error(f"unknown budget(s) {', '.join(unknown)}; one of {', '.join(table)}")

    objects = [("generated_mug", make_mug())]
    skipped = []
    specs = args.mesh or [str(SHARED / f) for f in DEFAULT_SCANS]
    for spec in specs:
        path, _, units = spec.partition(":")
        if not os.path.exists(path):
            skipped.append(path)
            continue
        objects.append((Path(path).stem, load_mesh(path, units=units or "m")))

    result: dict = {"objects": {}, "budgets": {n: table[n] for n in names}, "skipped": skipped}
    for name, mesh in objects:
        used = coacd_params(len(mesh.faces))
        entry = {
            "faces": len(mesh.faces),
            "service_budget": "default" if used is COACD_PARAMS else "large_mesh",
        }
        for budget in names:
            entry[budget] = decompose(mesh, table[budget])
            if not args.json:
                print(name, budget, entry[budget], flush=True)
        result["objects"][name] = entry
    result["load_average"] = list(os.getloadavg())
    text = json.dumps(result, indent=1)
    if args.out:
        args.out.write_text(text + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

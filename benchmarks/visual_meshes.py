"""The hand in the pictures: GLB size and build time of one grasp view per built-in hand, drawn with the collision
geometry (before), the full visual meshes, and the decimated visual meshes (after, :mod:`sim.visual_meshes`); plus
how far each decimated link is from its full visual mesh.

One grasp per hand: the first candidate the sampler gives on a generated box (seed 0), with the final hand at the
same pose, fingers fully closed (``HandSpec.closed_joint_positions``) — the render step's shape of picture (pre-grasp
+ final hand) without a simulation. ``glb_ms`` is posing the links, building the scene and exporting the GLB (what the
dashboard's 3-D view loads); ``png_ms`` the 200 px thumbnail; medians of ``--repeat`` runs with warm caches.
``decimate_ms`` is the one-off cost of the decimated meshes (empty memory and disk caches), paid by the first
picture of a hand on a host; later processes read them from disk, later pictures from memory.

Deviation: ``n`` points sampled evenly on each surface (seed 0/1), distances to the other surface, both ways, in mm
(max and 99th percentile), and the largest bounding-box corner difference.

    .venv/bin/python benchmarks/visual_meshes.py --json [--repeat 5] [--samples 4000]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path
from statistics import median

import numpy as np
import trimesh

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from sim import visual_meshes  # noqa: E402
from sim.engine import KinematicScene  # noqa: E402
from sim.hands import HAND_NAMES, get_hand  # noqa: E402
from sim.objects import prepare_object  # noqa: E402
from sim.sampler import sample_candidates  # noqa: E402
from sim.visual import grasp_scene, hand_link_meshes, render_thumbnail, scene_to_glb  # noqa: E402
from tests.conftest import make_box  # noqa: E402


def deviation_mm(full: trimesh.Trimesh, small: trimesh.Trimesh, n: int) -> dict:
    """Symmetric sampled surface distance (mm) between ``full`` and ``small`` and their bounding-box difference."""
    p, _ = trimesh.sample.sample_surface(full, n, seed=0)
    q, _ = trimesh.sample.sample_surface(small, n, seed=1)
    d = np.concatenate([trimesh.proximity.closest_point(small, p)[1], trimesh.proximity.closest_point(full, q)[1]])
    return {
        "max_mm": round(float(d.max()) * 1e3, 3),
        "p99_mm": round(float(np.percentile(d, 99)) * 1e3, 3),
        "bbox_mm": round(float(np.abs(full.bounds - small.bounds).max()) * 1e3, 3),
    }


def _view(obj, hand, scene, grasp, closed, geometry: str) -> tuple[trimesh.Scene, int]:
    if geometry == "visual_full":  # the undecimated visual meshes, for reference

        def links(T, q):
            scene.set_hand(T, q)
            return [(n, m.copy()) for n, m in scene.link_meshes(visual=True)]

        pre, final = links(grasp.pose, grasp.joints), links(grasp.pose, closed)
    else:
        pre = hand_link_meshes(obj, hand, grasp.pose, grasp.joints, scene=scene, geometry=geometry)
        final = hand_link_meshes(obj, hand, grasp.pose, closed, scene=scene, geometry=geometry)
    faces = sum(len(m.faces) for _, m in pre + final)
    return grasp_scene(obj.mesh, pre, final, T_world_obj=obj.T_world_obj), faces


def measure(hand_name: str, repeat: int, samples: int, cache_dir: Path) -> dict:
    obj = prepare_object(make_box(), mass_kg=0.3, cache_dir=cache_dir)
    hand = get_hand(hand_name)
    scene = KinematicScene(obj, hand)
    (grasp,) = sample_candidates(obj, hand, 1, np.random.default_rng(0), scene=scene)
    closed = hand.closed_joint_positions(grasp.joints)
    row: dict = {"hand": hand_name, "object": "box 50×90×140 mm"}

    visual_meshes.clear_memory_cache()
    t0 = time.perf_counter()  # an empty disk cache: what the first picture of a hand costs extra, once per host
    drawing = visual_meshes.link_drawing_meshes(hand, cache_dir=cache_dir / "visual-meshes")
    row["decimate_ms"] = round((time.perf_counter() - t0) * 1e3, 1)

    for geometry in ("collision", "visual_full", "drawing"):
        glb_t, png_t = [], []
        for _ in range(repeat):
            t0 = time.perf_counter()
            s, faces = _view(obj, hand, scene, grasp, closed, geometry)
            glb = scene_to_glb(s)
            glb_t.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            render_thumbnail(s, size_px=200)
            png_t.append(time.perf_counter() - t0)
        row[geometry] = {
            "hand_faces": faces,
            "glb_bytes": len(glb),
            "glb_ms": round(median(glb_t) * 1e3, 1),
            "png_ms": round(median(png_t) * 1e3, 1),
        }

    links = []
    for link in hand.links:
        dm = drawing.get(link.name)
        entry: dict = {"link": link.name, "source": None if dm is None else dm.source}
        if link.visuals and dm is not None and dm.source == "visual":
            parts = [g.mesh() for g in link.visuals]
            full = trimesh.util.concatenate(parts) if len(parts) > 1 else parts[0]
            small = dm.posed(np.eye(4))
            entry.update(faces_full=len(full.faces), faces=len(small.faces), **deviation_mm(full, small, samples))
        elif dm is not None:
            entry["faces"] = len(dm.faces)
        links.append(entry)
    row["links"] = links
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--samples", type=int, default=4000)
    ap.add_argument("--json", action="store_true", help="print JSON only")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        rows = [measure(h, args.repeat, args.samples, Path(tmp)) for h in HAND_NAMES]
    out = {
        "face_budget_per_link": visual_meshes.DRAWING_FACE_BUDGET,
        "repeat": args.repeat,
        "rows": rows,
        "load_avg_1min": round(os.getloadavg()[0], 2),
    }
    if args.json:
        print(json.dumps(out, indent=1))
        return
    for r in rows:
        print(r["hand"], {k: r[k] for k in ("collision", "visual_full", "drawing", "decimate_ms")})


if __name__ == "__main__":
    main()

"""Regenerate the files of ``examples/`` (run once; the outputs are committed).

    .venv/bin/python examples/make_examples.py

Writes, in this folder:

- ``mug.stl`` — a thin-walled plastic mug with a handle (outer radius 40 mm, height 95 mm, wall 4 mm), one
  watertight body, coordinates in **metres**, base on z = 0, axis +Z, handle on +X. Use it with ``--units m``
  and ``--mass 0.08`` (80 g, the plastic mug of Kim et al. 2013, Table I).
- ``grasp.json`` — one Barrett grasp (``graspset trial``): palm 2 mm off the mug wall opposite the handle,
  approaching along +X of the mug, fingers wrapping horizontally. Its open hand starts collision-free.
- ``grasps.json`` — five such Barrett grasps at other heights/azimuths (``graspset score`` / ``methods``).
- ``mug_jaw.h5`` — an ACRONYM-style HDF5 file (NVlabs/acronym layout) with parallel-jaw grasps on the same mug
  (``object/scale`` 1.0), sampled by our antipodal sampler; every open gripper starts collision-free.
- ``measured.csv`` — ``grasp_index,success_rate`` for ``grasps.json``. ILLUSTRATIVE numbers in the expected
  format, not lab measurements: replace them with your own robot's success rates.

Every grasp is checked with :class:`sim.engine.KinematicScene` (open hand vs object and table) before it is written.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np
import trimesh

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

from sim.engine import KinematicScene  # noqa: E402
from sim.geometry import make_pose  # noqa: E402
from sim.grasp import Grasp  # noqa: E402
from sim.grasp_io import write_grasps  # noqa: E402
from sim.hands import get_hand  # noqa: E402
from sim.objects import load_mesh, prepare_object  # noqa: E402

MUG_MASS_KG = 0.08  # Kim et al. 2013, Table I (plastic mug)


def make_mug(outer: float = 0.04, height: float = 0.095, wall: float = 0.004, bottom: float = 0.006) -> trimesh.Trimesh:
    """The mug of ``scripts/demo.sh`` and the tests (metres): a revolved cup united with a torus handle on +X."""
    profile = np.array(
        [[0.0, 0.0], [outer, 0.0], [outer, height], [outer - wall, height], [outer - wall, bottom], [0.0, bottom]]
    )
    cup = trimesh.creation.revolve(profile, sections=48)
    handle = trimesh.creation.torus(major_radius=0.028, minor_radius=0.006, major_sections=32, minor_sections=12)
    handle.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    handle.apply_translation([outer + 0.008, 0.0, height / 2])
    return trimesh.boolean.union([cup, handle], engine="manifold")


def barrett_side_grasp(x: float, y: float, z: float, azimuth_deg: float, spread: float = 0.0) -> Grasp:
    """Palm centre at (x, y, z) m in the mesh frame, approaching toward −(cos az, sin az, 0); hand +X = mesh +Z."""
    d = np.array([math.cos(math.radians(azimuth_deg)), math.sin(math.radians(azimuth_deg)), 0.0])
    zh, xh = -d, np.array([0.0, 0.0, 1.0])
    return Grasp(make_pose([x, y, z], np.column_stack([xh, np.cross(zh, xh), zh])), {"spread": spread})


def grasp_text(g: Grasp) -> str:
    """One grasp as compact JSON: the 4×4 pose one row per line, rounded to 0.1 µm / 1e-9."""
    rows = ",\n           ".join(json.dumps([round(float(v), 9) + 0.0 for v in row]) for row in np.asarray(g.pose))
    return f'{{"pose": [{rows}],\n "joints": {json.dumps(g.joints)}}}'


def feasible(obj, hand, grasp: Grasp) -> bool:
    """True if the open hand at the pre-grasp touches neither the object nor the table."""
    scene = KinematicScene(obj, hand)
    scene.set_hand(grasp.pose, hand.resolve_joints(grasp.joints))
    return not scene.in_collision()


def main() -> None:
    mug = make_mug()
    assert mug.is_volume and mug.body_count == 1
    mug.export(HERE / "mug.stl")
    obj = prepare_object(
        load_mesh(HERE / "mug.stl", units="m"), mass_kg=MUG_MASS_KG, mu_hand=0.47, mu_table=0.19, name="mug"
    )

    barrett = get_hand("barrett")
    r = 0.042  # palm 2 mm off the 40 mm wall
    grasps = [
        barrett_side_grasp(-r, 0.0, 0.0475, 180.0),
        barrett_side_grasp(-r, 0.0, 0.07, 180.0),
        barrett_side_grasp(-r, 0.0, 0.06, 180.0),
        barrett_side_grasp(r * math.cos(math.radians(240)), r * math.sin(math.radians(240)), 0.05, 240.0),
        barrett_side_grasp(r * math.cos(math.radians(120)), r * math.sin(math.radians(120)), 0.05, 120.0),
    ]
    for i, g in enumerate(grasps):
        assert feasible(obj, barrett, g), f"Barrett grasp {i} starts in collision"
    # grasp.json holds one object, not a list (what `graspset trial --grasp` reads)
    (HERE / "grasp.json").write_text(grasp_text(grasps[0]) + "\n")
    (HERE / "grasps.json").write_text("[" + ",\n".join(grasp_text(g) for g in grasps) + "]\n")

    from sim.sampler import SamplerSettings, sample_candidates

    jaw = get_hand("parallel_jaw")
    jaw_grasps = sample_candidates(obj, jaw, 8, np.random.default_rng(1), SamplerSettings())
    opening = jaw_grasps[0].joints.get("opening") if jaw_grasps else None
    jaw_grasps = [g for g in jaw_grasps if g.joints.get("opening") == opening]  # ACRONYM: one configuration
    jaw_grasps = [g for g in jaw_grasps if feasible(obj, jaw, g)]
    assert jaw_grasps, "no collision-free parallel-jaw candidate"
    write_grasps(HERE / "mug_jaw.h5", jaw_grasps, object_file="mug.stl")

    rates = [0.9, 0.8, 0.6, 0.7, 0.3]  # illustrative, see the module docstring
    (HERE / "measured.csv").write_text(
        "grasp_index,success_rate\n" + "".join(f"{i},{r}\n" for i, r in enumerate(rates))
    )
    print(
        f"wrote {HERE}: mug.stl ({len(mug.faces)} faces), grasp.json, grasps.json ({len(grasps)}), "
        f"mug_jaw.h5 ({len(jaw_grasps)}), measured.csv"
    )


if __name__ == "__main__":
    main()

"""Share of infeasible perturbed trials of the known test grasps under 5 mm / 5° pose errors (issue 8, item 2).

A perturbed trial is infeasible when the open hand cannot even start: with the guarded approach (sim.trial), when
its retreat pose — ``approach_distance_m`` back along the hand's −Z from the perturbed pre-grasp — already collides
with the object or the table (:func:`sim.approach.sweep_approach`, exactly the check ``run_trial`` makes). For
comparison the rule before issue 8 is reported too: the perturbed pre-grasp collides even after backing off up to
2 cm along −Z in 2 mm steps. Only collision checks run (no dynamics), so this is fast.

    .venv/bin/python benchmarks/infeasible_share.py --json                 # 100 perturbations per grasp, seed 0
    .venv/bin/python benchmarks/infeasible_share.py --samples 200 --seed 3

Perturbation i of grasp g is the i-th draw of ``sim.evaluation.candidate_rng(seed, g)`` — the draws a
``graspset score --seed S`` run of the same grasps makes.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)

OLD_BACKOFF_MAX_M, OLD_BACKOFF_STEP_M = 0.02, 0.002  # the back-off of TrialSettings before issue 8


def _grasps():
    from tests.physics.known_grasps import BARRETT_GRASPS, JAW_TOP_PINCH_BOX

    out = [(f"barrett/{name}", "barrett", name, g) for name, g in BARRETT_GRASPS.items()]
    out.append(("parallel_jaw/box-top-pinch", "parallel_jaw", "box", JAW_TOP_PINCH_BOX))
    return out


def _old_rule_infeasible(scene, T, joints) -> bool:
    from sim.approach import offset_along_approach

    steps = int(round(OLD_BACKOFF_MAX_M / OLD_BACKOFF_STEP_M))
    for k in range(steps + 1):
        scene.set_hand(offset_along_approach(T, -k * OLD_BACKOFF_STEP_M), joints)
        if not scene.in_collision():
            return False
    return True


def measure(samples: int, seed: int, e_p_m: float, e_r_rad: float, approach_m: float, step_m: float) -> dict:
    from sim.approach import sweep_approach
    from sim.engine import KinematicScene
    from sim.evaluation import candidate_rng
    from sim.hands import get_hand
    from sim.uncertainty import perturbation_matrix, sample_error
    from tests.physics.known_grasps import physics_object

    rows = {}
    for gi, (label, hand_name, obj_name, grasp) in enumerate(_grasps()):
        obj, hand = physics_object(obj_name), get_hand(hand_name)
        scene = KinematicScene(obj, hand)
        joints = hand.resolve_joints(grasp.joints)
        rng = candidate_rng(seed, gi)
        new = old = 0
        for _ in range(samples):
            dp, dr = sample_error(rng, e_p_m, e_r_rad)
            T = perturbation_matrix(dp, dr, obj.com) @ grasp.pose
            new += sweep_approach(scene, T, joints, approach_m, step_m).infeasible
            old += _old_rule_infeasible(scene, T, joints)
        nominal = sweep_approach(scene, grasp.pose, joints, approach_m, step_m).infeasible
        rows[label] = {
            "samples": samples,
            "infeasible": new,
            "share": new / samples,
            "nominal_infeasible": nominal,
            "old_rule_infeasible": old,
            "old_rule_share": old / samples,
        }
    total = sum(r["infeasible"] for r in rows.values())
    n = samples * len(rows)
    return {
        "grasps": rows,
        "overall_share": total / n,
        "overall_old_rule_share": sum(r["old_rule_infeasible"] for r in rows.values()) / n,
        "settings": {
            "samples": samples,
            "seed": seed,
            "e_p_mm": e_p_m * 1e3,
            "e_r_deg": math.degrees(e_r_rad),
            "approach_distance_m": approach_m,
            "approach_step_m": step_m,
            "old_rule": {"backoff_max_m": OLD_BACKOFF_MAX_M, "backoff_step_m": OLD_BACKOFF_STEP_M},
        },
    }


def main(argv: list[str] | None = None) -> int:
    from sim.trial_settings import TrialSettings

    d = TrialSettings()
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--samples", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--e-p-mm", type=float, default=5.0)
    ap.add_argument("--e-r-deg", type=float, default=5.0)
    ap.add_argument("--approach-mm", type=float, default=d.approach_distance_m * 1e3)
    ap.add_argument("--json", action="store_true", help="print only the JSON")
    args = ap.parse_args(argv)
    out = measure(
        args.samples,
        args.seed,
        args.e_p_mm / 1e3,
        math.radians(args.e_r_deg),
        args.approach_mm / 1e3,
        d.approach_step_m,
    )
    if not args.json:
        for label, r in out["grasps"].items():
            print(
                f"{label:28s} infeasible {r['share']:6.1%} (old rule {r['old_rule_share']:6.1%})"
                f"{'  nominal infeasible' if r['nominal_infeasible'] else ''}",
                file=sys.stderr,
            )
    print(json.dumps(out, indent=None if args.json else 2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Measured friction of the trial's world, per friction model: the figures of ``docs/friction.md``.

    .venv/bin/python benchmarks/friction_cone.py [--json]

* Slide onset: the 0.5 kg block of ``tests/physics/test_friction_cone.py`` pushed at its centre of mass along 0°,
  22.5°, 30°, 45°, 67.5°; the smallest push (÷ μ·m·g) that moves it > 0.5 mm in 0.3 s, by bisection (9 halvings
  of [0.7, 1.8]: ±0.2 %; the 0.5 mm criterion itself reads ≈ +0.4 % high).
* Sliding friction: |friction force| ÷ μ·m·g under a 1.5 μmg push, from the block's acceleration.
* Pinch: the parallel-jaw pinch of the same test file; the smallest μ (÷ μ* = L / 2F_n) at which the slab slips
  < 1 mm, by bisection, with the load along gravity and at 45° in the pads' plane.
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

DIRECTIONS_DEG = (0.0, 22.5, 30.0, 45.0, 67.5)


def _bisect(moves, lo: float, hi: float, halvings: int = 9) -> float:
    """The boundary of ``moves(x)`` (True above it) in [lo, hi]."""
    for _ in range(halvings):
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if moves(mid) else (mid, hi)
    return 0.5 * (lo + hi)


def measure(friction: str) -> dict:
    import numpy as np

    from sim.engine import GRAVITY_M_S2
    from tests.physics import test_friction_cone as T

    onset = {
        d: _bisect(lambda r, d=d: np.linalg.norm(T._push(T._block_scene(friction), r, d, 0.3)) > 0.5e-3, 0.7, 1.8)
        for d in DIRECTIONS_DEG
    }
    sliding = {}
    for d in DIRECTIONS_DEG:
        scene = T._block_scene(friction)
        a = math.radians(d)
        push = 1.5 * T.MU_TABLE * T.BLOCK_MASS_KG * GRAVITY_M_S2 * np.array([math.cos(a), math.sin(a), 0.0])
        scene.apply_object_force(push)
        scene.step(int(round(0.05 / T.DT)))
        v0 = scene.object_velocity()[3:].copy()
        scene.step(int(round(0.1 / T.DT)))
        f = T.BLOCK_MASS_KG * (scene.object_velocity()[3:] - v0) / 0.1 - push
        sliding[d] = float(np.linalg.norm(f[:2]) / (T.MU_TABLE * T.BLOCK_MASS_KG * GRAVITY_M_S2))
    pinch = {}
    for diagonal in (False, True):
        load = T.SLAB_MASS_KG * GRAVITY_M_S2 * (math.sqrt(2.0) if diagonal else 1.0)
        mu_star = load / (2.0 * T.PAD_FORCE_N)
        holds_above = _bisect(lambda r, m=mu_star, d=diagonal: T._pinch(r * m, d, friction)[0] < 1e-3, 0.5, 1.6, 8)
        pinch["45deg" if diagonal else "gravity"] = holds_above
    return {
        "slide_onset_over_mu_m_g": onset,
        "sliding_friction_over_mu_m_g": sliding,
        "pinch_hold_mu_over_theory": pinch,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--json", action="store_true", help="print only the JSON result")
    args = ap.parse_args(argv)
    from sim.trial_settings import TrialSettings

    out = {"dt_s": TrialSettings().dt, "models": {m: measure(m) for m in ("pyramid", "cone")}}
    print(json.dumps(out, indent=None if args.json else 2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

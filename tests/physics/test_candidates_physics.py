"""Candidates worth simulating: on the generated mug with default settings, the share of candidates that pass the
static pre-filter and lift the mug in their nominal dynamic trial (before the hands and samplers were rebuilt: 3 %).

Target 60 % for both hands. Measured (seed 7): parallel jaw 11/12, Barrett 8/11. Over 3 × 200 default Barrett
candidates (seeds 1-3; the hook rule on, the spread-0 preshapes of the hand file) 354 of 550 passers (64 %; 66 %,
67 % and 60 % per seed) hold the mug; with OpenRAVE's three Barrett–mug preshapes it was 53-54 % (docs/prefilter.md)."""

from __future__ import annotations

import numpy as np
import pytest

from sim.engine import KinematicScene
from sim.hands import get_hand
from sim.sampler import SamplerSettings, sample_candidate_pool
from sim.static_grasp import prefilter
from sim.trial import run_trial

from .known_grasps import physics_object


@pytest.mark.parametrize("hand_name, at_least", [("barrett", 0.6), ("parallel_jaw", 0.6)])
def test_most_prefilter_passers_lift_the_mug(hand_name, at_least):
    mug, hand = physics_object("mug"), get_hand(hand_name)
    scene = KinematicScene(mug, hand)
    pool = sample_candidate_pool(mug, hand, 12, np.random.default_rng(7), SamplerSettings(), scene)
    assert len(pool) == 12
    passers = [c for c in pool if prefilter(scene, hand, c.grasp).passed]
    assert len(passers) >= 6
    lifted = [run_trial(mug, hand, c.grasp).lifted for c in passers]
    share = sum(lifted) / len(lifted)
    print(f"{hand_name}: {len(passers)}/{len(pool)} pass the pre-filter, {sum(lifted)} of them lift the mug")
    assert share >= at_least, f"{hand_name}: only {sum(lifted)}/{len(passers)} pre-filter passers lift the mug"

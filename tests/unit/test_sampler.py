"""The OpenRAVE-style candidate sampler: determinism, coverage of faces and rolls, collision-free pre-grasps."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from sim.engine import KinematicScene
from sim.errors import InvalidSettings
from sim.hands import get_hand
from sim.objects import prepare_object
from sim.sampler import (
    OPENRAVE_BARRETT_MUG_PRESHAPES,
    SamplerSettings,
    approach_rays,
    palm_offset_m,
    sample_candidate_pool,
    sample_candidates,
)
from tests.conftest import make_box

COARSE = SamplerSettings(grid_spacing_m=0.03)
FIRST_CONTACT = SamplerSettings(grid_spacing_m=0.03, standoff_mode="first-contact")
PALM = SamplerSettings(standoff_mode="palm", method="openrave")


@pytest.fixture(scope="module")
def box():
    return prepare_object(make_box(), mass_kg=0.3)


@pytest.fixture(scope="module")
def cube():
    return prepare_object(make_box((0.04, 0.04, 0.04)), mass_kg=0.1)


@pytest.fixture(scope="module")
def barrett():
    return get_hand("barrett")


@pytest.fixture(scope="module")
def jaw():
    return get_hand("parallel_jaw")


@pytest.fixture(scope="module")
def pool(box, barrett):
    return sample_candidate_pool(box, barrett, None, np.random.default_rng(1), FIRST_CONTACT)


@pytest.fixture(scope="module")
def jaw_pool(cube, jaw):
    return sample_candidate_pool(cube, jaw, None, np.random.default_rng(1), PALM)


def test_rays_follow_the_openrave_grid_and_hit_every_face(box):
    rays = approach_rays(box.mesh, SamplerSettings())
    faces = {r.face for r in rays}
    assert faces == {"+x", "-x", "+y", "-y", "+z", "-z"}
    # +z face of the 5 × 9 cm top, padded by 1 cm: grid over ±0.035 × ±0.055 at 2 cm, hits only inside ±0.025 × ±0.045.
    top = [r for r in rays if r.face == "+z"]
    assert len(top) == 3 * 5
    for r in top:
        assert r.point[2] == pytest.approx(0.07) and np.allclose(r.normal, [0, 0, 1])


def test_same_seed_same_candidates_and_prefix_property(box, barrett, pool):
    a = sample_candidates(box, barrett, 25, np.random.default_rng(1), FIRST_CONTACT)
    b = sample_candidates(box, barrett, 25, np.random.default_rng(1), FIRST_CONTACT)
    c = sample_candidates(box, barrett, 25, np.random.default_rng(2), FIRST_CONTACT)
    assert len(a) == 25
    assert all(np.array_equal(x.pose, y.pose) and x.joints == y.joints for x, y in zip(a, b))
    assert any(not np.array_equal(x.pose, y.pose) for x, y in zip(a, c))
    # Asking for fewer gives the first ones of the same shuffled pool.
    assert all(np.array_equal(x.pose, p.grasp.pose) for x, p in zip(a, pool))


def test_every_free_face_and_roll_produces_candidates(box, barrett, pool, jaw_pool):
    # First-contact mode, Barrett on the 5 × 9 × 14 cm box: every face but the one on the table, every roll.
    faces = {c.face for c in pool}
    assert faces == {"+x", "-x", "+y", "-y", "+z"}  # −z rests on the table: no hand fits below it
    for face in faces:
        rolls = {round(c.roll_rad, 6) for c in pool if c.face == face}
        assert rolls == {round(r, 6) for r in COARSE.rolls_rad}, face
    assert {c.standoff_m for c in pool} == set(COARSE.standoffs_m)
    # The hand file's preshapes (f1, f2, f3, spread): spread 0 with the fingers at 0.5, 0.8 and 0 rad.
    assert {(c.preshape["spread"], c.preshape["f1"]) for c in pool} == {(0.0, 0.5), (0.0, 0.8), (0.0, 0.0)}
    orave = dataclasses.replace(FIRST_CONTACT, preshapes=OPENRAVE_BARRETT_MUG_PRESHAPES)
    spreads = {
        round(c.preshape["spread"], 9) for c in sample_candidate_pool(box, barrett, 60, np.random.default_rng(1), orave)
    }
    assert spreads == {0.0, round(math.pi / 3, 9), round(math.pi / 2, 9)}
    # Palm mode, parallel jaw on a 4 cm cube: the top face in every roll; the side faces in the rolls that close
    # horizontally (closing vertically would put one jaw below the table top).
    by_face = {}
    for c in jaw_pool:
        by_face.setdefault(c.face, set()).add(round(math.degrees(c.roll_rad)))
    assert by_face == {"+z": {0, 90, 180, 270}, "+x": {0, 180}, "-x": {0, 180}, "+y": {0, 180}, "-y": {0, 180}}


def test_no_candidate_starts_in_collision_or_below_the_table(box, cube, barrett, jaw, pool, jaw_pool):
    for obj, hand, cands in ((box, barrett, pool), (cube, jaw, jaw_pool)):
        scene = KinematicScene(obj, hand)
        for c in cands:
            scene.set_hand(c.grasp.pose, c.grasp.joints)
            assert not scene.in_collision()
            assert (obj.T_world_obj @ c.grasp.pose)[2, 3] >= 0.0


def test_palm_mode_puts_the_palm_surface_at_the_standoff(cube, jaw, jaw_pool):
    rays = approach_rays(cube.mesh, SamplerSettings())
    palm = palm_offset_m(jaw)
    assert palm == pytest.approx(0.066)  # franka_description hand.stl top (finger guides)
    for c in jaw_pool:
        ray = rays[c.ray_index]
        z = c.grasp.pose[:3, 2]
        assert np.allclose(z, -ray.normal, atol=1e-12)
        palm_point = c.grasp.pose[:3, 3] + palm * z
        assert np.allclose(ray.point - palm_point, c.standoff_m * z, atol=1e-12)


def test_first_contact_mode_standoff_is_the_gap_to_first_touch(box, barrett, pool):
    scene = KinematicScene(box, barrett)
    rays = approach_rays(box.mesh, COARSE)
    for c in pool[:40]:
        ray = rays[c.ray_index]
        z = c.grasp.pose[:3, 2]
        assert np.allclose(z, -ray.normal, atol=1e-12)
        offset = ray.point - c.grasp.pose[:3, 3]  # the hit point lies on the approach axis
        assert np.linalg.norm(np.cross(offset, z)) < 1e-9
        # Moving forward by the standoff plus 1 mm touches the object (or table); by standoff − 1 mm does not.
        for extra, expect in ((0.001, True), (-0.001, False)):
            T = c.grasp.pose.copy()
            T[:3, 3] += (c.standoff_m + extra) * z
            scene.set_hand(T, c.grasp.joints)
            assert scene.in_collision() is expect


def test_mixed_mode_fills_up_with_first_contact_candidates(cube, jaw, jaw_pool):
    n = len(jaw_pool) + 10
    no_topup = SamplerSettings(method="openrave", topup_surface_rays=0)
    mixed = sample_candidate_pool(cube, jaw, n, np.random.default_rng(1), no_topup)
    assert len(mixed) == n
    assert [c.standoff_mode for c in mixed] == ["palm"] * len(jaw_pool) + ["first-contact"] * 10
    assert all(np.array_equal(a.grasp.pose, b.grasp.pose) for a, b in zip(mixed, jaw_pool))
    few = sample_candidate_pool(cube, jaw, 5, np.random.default_rng(1), SamplerSettings(method="openrave"))
    assert [c.standoff_mode for c in few] == ["palm"] * 5


def test_mixed_mode_tops_up_with_palm_mode_surface_rays_before_first_contact(cube, jaw, jaw_pool):
    settings = SamplerSettings(method="openrave", topup_surface_rays=40)
    every = sample_candidate_pool(cube, jaw, None, np.random.default_rng(1), settings)
    stage = [0 if c.face != "surface" else 1 for c in every if c.standoff_mode == "palm"]
    k = len(jaw_pool)
    assert stage[:k] == [0] * k and all(np.array_equal(a.grasp.pose, b.grasp.pose) for a, b in zip(every, jaw_pool))
    assert stage[k:] and set(stage[k:]) == {1}  # then palm-mode candidates on surface rays ...
    modes = [c.standoff_mode for c in every]
    assert modes == sorted(modes, key=lambda m: m != "palm") and "first-contact" in modes  # ... then first-contact
    palm = palm_offset_m(jaw)
    for c in every[k : k + len(stage) - k]:
        z = c.grasp.pose[:3, 2]
        assert c.face == "surface" and np.allclose(c.approach, z)
        # the palm face sits the standoff back from the sampled surface point, along the approach (−normal)
        assert np.allclose(c.point - (c.grasp.pose[:3, 3] + palm * z), c.standoff_m * z, atol=1e-12)
        assert c.provenance()["point"] == [float(v) for v in c.point]


def test_settings_are_validated():
    with pytest.raises(InvalidSettings):
        SamplerSettings(standoffs_m=(0.0, 0.025))
    with pytest.raises(InvalidSettings):
        SamplerSettings(faces=("+w",))
    with pytest.raises(InvalidSettings):
        SamplerSettings(grid_spacing_m=0)
    with pytest.raises(InvalidSettings):
        SamplerSettings(standoff_mode="touch")

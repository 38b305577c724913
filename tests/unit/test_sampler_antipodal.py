"""The antipodal parallel-jaw sampler, near-duplicate merging, provenance and the kinematic pre-filter."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from sim.engine import KinematicScene
from sim.geometry import make_pose
from sim.grasp import Grasp
from sim.hands import get_hand
from sim.objects import prepare_object
from sim.sampler import SamplerSettings, distinct_directions, sample_candidate_pool
from sim.static_grasp import prefilter
from tests.conftest import make_box, make_cylinder, make_mug

OBJECTS = {"box": (make_box, 0.175), "cylinder": (make_cylinder, 0.595), "mug": (make_mug, 0.08)}


@pytest.fixture(scope="module", params=sorted(OBJECTS))
def obj(request):
    make, mass = OBJECTS[request.param]
    return prepare_object(make(), mass_kg=mass, name=request.param)


@pytest.mark.parametrize("hand_name", ["parallel_jaw", "barrett"])
def test_both_samplers_give_the_count_collision_free_from_four_directions(obj, hand_name):
    hand = get_hand(hand_name)
    scene = KinematicScene(obj, hand)
    summary: dict = {}
    pool = sample_candidate_pool(obj, hand, 25, np.random.default_rng(4), SamplerSettings(), scene, summary)
    assert summary["method"] == ("antipodal" if hand_name == "parallel_jaw" else "openrave")
    assert len(pool) == 25 and summary["returned"] == 25
    assert distinct_directions([c.approach for c in pool]) >= 4 and summary["approach_directions"] >= 4
    for c in pool:
        scene.set_hand(c.grasp.pose, c.grasp.joints)
        assert not scene.in_collision()
        assert (obj.T_world_obj @ c.grasp.pose)[2, 3] >= 0.0
    again = sample_candidate_pool(obj, hand, 25, np.random.default_rng(4), SamplerSettings(), scene)
    assert all(np.array_equal(a.grasp.pose, b.grasp.pose) for a, b in zip(pool, again))


def test_antipodal_contacts_lie_in_both_friction_cones_on_a_box():
    """Known answer: on a box the two contacts are on opposite parallel faces, and the grasp axis is inside the
    friction cone (half-angle atan μ) of both face normals."""
    box = prepare_object(make_box((0.05, 0.06, 0.07)), mass_kg=0.1, mu_hand=0.4)
    hand = get_hand("parallel_jaw")
    pool = sample_candidate_pool(box, hand, 30, np.random.default_rng(0), SamplerSettings())
    half = math.atan(0.4)
    lo, hi = box.mesh.bounds
    for c in pool:
        x = c.grasp.pose[:3, 0]  # the closing axis
        p1, p2 = c.point, c.contact2
        np.testing.assert_allclose(p2 - p1, c.width_m * x, atol=1e-9)
        on = [k for k in range(3) if min(abs(p1[k] - lo[k]), abs(p1[k] - hi[k])) < 1e-9]
        assert len(on) >= 1
        k = on[0]
        n1 = np.zeros(3)
        n1[k] = 1.0 if abs(p1[k] - hi[k]) < 1e-9 else -1.0
        assert abs(p2[k] - (lo[k] if n1[k] > 0 else hi[k])) < 1e-9  # the opposite face
        assert math.acos(min(1.0, float(-n1 @ x))) <= half + 1e-9  # inside p1's cone (inward normal −n1)
        n2 = -n1  # the opposite face's outward normal
        assert math.acos(min(1.0, float(n2 @ x))) <= half + 1e-9  # inside p2's cone
        assert c.width_m <= 0.08 - 0.002
        centre = c.grasp.pose[:3, 3] + hand.tcp_z_m * c.grasp.pose[:3, 2]
        np.testing.assert_allclose(centre, 0.5 * (p1 + p2), atol=1e-9)
        prov = c.provenance()
        assert prov["sampler"] == "antipodal" and prov["width_m"] == pytest.approx(c.width_m)


def test_near_duplicates_are_merged_and_counted():
    box = prepare_object(make_box(), mass_kg=0.175)
    hand = get_hand("barrett")
    dense = SamplerSettings(
        grid_spacing_m=0.002,
        standoff_mode="palm",
        faces=("+z",),
        rolls_rad=(0.0,),
        standoffs_m=(0.01,),
        preshapes=({"spread": 0.0},),
    )
    summary: dict = {}
    pool = sample_candidate_pool(box, hand, None, np.random.default_rng(0), dense, summary=summary)
    assert summary["merged_duplicates"] > 0
    origins = np.array([c.grasp.pose[:3, 3] for c in pool])
    d = np.linalg.norm(origins[:, None] - origins[None], axis=2) + np.eye(len(pool))
    assert d.min() > 0.005
    off = sample_candidate_pool(
        box, hand, None, np.random.default_rng(0), SamplerSettings(**{**dense.__dict__, "dedup_position_m": 0.0})
    )
    assert len(off) == len(pool) + summary["merged_duplicates"]


def test_openrave_provenance_and_surface_rays():
    mug = prepare_object(make_mug(), mass_kg=0.08)
    hand = get_hand("barrett")
    pool = sample_candidate_pool(
        mug, hand, 20, np.random.default_rng(2), SamplerSettings(surface_rays=200, faces=("+z",))
    )
    assert {c.face for c in pool} <= {"+z", "surface"} and "surface" in {c.face for c in pool}
    for c in pool:
        prov = c.provenance()
        assert prov["sampler"] == "openrave"
        np.testing.assert_allclose(prov["approach"], c.grasp.pose[:3, 2])
        assert set(prov) >= {"point", "roll_rad", "standoff_m", "preshape", "face"}


def test_prefilter_needs_two_opposing_fingers():
    box = prepare_object(make_box(), mass_kg=0.175)
    jaw = get_hand("parallel_jaw")
    scene = KinematicScene(box, jaw)
    # Jaws across the 5 cm width from above: both pads touch opposite faces.
    pinch = Grasp(make_pose([0.0, 0.0, 0.07 + 0.1129 - 0.03], Rotation.from_euler("x", math.pi)), {"opening": 0.08})
    r = prefilter(scene, jaw, pinch)
    assert r.passed and r.fingers == ["left_finger_joint", "right_finger_joint"]
    # 0.5 m above the box the jaw closes on air.
    air = Grasp(make_pose([0.0, 0.0, 0.6], Rotation.from_euler("x", math.pi)), {"opening": 0.08})
    r = prefilter(scene, jaw, air)
    assert not r.passed and r.reason == "closes on air"
    barrett = get_hand("barrett")
    r = prefilter(
        KinematicScene(box, barrett), barrett, Grasp(make_pose([0, 0, 0.6], Rotation.from_euler("x", math.pi)), {})
    )
    assert not r.passed and r.reason == "closes on air"

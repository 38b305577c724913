"""The built-in hands as data (URDF + hand file, :mod:`sim.hands.loader`) against the Python-built versions they
replace (kept as references in ``tests/physics/python_built_*.py``): the same description to the bit, and the same
outcomes on the physics tests' grasps (B equal, C within 0.02)."""

from __future__ import annotations

import numpy as np
import pytest

from sim.hands import get_hand
from sim.trial import run_trial
from tests.physics.known_grasps import BARRETT_GRASPS, BARRETT_IN_AIR, JAW_TOP_PINCH_BOX, physics_object
from tests.physics.python_built_barrett import barrett_bh8_280
from tests.physics.python_built_jaw import franka_parallel_jaw

REFERENCES = {"barrett": barrett_bh8_280, "parallel_jaw": franka_parallel_jaw}


@pytest.mark.parametrize("name", sorted(REFERENCES))
def test_data_built_hand_is_the_python_built_hand(name):
    py, data = REFERENCES[name](), get_hand(name)
    assert data.links[0].name == py.links[0].name
    assert sorted(data.link_names) == sorted(py.link_names)
    assert data.joint_names == py.joint_names
    for a, b in zip(py.joints, data.joints):
        assert (a.kind, a.parent, a.child, a.role, a.lower, a.upper) == (
            b.kind,
            b.parent,
            b.child,
            b.role,
            b.lower,
            b.upper,
        )
        assert np.array_equal(a.T_parent_joint, b.T_parent_joint), a.name
        assert tuple(a.axis) == tuple(b.axis), a.name
    for a in py.links:
        b = data.link(a.name)
        assert a.mass_kg == b.mass_kg and len(a.geoms) == len(b.geoms), a.name
        for ga, gb in zip(a.geoms, b.geoms):
            assert type(ga) is type(gb)
            ma, mb = ga.mesh(), gb.mesh()
            assert np.array_equal(ma.vertices, mb.vertices) and np.array_equal(ma.faces, mb.faces), a.name
    assert data.motors == py.motors
    assert data.preshape_dofs == py.preshape_dofs
    for field in ("finger_names", "approach_depth_m", "self_collision_ignore", "palm_z_m", "tcp_z_m", "hold_rule"):
        assert getattr(data, field) == getattr(py, field), field
    assert data.default_preshapes == py.default_preshapes
    for pre in (*py.default_preshapes, {}):
        assert data.initial_joint_positions(pre) == py.initial_joint_positions(pre)


CASES = [("barrett", obj, g) for obj, g in BARRETT_GRASPS.items()] + [
    ("barrett", "box", BARRETT_IN_AIR),
    ("parallel_jaw", "box", JAW_TOP_PINCH_BOX),
]


@pytest.mark.parametrize("name, obj_name, grasp", CASES, ids=[f"{n}-{o}-{i}" for i, (n, o, _) in enumerate(CASES)])
def test_same_outcomes_as_the_python_built_hand(name, obj_name, grasp):
    obj = physics_object(obj_name)
    py = run_trial(obj, REFERENCES[name](), grasp)
    data = run_trial(obj, get_hand(name), grasp)
    assert data.measure_b == py.measure_b
    assert data.measure_c == pytest.approx(py.measure_c, abs=0.02)
    assert data.contact_links == py.contact_links

"""Pose helpers and the Grasp record."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from sim.geometry import check_rigid, invert, make_pose, pos_quat_to_pose, pose_to_pos_quat
from sim.grasp import Grasp


def test_pos_quat_round_trip_and_sign():
    rng = np.random.default_rng(3)
    for _ in range(20):
        T = make_pose(rng.normal(size=3), Rotation.random(random_state=rng))
        p, q = pose_to_pos_quat(T)
        assert q[0] >= 0 and np.isclose(np.linalg.norm(q), 1)
        np.testing.assert_allclose(pos_quat_to_pose(p, q), T, atol=1e-12)


def test_invert():
    T = make_pose([0.1, -0.2, 0.3], Rotation.from_euler("xyz", [0.3, -1.0, 2.0]))
    np.testing.assert_allclose(invert(T) @ T, np.eye(4), atol=1e-12)


@pytest.mark.parametrize("bad", [np.eye(3), np.full((4, 4), np.nan), np.diag([1, 1, -1, 1.0]), 2 * np.eye(4)])
def test_check_rigid_rejects(bad):
    with pytest.raises(ValueError):
        check_rigid(bad)


def test_grasp_json_round_trip():
    g = Grasp(pose=make_pose([0, 0, 0.1]), joints={"spread": 0.5})
    g2 = Grasp.from_json(g.to_json())
    np.testing.assert_array_equal(g2.pose, g.pose)
    assert g2.joints == {"spread": 0.5}

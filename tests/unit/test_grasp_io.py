"""sim.grasp_io: our JSON grasp file and ACRONYM-style HDF5, round trips and malformed input."""

from __future__ import annotations

import json

import h5py
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from sim.errors import InvalidGrasp
from sim.geometry import make_pose
from sim.grasp import Grasp
from sim.grasp_io import read_acronym, read_grasps, read_json_grasps, write_grasps


def _grasps(n: int, joints: dict) -> list[Grasp]:
    rng = np.random.default_rng(0)
    return [Grasp(make_pose(rng.normal(0, 0.1, 3), Rotation.random(random_state=i)), joints) for i in range(n)]


def test_json_round_trip_is_exact(tmp_path):
    grasps = _grasps(5, {"spread": 0.7})
    path = tmp_path / "g.json"
    write_grasps(path, grasps)
    back = read_grasps(path)
    assert len(back) == 5
    for a, b in zip(grasps, back):
        np.testing.assert_array_equal(a.pose, b.pose)  # repr of floats round-trips exactly
        assert b.joints == {"spread": 0.7}
    assert json.loads(path.read_text())[0].keys() == {"pose", "joints"}


def test_json_single_object_and_missing_joints(tmp_path):
    path = tmp_path / "one.json"
    path.write_text(json.dumps({"pose": np.eye(4).tolist()}))
    (g,) = read_grasps(path)
    assert g.joints == {} and np.array_equal(g.pose, np.eye(4))


@pytest.mark.parametrize(
    "content,fragment",
    [
        ("not json", "cannot read"),
        ('"a string"', "expected a JSON list"),
        ('[{"joints": {}}]', "[0]"),
        ('[{"pose": [[1, 0], [0, 1]]}]', "bad pose"),
        ('[{"pose": [[2,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}]', "bad pose"),
        ('[{"pose": [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]], "joints": {"spread": "wide"}}]', "numbers"),
        ('[{"pose": [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]], "joints": [1]}]', "mapping"),
    ],
)
def test_json_malformed(tmp_path, content, fragment):
    path = tmp_path / "bad.json"
    path.write_text(content)
    with pytest.raises(InvalidGrasp, match=fragment.replace("[", r"\[").replace("]", r"\]")):
        read_json_grasps(path)


def test_missing_file(tmp_path):
    with pytest.raises(InvalidGrasp, match="does not exist"):
        read_grasps(tmp_path / "nope.json")


def test_reads_an_acronym_file_written_with_its_own_layout(tmp_path):
    """A file laid out like NVlabs/acronym's samples, written here with h5py directly (not by our writer)."""
    grasps = _grasps(4, {})
    path = tmp_path / "Mug_abc_0.0003.h5"
    with h5py.File(path, "w") as fh:
        fh["grasps/transforms"] = np.array([g.pose for g in grasps])
        fh["grasps/qualities/flex/object_in_gripper"] = np.array([1, 0, 1, 1], dtype=np.int64)
        fh["grasps/qualities/flex/object_motion_during_closing_linear"] = np.zeros(4)
        fh["gripper/type"] = np.bytes_("panda")
        fh["gripper/configuration"] = np.array([0.04])
        fh["object/file"] = np.bytes_("meshes/Mug/abc.obj")
        fh["object/scale"] = 0.00026825
        fh["object/mass"] = 0.1
    data = read_acronym(path)
    assert data.object_scale == pytest.approx(0.00026825) and data.object_file == "meshes/Mug/abc.obj"
    assert data.gripper_type == "panda" and data.success.tolist() == [1, 0, 1, 1]
    for a, b in zip(grasps, data.grasps):
        np.testing.assert_array_equal(a.pose, b.pose)
        assert b.joints == {"opening": 0.08}  # 0.04 per finger → 80 mm between the pads
    assert [g.pose.tolist() for g in read_grasps(path)] == [g.pose.tolist() for g in grasps]  # found by signature


def test_acronym_round_trip(tmp_path):
    grasps = _grasps(3, {"opening": 0.06})
    path = tmp_path / "out.hdf5"
    write_grasps(path, grasps, object_file="thing.obj", object_scale=0.5, success=[1, 1, 0])
    data = read_acronym(path)
    assert data.object_scale == 0.5 and data.object_file == "thing.obj" and data.success.tolist() == [1, 1, 0]
    with h5py.File(path) as fh:
        assert fh["grasps/transforms"].shape == (3, 4, 4) and fh["grasps/transforms"].dtype == np.float64
        assert fh["gripper/configuration"][()].tolist() == [0.03]
    for a, b in zip(grasps, data.grasps):
        np.testing.assert_array_equal(a.pose, b.pose)
        assert b.joints == {"opening": pytest.approx(0.06)}
    # A JSON-named file with format="acronym" is still found by its signature.
    other = tmp_path / "also.json"
    write_grasps(other, grasps, format="acronym")
    assert len(read_grasps(other)) == 3


def test_acronym_malformed(tmp_path):
    path = tmp_path / "bad.h5"
    with h5py.File(path, "w") as fh:
        fh["grasps/poses"] = np.zeros((2, 4, 4))
    with pytest.raises(InvalidGrasp, match="grasps/transforms"):
        read_grasps(path)
    with h5py.File(path, "w") as fh:
        fh["grasps/transforms"] = np.zeros((2, 3, 4))
    with pytest.raises(InvalidGrasp, match="shape"):
        read_grasps(path)
    with h5py.File(path, "w") as fh:
        fh["grasps/transforms"] = np.array([np.eye(4), 2 * np.eye(4)])
    with pytest.raises(InvalidGrasp, match=r"transforms\[1\]"):
        read_grasps(path)
    with pytest.raises(InvalidGrasp, match="different openings"):
        write_grasps(tmp_path / "x.h5", [Grasp(np.eye(4), {"opening": 0.02}), Grasp(np.eye(4), {"opening": 0.03})])

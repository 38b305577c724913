"""sim.objects: mesh loading, validation defects, mass properties, resting pose, collision geometry and its cache."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from sim import objects
from sim.errors import InvalidMesh, InvalidSettings
from sim.objects import load_mesh, prepare_object
from tests.conftest import make_box, make_cylinder


def _export(mesh: trimesh.Trimesh, file_type: str) -> bytes:
    if file_type == "gltf":
        data = mesh.export(file_type="gltf", embed_buffers=True)["model.gltf"]
    else:
        data = mesh.export(file_type=file_type)
    return data.encode() if isinstance(data, str) else bytes(data)


def _l_shape() -> trimesh.Trimesh:
    """A non-convex L-shaped block (one body), metres."""
    a = trimesh.creation.box(extents=(0.10, 0.03, 0.03))
    b = trimesh.creation.box(extents=(0.03, 0.03, 0.08))
    b.apply_translation((0.035, 0.0, 0.04))
    return trimesh.boolean.union([a, b], engine="manifold")


def _assert_within_bounds(pieces, mesh: trimesh.Trimesh, tol_m: float = 2e-3) -> None:
    """Every piece lies inside the mesh's axis-aligned bounds, within ``tol_m``."""
    for piece in pieces:
        assert np.all(piece.bounds[0] >= mesh.bounds[0] - tol_m) and np.all(piece.bounds[1] <= mesh.bounds[1] + tol_m)


def _defect(**kwargs) -> str:
    with pytest.raises(InvalidMesh) as info:
        load_mesh(**kwargs)
    assert info.value.message
    return info.value.defect


@pytest.mark.parametrize("file_type", ["stl", "obj", "ply", "off", "glb", "gltf", "dae"])
def test_every_format_loads_the_same_box(file_type):
    box = make_box()
    mesh = load_mesh(_export(box, file_type), file_type=file_type)
    assert mesh.is_volume
    assert mesh.volume == pytest.approx(box.volume, rel=1e-6)
    np.testing.assert_allclose(mesh.bounds, box.bounds, atol=1e-6)


def test_load_from_path_uses_the_suffix(tmp_path):
    path = tmp_path / "thing.off"
    path.write_bytes(_export(make_box(), "off"))
    assert load_mesh(path).volume == pytest.approx(make_box().volume, rel=1e-6)
    assert load_mesh(str(path)).volume == pytest.approx(make_box().volume, rel=1e-6)


@pytest.mark.parametrize("units,scale", [("mm", 1e-3), ("cm", 1e-2), ("in", 0.0254)])
def test_units_scale_to_metres(units, scale):
    box_in_units = make_box()
    box_in_units.apply_scale(1.0 / scale)
    mesh = load_mesh(_export(box_in_units, "stl"), file_type="stl", units=units)
    np.testing.assert_allclose(mesh.extents, make_box().extents, rtol=1e-6)


def test_extra_scale_multiplies_after_units():
    box = make_box()
    box.apply_scale(1000.0 / 0.5)  # millimetres, and half the raw size of what is wanted
    mesh = load_mesh(_export(box, "stl"), file_type="stl", units="mm", scale=0.5)
    np.testing.assert_allclose(mesh.extents, make_box().extents, rtol=1e-6)
    assert _defect(source=_export(box, "stl"), file_type="stl", scale=0.0) == "bad-units"


def test_bad_units_and_unknown_type_and_missing_file(tmp_path):
    data = _export(make_box(), "stl")
    assert _defect(source=data, file_type="stl", units="furlong") == "bad-units"
    assert _defect(source=data, file_type="step") == "unreadable"
    assert _defect(source=data) == "unreadable"  # bytes without a file type
    assert _defect(source=tmp_path / "missing.stl") == "unreadable"


def test_empty_inputs():
    assert _defect(source=b"solid nothing\nendsolid nothing\n", file_type="stl") == "empty"
    assert _defect(source=b"\x00" * 40, file_type="stl") == "empty"  # truncated binary STL
    cloud = trimesh.PointCloud(np.random.default_rng(0).random((20, 3)) * 0.1)
    assert _defect(source=cloud.export(file_type="ply"), file_type="ply") == "empty"


def test_non_finite_is_caught_before_processing_drops_faces():
    box = make_box()
    v = box.vertices.copy()
    v[0, 0] = np.nan
    bad = trimesh.Trimesh(v, box.faces, process=False)
    for file_type in ("obj", "ply", "stl"):
        assert _defect(source=_export(bad, file_type), file_type=file_type) == "non-finite"


def test_open_mesh_with_a_big_hole_is_not_a_volume():
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=0.05)
    keep = sphere.triangles_center[:, 2] < 0.03  # cut off a cap: a hole fill_holes cannot close
    open_mesh = trimesh.Trimesh(sphere.vertices, sphere.faces[keep])
    assert _defect(source=_export(open_mesh, "ply"), file_type="ply") == "not-a-volume"


def test_flat_plane_is_not_a_volume():
    plane = trimesh.Trimesh([[0, 0, 0], [0.1, 0, 0], [0.1, 0.1, 0], [0, 0.1, 0]], [[0, 1, 2], [0, 2, 3]])
    assert _defect(source=_export(plane, "obj"), file_type="obj") == "not-a-volume"


def test_repairable_defects_are_repaired():
    box = make_box()
    one_missing = trimesh.Trimesh(box.vertices, box.faces[1:], process=False)
    mesh = load_mesh(_export(one_missing, "ply"), file_type="ply")
    assert mesh.is_volume and mesh.volume == pytest.approx(box.volume, rel=1e-6)
    inverted = trimesh.Trimesh(box.vertices, box.faces[:, ::-1], process=False)
    mesh = load_mesh(_export(inverted, "ply"), file_type="ply")
    assert mesh.is_volume and mesh.volume == pytest.approx(box.volume, rel=1e-6)


def test_several_bodies_rejected_unless_allowed():
    a, b = make_box(), make_box()
    b.apply_translation((0.2, 0, 0))
    data = _export(trimesh.util.concatenate([a, b]), "stl")
    assert _defect(source=data, file_type="stl") == "several-bodies"
    mesh = load_mesh(data, file_type="stl", allow_multiple_bodies=True)
    assert mesh.body_count == 2


def test_absurd_sizes_and_face_count():
    data = _export(make_box(), "stl")
    assert _defect(source=data, file_type="stl", units="mm") == "absurd-size"  # a 0.14 mm box
    huge = make_box()
    huge.apply_scale(20.0)
    assert _defect(source=_export(huge, "stl"), file_type="stl") == "absurd-size"  # 2.8 m
    assert _defect(source=data, file_type="stl", max_faces=10) == "too-many-faces"


def test_mass_properties_match_closed_forms():
    a, b, c = 0.05, 0.09, 0.14
    box = prepare_object(make_box((a, b, c)), mass_kg=0.175)
    m = 0.175
    expected = m / 12 * np.array([b * b + c * c, a * a + c * c, a * a + b * b])
    np.testing.assert_allclose(np.diag(box.inertia), expected, rtol=1e-9)
    np.testing.assert_allclose(box.com, 0, atol=1e-12)
    r, h, m = 0.0365, 0.2, 0.595
    cyl = prepare_object(make_cylinder(r, h), mass_kg=m)
    # A 48-sided prism: within 0.5 % of the true cylinder.
    np.testing.assert_allclose(np.diag(cyl.inertia), [m * (3 * r * r + h * h) / 12] * 2 + [m * r * r / 2], rtol=5e-3)
    assert np.allclose(cyl.inertia, cyl.inertia.T)
    assert box.mu_hand == 0.5 and box.mu_table == 0.3  # seed Table II


def test_rest_as_is_lowers_onto_the_table_and_keeps_orientation():
    mesh = make_cylinder()
    mesh.apply_translation((0.3, -0.2, 0.5))
    obj = prepare_object(mesh, mass_kg=0.595)
    np.testing.assert_allclose(obj.T_world_obj[:3, :3], np.eye(3))
    world = trimesh.transform_points(mesh.vertices, obj.T_world_obj)
    assert world[:, 2].min() == pytest.approx(0.0, abs=1e-12)
    com_w = obj.T_world_obj[:3, :3] @ obj.com + obj.T_world_obj[:3, 3]
    np.testing.assert_allclose(com_w[:2], 0.0, atol=1e-12)
    grasp_pose = np.eye(4)
    grasp_pose[:3, 3] = (0.3, -0.2, 0.6)
    np.testing.assert_allclose(obj.T_world_hand(grasp_pose)[:3, 3], [0, 0, 0.2], atol=1e-9)


def test_rest_stable_lays_a_standing_box_on_its_largest_face():
    box = make_box((0.05, 0.09, 0.14))  # standing on its smallest face (0.05 × 0.09)
    obj = prepare_object(box, mass_kg=0.175, rest="stable")
    world = trimesh.transform_points(box.vertices, obj.T_world_obj)
    assert world[:, 2].min() == pytest.approx(0.0, abs=1e-9)
    assert world[:, 2].max() == pytest.approx(0.05, abs=1e-9)  # now lying on the 0.09 × 0.14 face
    R = obj.T_world_obj[:3, :3]
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-9)
    assert np.linalg.det(R) == pytest.approx(1.0)


def test_bad_parameters():
    with pytest.raises(InvalidSettings):
        prepare_object(make_box(), mass_kg=0.0)
    with pytest.raises(InvalidSettings):
        prepare_object(make_box(), mass_kg=0.1, mu_hand=-0.1)
    with pytest.raises(InvalidSettings):
        prepare_object(make_box(), mass_kg=0.1, rest="upside-down")


def test_sha256_is_canonical():
    a = prepare_object(load_mesh(_export(make_box(), "stl"), file_type="stl"), mass_kg=0.1)
    b = prepare_object(load_mesh(_export(make_box(), "ply"), file_type="ply"), mass_kg=0.2)
    c = prepare_object(make_box((0.05, 0.09, 0.15)), mass_kg=0.1)
    assert a.sha256 == prepare_object(load_mesh(_export(make_box(), "stl"), file_type="stl"), mass_kg=0.1).sha256
    assert len(a.sha256) == 64 and a.sha256 != c.sha256
    assert b.mass_kg == 0.2


def test_convex_mesh_is_its_own_collision_piece():
    box = make_box()
    obj = prepare_object(box, mass_kg=0.175)
    assert obj.is_convex and obj.collision_pieces == (box,)


def test_non_convex_mesh_is_decomposed_once_and_cached_on_disk(tmp_path, monkeypatch):
    mesh = _l_shape()
    objects._DECOMPOSITION_MEMO.clear()
    obj = prepare_object(mesh, mass_kg=0.1, cache_dir=tmp_path)
    assert not obj.is_convex and len(obj.collision_pieces) >= 2
    for piece in obj.collision_pieces:
        assert piece.is_convex or trimesh.convex.is_convex(piece.convex_hull)
    _assert_within_bounds(obj.collision_pieces, mesh)
    assert len(list(tmp_path.glob("coacd-*.npz"))) == 1

    # A new process (empty memo) must read the disk cache, never run CoACD again.
    import coacd

    objects._DECOMPOSITION_MEMO.clear()
    monkeypatch.setattr(coacd, "run_coacd", lambda *a, **k: pytest.fail("CoACD ran despite a cached decomposition"))
    again = prepare_object(mesh, mass_kg=0.1, cache_dir=tmp_path)
    assert len(again.collision_pieces) == len(obj.collision_pieces)
    for p, q in zip(obj.collision_pieces, again.collision_pieces):
        np.testing.assert_array_equal(p.vertices, q.vertices)
        np.testing.assert_array_equal(p.faces, q.faces)
    objects._DECOMPOSITION_MEMO.clear()


def test_garbage_and_external_references_are_unreadable_not_followed(tmp_path):
    assert _defect(source=b"glTF\x02\x00\x00\x00garbage", file_type="glb") in ("unreadable", "empty")
    # A .gltf whose buffer lives in a side file: with no resolver it is never opened, even if it exists.
    parts = make_box().export(file_type="gltf")
    for name, blob in parts.items():
        (tmp_path / name).write_bytes(blob if isinstance(blob, bytes) else blob.encode())
    assert _defect(source=tmp_path / "model.gltf") in ("unreadable", "empty")
    # An OBJ naming a material library that is not there still loads its geometry (nothing is resolved).
    obj_text = _export(make_box(), "obj").decode()
    mesh = load_mesh(("mtllib missing_materials.mtl\n" + obj_text).encode(), file_type="obj")
    assert mesh.is_volume


def test_canonical_bytes_round_trip_bit_for_bit():
    from scipy.spatial.transform import Rotation

    from sim.objects import canonical_mesh_bytes, mesh_sha256

    raw = trimesh.creation.icosphere(subdivisions=2, radius=0.0437)
    raw.apply_transform(
        trimesh.transformations.compose_matrix(
            angles=Rotation.random(random_state=3).as_euler("xyz"), translate=[0.0123, -0.0456, 0.0789]
        )
    )
    mesh = objects.validate_mesh(raw.vertices, raw.faces)  # full float64 coordinates, no text round trip
    again = load_mesh(canonical_mesh_bytes(mesh), file_type="off")
    np.testing.assert_array_equal(again.vertices, mesh.vertices)
    np.testing.assert_array_equal(again.faces, mesh.faces)
    assert mesh_sha256(again) == mesh_sha256(mesh)
    # trimesh's own exports do not (float32 PLY, 10-digit OFF): the test mesh really needs all 17 digits.
    assert mesh_sha256(load_mesh(_export(mesh, "ply"), file_type="ply")) != mesh_sha256(mesh)
    assert mesh_sha256(load_mesh(_export(mesh, "off"), file_type="off")) != mesh_sha256(mesh)


def test_a_large_mesh_is_decomposed_with_the_smaller_tree_search(tmp_path, monkeypatch):
    """Above LARGE_MESH_FACES faces CoACD gets COACD_LARGE_MESH_PARAMS (a scan's decomposition in about a minute, not
    several); smaller meshes keep COACD_PARAMS; the cache keys of the two differ."""
    import coacd

    small = _l_shape()
    large = small.copy()
    while len(large.faces) <= objects.LARGE_MESH_FACES:
        large = large.subdivide()  # the same L, more (coplanar) triangles
    assert len(small.faces) <= objects.LARGE_MESH_FACES < len(large.faces)
    real, seen = coacd.run_coacd, []

    def spy(mesh, **params):
        seen.append(params)
        return real(mesh, **params)

    monkeypatch.setattr(coacd, "run_coacd", spy)
    objects._DECOMPOSITION_MEMO.clear()
    for mesh in (small, large):
        obj = prepare_object(mesh, mass_kg=0.1, cache_dir=tmp_path)
        assert len(obj.collision_pieces) >= 2
        _assert_within_bounds(obj.collision_pieces, mesh)
    assert seen == [objects.COACD_PARAMS, objects.COACD_LARGE_MESH_PARAMS]
    assert seen[1]["mcts_iterations"] < seen[0]["mcts_iterations"]
    # The same mesh decomposed with the other parameter set is a different cache entry, never a stale hit.
    sha = objects.mesh_sha256(small)
    assert objects._decomposition_key(sha, objects.COACD_PARAMS) != objects._decomposition_key(
        sha, objects.COACD_LARGE_MESH_PARAMS
    )
    assert len(list(tmp_path.glob("coacd-*.npz"))) == 2
    objects._DECOMPOSITION_MEMO.clear()

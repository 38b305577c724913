"""Meshes made of pieces (sim.objects): seams merged by position, touching/overlapping pieces one rigid body with
the union's mass properties, pieces apart refused with an error naming --allow-multiple-bodies — for the library,
the CLI (`trial`) and the API (`POST /v1/objects`). Every mesh is generated here (trimesh / CoACD)."""

from __future__ import annotations

import io
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh

from sim.errors import InvalidMesh
from sim.objects import BODY_GAP_TOL_M, PIECES_KEY, load_mesh, prepare_object

ROOT = Path(__file__).resolve().parents[2]


def _obj_text(parts: list[trimesh.Trimesh], uv_seams: bool = False) -> bytes:
    """An OBJ file with one ``o`` group per part (like V-HACD / CoACD output); optionally with texture coordinates
    that split every vertex per face corner (UV seams), so the loader duplicates vertices."""
    lines, offset = [], 0
    for k, p in enumerate(parts):
        lines.append(f"o convex_{k}")
        lines += [f"v {x:.9f} {y:.9f} {z:.9f}" for x, y, z in p.vertices]
        if uv_seams:
            lines += [
                f"vt {(3 * i + c) % 7 / 7:.3f} {(3 * i + c) % 5 / 5:.3f}" for i in range(len(p.faces)) for c in range(3)
            ]
            lines += [
                f"f {a + 1 + offset}/{3 * i + 1} {b + 1 + offset}/{3 * i + 2} {c + 1 + offset}/{3 * i + 3}"
                for i, (a, b, c) in enumerate(p.faces)
            ]
        else:
            lines += [f"f {a + 1 + offset} {b + 1 + offset} {c + 1 + offset}" for a, b, c in p.faces]
        offset += len(p.vertices)
    return ("\n".join(lines) + "\n").encode()


def _stl(mesh: trimesh.Trimesh) -> bytes:
    buf = io.BytesIO()
    mesh.export(buf, file_type="stl")
    return buf.getvalue()


def _hammer_pieces() -> list[trimesh.Trimesh]:
    """A hammer as overlapping convex pieces (like the YCB hammer's collision_vhacd.obj): a handle and a head."""
    handle = trimesh.creation.cylinder(radius=0.012, height=0.25, sections=24)
    head = trimesh.creation.box((0.10, 0.03, 0.03))
    head.apply_translation([0.0, 0.0, 0.12])
    return [handle, head]


@pytest.fixture(scope="module")
def l_decomposition() -> tuple[trimesh.Trimesh, list[trimesh.Trimesh]]:
    """An L-shaped bar and its CoACD convex decomposition (pieces share the cut planes)."""
    import coacd

    a = trimesh.creation.box((0.12, 0.03, 0.03))
    b = trimesh.creation.box((0.03, 0.12, 0.03))
    b.apply_translation([0.045, 0.045, 0.0])
    shape = trimesh.boolean.union([a, b], engine="manifold")
    coacd.set_log_level("error")
    parts = coacd.run_coacd(
        coacd.Mesh(shape.vertices, shape.faces),
        threshold=0.05,
        max_convex_hull=8,
        resolution=2000,
        mcts_iterations=60,
        seed=0,
    )
    pieces = [trimesh.Trimesh(np.asarray(v), np.asarray(f)) for v, f in parts]
    assert len(pieces) >= 2
    return shape, pieces


def test_seam_split_mesh_is_one_body() -> None:
    """UV seams (every corner its own vertex) and 0.2 µm of round-off between copies of a vertex: one body."""
    sphere = trimesh.creation.icosphere(subdivisions=2, radius=0.04)
    jittered = sphere.copy()
    jittered.vertices = jittered.vertices + np.random.default_rng(0).uniform(-2e-7, 2e-7, jittered.vertices.shape)
    for data in (_obj_text([sphere], uv_seams=True), _obj_text([jittered], uv_seams=True)):
        mesh = load_mesh(data, file_type="obj")
        assert mesh.body_count == 1 and mesh.is_volume
        assert mesh.volume == pytest.approx(sphere.volume, rel=1e-4)
        assert len(mesh.vertices) == len(sphere.vertices)


@pytest.mark.parametrize("file_type", ["obj", "ply"])
def test_generated_decomposition_is_one_body_with_the_union_mass(l_decomposition, file_type: str) -> None:
    """Indexed formats keep each piece's vertices apart, so each piece is checked as the closed hull it is."""
    shape, pieces = l_decomposition
    data = _obj_text(pieces) if file_type == "obj" else trimesh.util.concatenate(pieces).export(file_type="ply")
    mesh = load_mesh(data, file_type=file_type)
    assert mesh.volume == pytest.approx(shape.volume, rel=0.01)
    obj = prepare_object(mesh, mass_kg=0.2)
    np.testing.assert_allclose(obj.com, shape.center_mass, atol=2e-4)
    expected_inertia = np.asarray(shape.moment_inertia) * 0.2 / shape.mass
    np.testing.assert_allclose(obj.inertia, expected_inertia, atol=0.02 * np.abs(expected_inertia).max())
    # the convex pieces are the collision geometry: no second decomposition
    assert len(obj.collision_pieces) == len(pieces) and len(mesh.metadata[PIECES_KEY]) == len(pieces)


def test_cubes_glued_face_to_face_in_stl_are_one_body() -> None:
    """STL has no vertex indices: two cubes sharing a face (the same two triangles, opposite orientations) merge
    into non-manifold edges; the shared faces are inside the object and are dropped."""
    a = trimesh.creation.box((0.03, 0.03, 0.03))
    b = a.copy()
    b.apply_transform(np.diag([-1.0, 1.0, 1.0, 1.0]))  # mirrored: its shared face has the same two triangles
    b.apply_translation([0.03, 0.0, 0.0])
    mesh = load_mesh(_stl(trimesh.util.concatenate([a, b])), file_type="stl")
    assert mesh.body_count == 1 and mesh.volume == pytest.approx(2 * 0.03**3, rel=1e-6)


def test_overlapping_pieces_count_their_overlap_once() -> None:
    pieces = _hammer_pieces()
    union = trimesh.boolean.union(pieces, engine="manifold")
    for data, kind in ((_obj_text(pieces), "obj"), (_stl(trimesh.util.concatenate(pieces)), "stl")):
        mesh = load_mesh(data, file_type=kind)
        assert mesh.volume == pytest.approx(union.volume, rel=1e-3)
        assert mesh.volume < sum(p.volume for p in pieces) * 0.99  # the head/handle overlap is not counted twice


def test_pieces_apart_are_refused_naming_the_option() -> None:
    handle, head = _hammer_pieces()
    head.apply_translation([0.0, 0.0, 0.05])  # the head now floats 20 mm above the handle
    gap = head.bounds[0][2] - handle.bounds[1][2]
    assert gap > BODY_GAP_TOL_M
    data = _stl(trimesh.util.concatenate([handle, head]))
    with pytest.raises(InvalidMesh) as err:
        load_mesh(data, file_type="stl")
    assert err.value.defect == "several-bodies"
    assert "--allow-multiple-bodies" in err.value.message and "allow_multiple_bodies" in err.value.message
    assert f"{gap * 1e3:.3g} mm apart" in err.value.message
    mesh = load_mesh(data, file_type="stl", allow_multiple_bodies=True)
    assert mesh.body_count == 2 and mesh.volume == pytest.approx(handle.volume + head.volume, rel=1e-3)
    # a gap below the tolerance is contact
    head.apply_translation([0.0, 0.0, -gap + 0.2 * BODY_GAP_TOL_M])
    assert load_mesh(_stl(trimesh.util.concatenate([handle, head])), file_type="stl").volume > 0


def test_cli_names_the_option(tmp_path: Path) -> None:
    handle, head = _hammer_pieces()
    head.apply_translation([0.0, 0.0, 0.05])
    mesh_path = tmp_path / "apart.stl"
    mesh_path.write_bytes(_stl(trimesh.util.concatenate([handle, head])))
    grasp = tmp_path / "g.json"
    grasp.write_text('{"pose": [[1,0,0,0],[0,1,0,0],[0,0,1,0.3],[0,0,0,1]], "joints": {}}')
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "service",
            "trial",
            str(mesh_path),
            "--mass",
            "0.3",
            "--hand",
            "barrett",
            "--grasp",
            str(grasp),
            "--cache-dir",
            str(tmp_path / "cache"),
        ],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
    )
    assert out.returncode == 2
    assert "several-bodies" in out.stderr and "--allow-multiple-bodies" in out.stderr


def test_api_accepts_touching_pieces_and_the_option(tmp_path: Path) -> None:
    from fastapi.testclient import TestClient

    from service.app import create_app
    from worker.settings import Settings

    settings = Settings(
        database_url=f"sqlite:///{tmp_path}/api.db",
        redis_url=None,
        data_dir=tmp_path / "data",
        cache_dir=tmp_path / "cache",
    )
    pieces = _hammer_pieces()
    apart = [p.copy() for p in pieces]
    apart[1].apply_translation([0.0, 0.0, 0.05])
    with TestClient(create_app(settings, dashboard=False)) as client:

        def upload(data: bytes, **extra: str):
            return client.post(
                "/v1/objects", files={"file": ("hammer.obj", data)}, data={"units": "m", "mass_kg": "0.3", **extra}
            )

        r = upload(_obj_text(pieces))
        assert r.status_code == 201, r.text
        r = upload(_obj_text(apart))
        assert r.status_code == 422 and r.json()["defect"] == "several-bodies"
        assert "allow_multiple_bodies" in r.json()["detail"]
        r = upload(_obj_text(apart), allow_multiple_bodies="true")
        assert r.status_code == 201, r.text

"""sim.visual_meshes: the hand drawn for people is its visual meshes decimated to a face budget per link, close to
the published meshes, computed once per process and host, with collision geometry where a link has no visuals; the
render step's GLB (what the dashboard's 3-D view loads) carries exactly that geometry."""

from __future__ import annotations

import io
from dataclasses import replace

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from sim import visual_meshes
from sim.hands import get_hand
from sim.visual_meshes import DRAWING_FACE_BUDGET, decimate, link_drawing_meshes

#: Sampled surface distance between a decimated link and its published mesh, both ways (m): the 99th percentile and
#: the largest. Measured at the 3000-face budget (benchmarks/results/visual_meshes.json): Barrett palm 1.1 mm / 6.7 mm,
#: Robotiq base 0.74 mm / 1.3 mm, every other link ≤ 0.01 mm.
P99_TOL_M = 0.002
MAX_TOL_M = 0.010
BBOX_TOL_M = 0.001  # largest bounding-box corner difference


@pytest.fixture(autouse=True)
def _empty_memory_cache():
    visual_meshes.clear_memory_cache()
    yield
    visual_meshes.clear_memory_cache()


def _surface_distances(a: trimesh.Trimesh, b: trimesh.Trimesh, n: int = 3000) -> np.ndarray:
    p, _ = trimesh.sample.sample_surface(a, n, seed=0)
    q, _ = trimesh.sample.sample_surface(b, n, seed=1)
    return np.concatenate([trimesh.proximity.closest_point(b, p)[1], trimesh.proximity.closest_point(a, q)[1]])


def _full_visual(link) -> trimesh.Trimesh:
    parts = [g.mesh() for g in link.visuals]
    return trimesh.util.concatenate(parts) if len(parts) > 1 else parts[0]


def test_decimating_a_sphere_keeps_it_on_the_sphere():
    """Known answer: a 20480-face icosphere of radius 5 cm decimated to 1000 faces keeps every vertex within 0.5 mm
    of the sphere and its faces within 2 mm (the chord sag of ~1000 faces on r = 5 cm is ~1 mm)."""
    sphere = trimesh.creation.icosphere(subdivisions=5, radius=0.05)
    small = decimate(sphere, 1000)
    assert small is not None and 0 < len(small.faces) <= 1000
    assert np.abs(np.linalg.norm(small.vertices, axis=1) - 0.05).max() < 5e-4
    d = _surface_distances(sphere, small)
    assert d.max() < 0.002
    assert decimate(small, 5000) is not None and len(decimate(small, 5000).faces) == len(small.faces)


@pytest.mark.parametrize("hand_name", ["barrett", "robotiq_2f85"])
def test_built_in_hands_respect_the_budget_and_stay_close(hand_name, tmp_path):
    hand = get_hand(hand_name)
    drawing = link_drawing_meshes(hand, cache_dir=tmp_path)
    assert list(drawing) == [link.name for link in hand.links]
    decimated = 0
    for link in hand.links:
        dm = drawing[link.name]
        full = _full_visual(link)
        assert dm.source == "visual" and len(dm.faces) <= DRAWING_FACE_BUDGET, link.name
        small = dm.posed(np.eye(4))
        if len(full.faces) <= DRAWING_FACE_BUDGET:
            assert len(small.faces) == len(full.faces), link.name  # already small: drawn as published
            continue
        decimated += 1
        assert np.abs(small.bounds - full.bounds).max() < BBOX_TOL_M, link.name
        d = _surface_distances(full, small)
        assert np.percentile(d, 99) < P99_TOL_M and d.max() < MAX_TOL_M, (link.name, d.max())
    assert decimated >= 1  # both hands have a palm heavier than the budget
    assert sum(len(dm.faces) for dm in drawing.values()) < sum(len(_full_visual(k).faces) for k in hand.links)


def test_decimated_once_then_read_from_memory_then_from_disk(tmp_path, monkeypatch):
    hand = get_hand("barrett")
    first = link_drawing_meshes(hand, cache_dir=tmp_path)
    assert len(list(tmp_path.glob("*.npz"))) == len(hand.links)

    def no_decimation(*args, **kwargs):
        raise AssertionError("decimated again")

    monkeypatch.setattr(visual_meshes, "decimate", no_decimation)
    second = link_drawing_meshes(hand, cache_dir=tmp_path)
    assert all(second[name] is first[name] for name in first)  # the same objects: this process's cache
    visual_meshes.clear_memory_cache()  # a new process: the disk cache answers
    third = link_drawing_meshes(hand, cache_dir=tmp_path)
    for name in first:
        assert third[name] is not first[name]
        np.testing.assert_array_equal(third[name].vertices, first[name].vertices)
        np.testing.assert_array_equal(third[name].faces, first[name].faces)
    with pytest.raises(ValueError):
        third["palm"].vertices[0, 0] = 1.0  # shared between callers: read-only


def test_links_without_visuals_are_drawn_with_their_collision_geometry(tmp_path):
    jaw = get_hand("parallel_jaw")  # its URDF has no <visual> elements
    drawing = link_drawing_meshes(jaw, cache_dir=tmp_path)
    for link in jaw.links:
        assert not link.visuals and drawing[link.name].source == "collision"
        parts = [g.mesh() for g in link.geoms]
        assert len(drawing[link.name].faces) == sum(len(p.faces) for p in parts)

    barrett = get_hand("barrett")
    palm = barrett.link("palm")
    mixed = replace(barrett, links=(replace(palm, visuals=()), *barrett.links[1:]))
    drawing = link_drawing_meshes(mixed, cache_dir=tmp_path)
    assert drawing["palm"].source == "collision"
    assert len(drawing["palm"].faces) == sum(len(g.mesh().faces) for g in palm.geoms)
    assert drawing["f1_distal"].source == "visual"


def test_visuals_that_cannot_reach_the_budget_fall_back_to_collision(tmp_path):
    hand = get_hand("barrett")
    drawing = link_drawing_meshes(hand, max_faces=2, cache_dir=tmp_path)
    assert {dm.source for dm in drawing.values()} == {"collision"}


def test_the_render_steps_glb_draws_the_decimated_visual_meshes(tmp_path):
    """The GLB of a Barrett grasp (what the render step writes and the dashboard's 3-D view loads) holds, per link
    and hand, the decimated visual mesh — more faces than the hull, posed where the kinematic scene puts the link."""
    from sim.engine import KinematicScene
    from sim.geometry import make_pose
    from sim.grasp import Grasp
    from sim.objects import prepare_object
    from sim.visual import grasp_artefacts

    obj = prepare_object(trimesh.creation.box(extents=(0.05, 0.09, 0.14)), mass_kg=0.2)
    hand = get_hand("barrett")
    pre = make_pose([0.12, 0.0, 0.0], Rotation.from_euler("y", -90, degrees=True))
    final = make_pose([0.09, 0.0, 0.01], Rotation.from_euler("y", -90, degrees=True))
    art = grasp_artefacts(obj, hand, Grasp(pose=pre, joints={}), final_T_obj_hand=final, final_joints={})
    glb = trimesh.load(io.BytesIO(art.glb), file_type="glb")

    drawing = link_drawing_meshes(hand)
    ks = KinematicScene(obj, hand)
    ks.set_hand(pre, {})
    hulls = dict(ks.link_meshes())
    poses = ks.link_poses()
    for name, dm in drawing.items():
        for prefix in ("pregrasp", "final"):
            T, geom = glb.graph[f"{prefix}__{name}"]
            assert len(glb.geometry[geom].faces) == len(dm.faces) > len(hulls[name].faces), name
        T, geom = glb.graph[f"pregrasp__{name}"]
        got = trimesh.transform_points(glb.geometry[geom].vertices, T)
        want = trimesh.transform_points(dm.vertices, obj.T_world_obj @ poses[name])
        assert np.allclose(np.sort(got, axis=0), np.sort(want, axis=0), atol=1e-5), name
    hand_faces = sum(len(glb.geometry[glb.graph[n][1]].faces) for n in glb.graph.nodes_geometry if "__" in n)
    assert hand_faces == 2 * sum(len(dm.faces) for dm in drawing.values())

    collision = grasp_artefacts(
        obj, hand, Grasp(pose=pre, joints={}), final_T_obj_hand=final, final_joints={}, hand_geometry="collision"
    )
    glb_c = trimesh.load(io.BytesIO(collision.glb), file_type="glb")
    hull_faces = sum(len(glb_c.geometry[glb_c.graph[n][1]].faces) for n in glb_c.graph.nodes_geometry if "__" in n)
    assert hull_faces == 2 * sum(len(m.faces) for m in hulls.values()) < hand_faces


def test_hands_check_pictures_draw_the_decimated_meshes():
    """``graspset hands check`` draws :func:`sim.visual.hand_png`, i.e. :func:`hand_scene`: one node per link with
    the decimated visual mesh."""
    from PIL import Image

    from sim.visual import hand_png, hand_scene

    hand = get_hand("robotiq_2f85")
    q = hand.initial_joint_positions({})
    scene = hand_scene(hand, q)
    drawing = link_drawing_meshes(hand)
    assert {n: len(scene.geometry[scene.graph[n][1]].faces) for n in scene.graph.nodes_geometry} == {
        n: len(dm.faces) for n, dm in drawing.items()
    }
    assert sum(len(dm.faces) for dm in drawing.values()) < sum(len(_full_visual(k).faces) for k in hand.links)
    png = hand_png(hand, q, size_px=120)
    img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=int)
    assert img.shape == (120, 120, 3) and np.mean(np.any(img < 240, axis=2)) > 0.05

"""sim.visual and the dashboard's SVG charts: the GLB holds the object, the table and every hand link (its decimated
visual mesh) at the pre-grasp and final poses (checked against the kinematic scene), the PNG is a real picture, the
SVGs count right.
Needs dartpy (the hand geometry comes from sim.engine.KinematicScene); no services."""

from __future__ import annotations

import io
import re

import numpy as np
import pytest
import trimesh
from PIL import Image
from scipy.spatial.transform import Rotation

from service.dashboard.svg import FunnelStage, ScatterPoint, funnel_svg, scatter_svg
from sim.geometry import make_pose
from sim.grasp import Grasp
from sim.visual import grasp_artefacts, grasp_scene, render_thumbnail, scene_to_glb
from sim.visual_meshes import link_drawing_meshes, posed_link_meshes
from tests.conftest import make_box


def _nonwhite_fraction(png: bytes) -> float:
    img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=int)
    return float(np.mean(np.any(img < 240, axis=2)))


def test_plain_scene_png_and_glb():
    box = make_box()
    T = make_pose([0, 0, 0.07])
    finger = trimesh.creation.box(extents=(0.02, 0.02, 0.08))
    finger.apply_translation([0.0, 0.06, 0.05])
    scene = grasp_scene(box, [("f1", finger)], [("f1", finger.copy())], T_world_obj=T)
    png = render_thumbnail(scene, size_px=120)
    img = Image.open(io.BytesIO(png))
    assert img.format == "PNG" and img.size == (120, 120)
    assert 0.05 < _nonwhite_fraction(png) < 0.95
    back = trimesh.load(io.BytesIO(scene_to_glb(scene)), file_type="glb")
    assert sorted(back.graph.nodes_geometry) == ["final__f1", "object", "pregrasp__f1", "table"]
    # The object sits on the table: world z from 0 to its height, 0.14 m.
    obj_world = back.dump(concatenate=False)
    zs = {m.metadata.get("name", ""): m.bounds[:, 2] for m in obj_world}
    assert any(np.allclose(b, [0.0, 0.14], atol=1e-6) for b in zs.values())


def test_grasp_artefacts_match_kinematic_scene():
    pytest.importorskip("dartpy")
    from sim.engine import KinematicScene
    from sim.hands import get_hand
    from sim.objects import prepare_object

    obj = prepare_object(make_box(), mass_kg=0.2)
    hand = get_hand("barrett")
    pre = make_pose([0.12, 0.0, 0.0], Rotation.from_euler("y", -90, degrees=True))
    final = make_pose([0.09, 0.0, 0.01], Rotation.from_euler("y", -90, degrees=True))
    art = grasp_artefacts(obj, hand, Grasp(pose=pre, joints={}), final_T_obj_hand=final, final_joints={})
    assert Image.open(io.BytesIO(art.png)).size == (200, 200) and _nonwhite_fraction(art.png) > 0.05

    glb = trimesh.load(io.BytesIO(art.glb), file_type="glb")
    names = set(glb.graph.nodes_geometry)
    ks = KinematicScene(obj, hand)
    ks.set_hand(pre, {})
    # The hand is drawn with its decimated visual meshes (sim.visual_meshes), posed by the kinematic scene.
    links = dict(posed_link_meshes(link_drawing_meshes(hand), ks.link_poses()))
    assert {f"pregrasp__{n}" for n in links} | {f"final__{n}" for n in links} | {"object", "table"} == names
    # Every pre-grasp link lands where the kinematic scene puts it, moved into the world by T_world_obj.
    for name, mesh in links.items():
        T, geom = glb.graph[f"pregrasp__{name}"]
        got = trimesh.transform_points(glb.geometry[geom].vertices, T)
        want = trimesh.transform_points(mesh.vertices, obj.T_world_obj)
        assert np.allclose(np.sort(got, axis=0), np.sort(want, axis=0), atol=1e-5), name
    # The final hand is 3 cm closer along the approach (−X of the object) and 1 cm higher than the pre-grasp one.
    Tp, gp = glb.graph["pregrasp__palm"]
    Tf, gf = glb.graph["final__palm"]
    cp = trimesh.transform_points(glb.geometry[gp].vertices, Tp).mean(axis=0)
    cf = trimesh.transform_points(glb.geometry[gf].vertices, Tf).mean(axis=0)
    assert np.allclose(cf - cp, [-0.03, 0.0, 0.01], atol=1e-6)


def test_scatter_and_funnel_svg():
    pts = [
        ScatterPoint(i, i / 10, 1 - i / 10, stopped_early=("nominal" if i < 3 else None), rank=(1 if i == 9 else None))
        for i in range(10)
    ]
    svg = scatter_svg(pts)
    assert svg.startswith("<svg") and svg.endswith("</svg>")
    assert len(re.findall(r'<circle class="pt', svg)) == 10
    sel = re.search(r'class="pt selected"[^>]*cx="([\d.]+)" cy="([\d.]+)"', svg)
    # rank 1 at DbU 0.9, DcU 0.1: right and low in the plot area (x from 48 to 408, y from 12 to 338).
    assert float(sel.group(1)) == pytest.approx(48 + 0.9 * 360, abs=0.2)
    assert float(sel.group(2)) == pytest.approx(12 + 0.9 * 326, abs=0.2)
    f = funnel_svg([FunnelStage("planned", 100), FunnelStage("b", 50), FunnelStage("c", 10)], note="saved 80 %")
    widths = [float(w) for w in re.findall(r'<rect x="[\d.]+" y="\d+" width="([\d.]+)"', f)]
    assert widths[0] == pytest.approx(404) and widths[1] == pytest.approx(202) and widths[2] == pytest.approx(40.4)
    assert "saved 80 %" in f


def _store_grasp_set(db, model, box, grasps, records=None) -> str:
    """A succeeded job on the ``box`` object (0.2 kg) and the Barrett hand whose grasp set ranks ``grasps`` in order
    (with ``records`` as their stored grasp records, if given); returns the job id."""
    from db.models import Candidate, CandidateStatus, GraspSet, GraspSetMember, Hand, Job, JobStatus, Object

    with db.write() as s:
        obj = Object(sha256=model.sha256, name="box", mesh_bytes=box.export(file_type="ply"), mass_kg=0.2)
        h = s.query(Hand).filter_by(name="barrett").first() or Hand(name="barrett")
        s.add_all([obj, h])
        s.flush()
        job = Job(object_id=obj.id, hand_id=h.id, status=JobStatus.succeeded, settings={})
        s.add(job)
        s.flush()
        gs = GraspSet(job_id=job.id, object_id=obj.id, hand_id=h.id, rule={"rule": "DcU"}, n_members=len(grasps))
        s.add(gs)
        s.flush()
        for i, g in enumerate(grasps):
            c = Candidate(
                job_id=job.id,
                index=i,
                chunk_index=0,
                object_id=obj.id,
                hand_id=h.id,
                status=CandidateStatus.done,
                px=0,
                py=0,
                pz=0,
                qw=1,
                qx=0,
                qy=0,
                qz=0,
                pose=g.pose.tolist(),
                joints=g.joints,
                record=None if records is None else records[i],
            )
            s.add(c)
            s.flush()
            s.add(GraspSetMember(grasp_set_id=gs.id, rank=i + 1, candidate_id=c.id))
        return job.id


@pytest.fixture
def render_store(tmp_path):
    """A migrated SQLite store with its worker settings, the generated box (0.2 kg) and the Barrett hand:
    ``(db, settings, box, model, hand)``; the database is disposed afterwards."""
    pytest.importorskip("dartpy")
    from db.migrate import upgrade
    from db.session import Database
    from sim.hands import get_hand
    from sim.objects import prepare_object
    from worker.settings import Settings

    url = f"sqlite:///{tmp_path}/render.db"
    upgrade(url)
    db = Database(url)
    settings = Settings(database_url=url, data_dir=tmp_path / "data", cache_dir=tmp_path / "cache")
    box = make_box()
    try:
        yield db, settings, box, prepare_object(box, mass_kg=0.2), get_hand("barrett")
    finally:
        db.dispose()


def test_render_grasp_set_artefacts_writes_what_the_dashboard_serves(render_store):
    """The finalize hook on a real SQLite store: one GLB + PNG per member, readable through worker.artefacts."""
    pytest.importorskip("sim.trial")
    from sim.sampler import sample_candidates
    from worker.artefacts import available_ranks, read_artefact
    from worker.visual_jobs import final_configuration, render_grasp_set_artefacts

    db, settings, box, model, hand = render_store
    grasps = sample_candidates(model, hand, 2, np.random.default_rng(0))
    assert len(grasps) == 2
    job_id = _store_grasp_set(db, model, box, grasps)
    assert render_grasp_set_artefacts(job_id, db, settings) == 2
    assert available_ranks(settings.data_dir, job_id, "glb") == {1, 2}
    assert available_ranks(settings.data_dir, job_id, "png") == {1, 2}
    for rank, g in enumerate(grasps, start=1):
        scene = trimesh.load(io.BytesIO(read_artefact(settings.data_dir, job_id, rank, "glb")), file_type="glb")
        names = set(scene.graph.nodes_geometry)
        assert "object" in names and "pregrasp__palm" in names
        # The dashboard's 3-D view shows the decimated visual meshes, not the hulls the physics collides.
        for name, dm in link_drawing_meshes(hand).items():
            geom = scene.geometry[scene.graph[f"pregrasp__{name}"][1]]
            assert len(geom.faces) == len(dm.faces) and dm.source == "visual", name
        has_final = final_configuration(model, hand, g, {}) is not None
        assert ("final__palm" in names) == has_final
        assert Image.open(io.BytesIO(read_artefact(settings.data_dir, job_id, rank, "png"))).size == (200, 200)


def test_render_reads_the_stored_record_instead_of_re_simulating(render_store, monkeypatch):
    """A member with a grasp record: its final hand comes from the record (re-simulation would raise here), posed
    where the record says; a member without one falls back to re-simulating."""
    from sim.grasp_record import grasp_record
    from sim.sampler import sample_candidates
    from sim.trial import run_trial
    from worker import visual_jobs
    from worker.artefacts import read_artefact

    db, settings, box, model, hand = render_store
    (g,) = sample_candidates(model, hand, 1, np.random.default_rng(3))
    nominal = run_trial(model, hand, g)
    assert not (nominal.infeasible or nominal.diverged)
    record = grasp_record(
        hand,
        g,
        mesh=model.mesh,
        T_world_obj=model.T_world_obj,
        approach_distance_m=0.05,
        lift_height_m=0.1,
        nominal=nominal,
    )
    job_id = _store_grasp_set(db, model, box, [g], records=[record])

    def no_resimulation(*args, **kwargs):
        raise AssertionError("re-simulated although the record has the final configuration")

    monkeypatch.setattr(visual_jobs, "final_configuration", no_resimulation)
    assert visual_jobs.render_grasp_set_artefacts(job_id, db, settings) == 1
    scene = trimesh.load(io.BytesIO(read_artefact(settings.data_dir, job_id, 1, "glb")), file_type="glb")
    assert "final__palm" in set(scene.graph.nodes_geometry)

    def palm_vertices(node: str) -> np.ndarray:
        T_node, geom = scene.graph.get(node)
        return trimesh.transform_points(scene.geometry[geom].vertices, T_node)

    # The final palm is the pre-grasp palm moved from the grasp pose to the record's final hand pose.
    T_final = np.asarray(record["nominal"]["hand_pose_final"]["matrix"])
    W = model.T_world_obj
    move = W @ T_final @ np.linalg.inv(g.pose) @ np.linalg.inv(W)
    expected = trimesh.transform_points(palm_vertices("pregrasp__palm"), move)
    assert palm_vertices("final__palm") == pytest.approx(expected, abs=1e-5)
    found, final = visual_jobs.recorded_final_configuration(record)
    assert found and final[1] == record["nominal"]["final_joints"]
    assert visual_jobs.recorded_final_configuration(None) == (False, None)
    failed = {**record, "nominal": {**record["nominal"], "hand_pose_final": None, "final_joints": None}}
    assert visual_jobs.recorded_final_configuration(failed) == (True, None)

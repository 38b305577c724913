"""Exports of a stored grasp set through ``GET /v1/grasp-sets/{id}?format=…`` and ``graspset export``, on SQLite and
PostgreSQL: every format read back gives the stored poses and scores; the CLI writes the bytes the API serves; a set
whose grasps predate records still exports (poses, approach; no final joints)."""

from __future__ import annotations

import csv
import io
import json

import numpy as np
import pytest
from fastapi.testclient import TestClient
from scipy.spatial.transform import Rotation

from db import queries
from db.migrate import upgrade
from db.models import CandidateStatus
from service.app import create_app
from service.cli import main
from sim.geometry import make_pose, pose_to_pos_quat
from sim.grasp import Grasp
from sim.grasp_export import read_graspgen, read_moveit
from sim.grasp_io import read_acronym
from sim.grasp_record import grasp_record
from sim.hands import get_hand
from tests.stand_ins import held_jaw_trial
from worker.defaults import EXPORT_FORMATS
from worker.settings import Settings

from .service_data_helpers import NoExecutor, store_object


@pytest.fixture(params=["sqlite", "postgres"])
def stored(request, tmp_path, box_mesh):
    url = f"sqlite:///{tmp_path / 'exports.db'}" if request.param == "sqlite" else request.getfixturevalue("pg_url")
    upgrade(url)
    settings = Settings(database_url=url, redis_url=None, cache_dir=tmp_path / "cache")
    app = create_app(settings, executor=NoExecutor(), dashboard=False)
    with TestClient(app) as client:
        db = app.state.db
        oid = store_object(db, box_mesh, mass_kg=0.1, name="box")
        sets = {hand: _grasp_set(db, oid, hand, box_mesh) for hand in ("parallel_jaw", "barrett")}
        yield client, url, sets


def _grasp_set(db, oid: int, hand_name: str, mesh) -> int:
    """A job of 3 evaluated candidates (the last without a record, as before records existed) and its grasp set."""
    hand = get_hand(hand_name)
    rng = np.random.default_rng(5)
    with db.write() as s:
        hand_id = queries.get_hand(s, hand_name).id
        job, _ = queries.create_job(
            s, object_id=oid, hand_id=hand_id, settings={"hand": hand_name}, seed=1, n_candidates=3, n_samples=4
        )
        rows, poses = [], []
        for i in range(3):
            T = make_pose(rng.normal(0, 0.05, 3) + [0, 0, 0.2], Rotation.random(random_state=10 + i))
            p, q = pose_to_pos_quat(T)
            joints = {"opening": 0.08} if hand_name == "parallel_jaw" else {"spread": 0.4}
            rows.append(
                {
                    "index": i,
                    "chunk_index": 0,
                    "object_id": oid,
                    "hand_id": hand_id,
                    **dict(zip(("px", "py", "pz"), map(float, p))),
                    **dict(zip(("qw", "qx", "qy", "qz"), map(float, q))),
                    "pose": T.tolist(),
                    "joints": joints,
                }
            )
            poses.append((T, joints))
        queries.insert_candidates(s, job.id, rows)
        cands = queries.list_candidates(s, job.id)
        for i, c in enumerate(cands):
            T, joints = poses[i]
            q0 = hand.initial_joint_positions(joints)
            nominal = held_jaw_trial(
                final_joints={k: v * 0.5 for k, v in q0.items()}, object_pose_in_hand_final=np.linalg.inv(T)
            )
            record = grasp_record(
                hand,
                Grasp(T, joints),
                mesh=mesh,
                T_world_obj=np.eye(4),
                approach_distance_m=0.05,
                lift_height_m=0.1,
                nominal=nominal,
            )
            scores = {"db": 1.0, "dc": 0.9, "dbu": 0.95 - 0.1 * i, "dbu_se": 0.02, "dcu": 0.8, "dcu_se": 0.03}
            scores.update(p_success=0.9 - 0.1 * i, p_success_lo=0.6, p_success_hi=0.97)
            assert queries.write_candidate_result(
                s,
                c.id,
                job.id,
                status=CandidateStatus.done,
                scores=scores,
                trials_run=5,
                stopped_early=None,
                record=record if i < 2 else None,
            )
        gs = queries.write_grasp_set(s, job.id, {"rule": "DbU", "top_n": 3}, [c.id for c in cands])
        return gs.id


def _rows(client, set_id):
    return client.get(f"/v1/grasp-sets/{set_id}").json()["grasps"]


@pytest.mark.parametrize("hand", ["parallel_jaw", "barrett"])
def test_every_format_reads_back_the_stored_poses_and_scores(stored, hand, tmp_path):
    client, url, sets = stored
    set_id = sets[hand]
    rows = _rows(client, set_id)
    poses = np.array([r["pose"]["matrix"] for r in rows])
    dbu = [r["scores"]["dbu"] for r in rows]
    assert rows[0]["record"]["nominal"]["contact_links"] == ["left_finger", "right_finger"]
    assert rows[2]["record"] is None

    r = client.get(f"/v1/grasp-sets/{set_id}", params={"format": "csv"})
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/csv")
    table = list(csv.DictReader(io.StringIO(r.text)))
    for row, T, want in zip(table, poses, dbu, strict=True):
        w, x, y, z = (float(row[k]) for k in ("qw", "qx", "qy", "qz"))
        assert Rotation.from_quat([x, y, z, w]).as_matrix() == pytest.approx(T[:3, :3], abs=1e-12)
        assert [float(row[k]) for k in ("px", "py", "pz")] == pytest.approx(T[:3, 3].tolist())
        assert float(row["dbu"]) == pytest.approx(want)
    assert float(table[0]["pre_grasp_pz"]) == pytest.approx(poses[0][2, 3] - 0.05 * poses[0][2, 2])
    assert table[2]["final_joints"] == "" and json.loads(table[0]["final_joints"])

    r = client.get(f"/v1/grasp-sets/{set_id}", params={"format": "acronym"})
    assert r.status_code == 200 and r.headers["content-type"] == "application/x-hdf5"
    assert "attachment" in r.headers["content-disposition"]
    path = tmp_path / "set.h5"
    path.write_bytes(r.content)
    back = read_acronym(path)
    np.testing.assert_allclose([g.pose for g in back.grasps], poses, atol=1e-12)
    np.testing.assert_allclose(back.qualities["graspset/DbU"], dbu)
    np.testing.assert_allclose(back.qualities["graspset/p"], [r["p_success"] for r in rows])
    np.testing.assert_allclose(back.qualities["graspset/p_ci95"], [r["p_success_ci95"] for r in rows])
    assert back.object_file == "box.ply" and back.success.tolist() == [1, 1, 1]

    data = client.get(f"/v1/grasp-sets/{set_id}", params={"format": "graspgen"}).json()
    gposes, flags, q = read_graspgen(data, hand)
    np.testing.assert_allclose(gposes, poses, atol=1e-12)
    np.testing.assert_allclose(q["DbU"], dbu)
    assert flags.tolist() == [True, True, True]

    msgs = client.get(f"/v1/grasp-sets/{set_id}", params={"format": "moveit"}).json()
    back_m = read_moveit(msgs, hand)
    np.testing.assert_allclose([T for T, _ in back_m], poses, atol=1e-12)
    assert [qq for _, qq in back_m] == pytest.approx([r["p_success"] for r in rows])
    names = list(get_hand(hand).joint_names)
    assert msgs[0]["grasp_posture"]["joint_names"] == names
    final = rows[0]["record"]["nominal"]["final_joints"]
    assert msgs[0]["grasp_posture"]["points"][0]["positions"] == [final[n] for n in names]
    # The grasp evaluated before records: pre-grasp posture and approach rebuilt from its row, no final posture.
    assert msgs[2]["grasp_posture"]["points"] == [] and msgs[2]["pre_grasp_approach"]["desired_distance"] == 0.05
    assert msgs[2]["pre_grasp_posture"]["points"][0]["positions"]


def test_cli_export_writes_what_the_api_serves(stored, tmp_path, capsys):
    client, url, sets = stored
    set_id = sets["parallel_jaw"]
    for fmt in EXPORT_FORMATS:
        out = tmp_path / f"set.{fmt}"
        assert main(["export", str(set_id), "--format", fmt, "--out", str(out), "--db", url]) == 0
        api = client.get(f"/v1/grasp-sets/{set_id}", params={"format": fmt})
        assert out.read_bytes() == api.content, fmt
    assert "written to" in capsys.readouterr().out
    assert main(["export", "999999", "--format", "json", "--out", str(tmp_path / "x"), "--db", url]) == 1
    assert "no grasp set 999999" in capsys.readouterr().err


def test_unknown_set_and_format_are_problems(stored):
    client, _, sets = stored
    r = client.get("/v1/grasp-sets/999999", params={"format": "acronym"})
    assert r.status_code == 404 and r.headers["content-type"].startswith("application/problem+json")
    r = client.get(f"/v1/grasp-sets/{sets['barrett']}", params={"format": "obj"})
    assert r.status_code == 422 and r.headers["content-type"].startswith("application/problem+json")

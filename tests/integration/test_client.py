"""The Python client (:mod:`graspset.client`) against a real ``graspset serve`` (embedded: SQLite and local worker
processes): upload a mesh and a grasp file, submit a refinement job, wait with progress, the planner query (a page
and every page), exports as JSON and CSV, and errors as :class:`graspset.GraspsetError` with the problem body."""

from __future__ import annotations

import csv
import io
import json

import pytest

from graspset import Client, GraspsetError
from tests.conftest import make_box
from tests.physics.known_grasps import BARRETT_GRASP_SETS, BARRETT_TOP_BOX

from .service_data_helpers import serving


@pytest.fixture()
def served(tmp_path):
    with serving(
        tmp_path, f"sqlite:///{tmp_path}/client.db", {"GRASPSET_LOCAL_WORKERS": "2"}, startup_s=60, healthy=(200, 503)
    ) as (base, _proc):
        yield base


def test_client_uploads_submits_waits_queries_and_exports(served, tmp_path, capsys):
    mesh = tmp_path / "box.stl"
    make_box().export(mesh)
    grasps = [BARRETT_TOP_BOX, *BARRETT_GRASP_SETS["box"][1:3]]
    grasp_file = tmp_path / "box_grasps.json"
    grasp_file.write_text(json.dumps([g.to_json() for g in grasps]))
    with Client(served) as c:
        obj = c.upload_object(mesh, units="m", mass_kg=0.175, mu_hand=0.5, mu_table=0.3)
        assert obj["mass_kg"] == 0.175 and obj["name"] == "box"
        job = c.refine(
            obj["id"],
            "barrett",
            grasp_file,
            sampling={"seed": 2},
            uncertainty={"n_samples": 1},
            early_termination={"stage2_samples": 1, "prefilter": False},
            selection={"rule": "DbU", "top_n": 3},
            chunk_size=1,
        )
        seen: list[str] = []
        done = c.wait(
            job["id"], timeout_s=400, poll_s=0.5, progress=True, on_progress=lambda j: seen.append(j["status"])
        )
        assert done["status"] == "succeeded", done
        assert seen[-1] == "succeeded" and "candidates" in capsys.readouterr().err
        top = c.top_grasps(obj["id"], "barrett", order_by="trials_run", limit=2)
        assert top["count"] == 3 and len(top["data"]) == 2 and top["next_cursor"]
        assert {g["job_id"] for g in top["data"]} == {job["id"]} and all(g["settings_hash"] for g in top["data"])
        every = list(c.iter_grasps(obj["id"], "barrett", order_by="trials_run", page_size=2))
        assert sorted(g["candidate_index"] for g in every) == [0, 1, 2]
        gs_id = done["grasp_set_id"]
        exported = json.loads(c.export(gs_id, "json"))
        assert exported["id"] == gs_id and len(exported["grasps"]) == exported["n_members"]
        out = tmp_path / "set.csv"
        c.export(gs_id, "csv", out)
        rows = list(csv.DictReader(io.StringIO(out.read_text())))
        assert [int(r["rank"]) for r in rows] == list(range(1, len(rows) + 1))

        with pytest.raises(GraspsetError) as err:
            c.upload_object(b"solid nothing\nendsolid\n", filename="bad.stl", units="m", mass_kg=1.0)
        assert err.value.status == 422 and err.value.slug == "invalid-mesh" and err.value.problem["defect"]
        with pytest.raises(GraspsetError) as err:
            c.submit(obj["id"], "barrett", callback_url="http://example.org/hook")
        assert err.value.slug == "callback-url-not-allowed"
        with pytest.raises(GraspsetError) as err:
            c.job("0" * 32)
        assert err.value.status == 404

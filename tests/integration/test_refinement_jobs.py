"""Refinement jobs over REST: grasp files uploaded (our JSON, ACRONYM HDF5) and checked, every malformed file a 422
naming its defect with nothing stored, job bodies checked against the file and the hand at submit, and a real job
(local worker processes, SQLite and PostgreSQL) that scores the file's grasps in file order."""

from __future__ import annotations

import json
import time

import h5py
import numpy as np
import pytest
import sqlalchemy as sa
from fastapi.testclient import TestClient

from db import queries
from db.models import GraspFile
from service.app import create_app
from sim.grasp_io import write_grasps
from tests.conftest import make_box
from tests.physics.known_grasps import BARRETT_GRASP_SETS, BARRETT_TOP_BOX, JAW_TOP_PINCH_BOX
from tests.unit.test_api_surface import PROBLEM, RecordingExecutor, _stl
from worker.settings import Settings


def _settings(tmp_path, url: str | None = None, **extra) -> Settings:
    return Settings(
        database_url=url or f"sqlite:///{tmp_path}/refine.db",
        redis_url=None,
        max_upload_bytes=200_000,
        cache_dir=tmp_path / "cache",
        local_workers=2,
        **extra,
    )


def _problem(r, status: int, slug: str) -> dict:
    assert r.status_code == status, r.text
    assert r.headers["content-type"].startswith(PROBLEM)
    body = r.json()
    assert body["type"] == f"urn:graspset:problem:{slug}", body
    return body


def _json_file(grasps) -> bytes:
    return json.dumps([g.to_json() for g in grasps]).encode()


def _h5(tmp_path, grasps, name="g.h5", **kw) -> bytes:
    path = tmp_path / name
    write_grasps(path, grasps, **kw)
    return path.read_bytes()


def _upload(client, data: bytes, name="grasps.json", **form):
    return client.post("/v1/grasp-files", files={"file": (name, data)}, data=form)


def _object(client) -> int:
    r = client.post(
        "/v1/objects", files={"file": ("box.stl", _stl(make_box()))}, data={"units": "m", "mass_kg": "0.175"}
    )
    assert r.status_code in (200, 201), r.text
    return r.json()["id"]


@pytest.fixture()
def api(tmp_path):
    app = create_app(_settings(tmp_path), executor=RecordingExecutor(), dashboard=False)
    with TestClient(app) as client:
        yield client, app


def test_grasp_files_are_stored_once_and_malformed_ones_never(api, tmp_path):
    client, app = api
    grasps = [BARRETT_TOP_BOX, *BARRETT_GRASP_SETS["box"][:2]]
    r = _upload(client, _json_file(grasps))
    assert r.status_code == 201, r.text
    gf = r.json()
    assert (gf["format"], gf["n_grasps"], gf["object_scale"]) == ("json", 3, 1.0)
    assert r.headers["location"] == f"/v1/grasp-files/{gf['id']}"
    assert _upload(client, _json_file(grasps)).status_code == 200  # the same bytes: the stored file
    r = _upload(client, _h5(tmp_path, [JAW_TOP_PINCH_BOX] * 2, object_scale=0.5), name="jaw.h5")
    assert r.status_code == 201 and r.json()["format"] == "acronym" and r.json()["object_scale"] == 0.5
    assert client.get(f"/v1/grasp-files/{gf['id']}").json()["n_grasps"] == 3
    assert client.get("/v1/grasp-files").json()["count"] == 2
    _problem(client.get("/v1/grasp-files/999"), 404, "not-found")

    good = BARRETT_TOP_BOX.to_json()
    bad_h5 = tmp_path / "nodata.h5"
    with h5py.File(bad_h5, "w") as fh:
        fh["object/scale"] = 1.0
    cases = {
        "empty": (b"", "empty"),
        "not json": (b"{not json", "unreadable"),
        "empty list": (b"[]", "empty"),
        "no pose": (json.dumps([{"joints": {}}]).encode(), "bad-grasp"),
        "not rigid": (json.dumps([{**good, "pose": (2 * np.eye(4)).tolist()}]).encode(), "bad-grasp"),
        "pose shape": (json.dumps([{"pose": [[1, 0], [0, 1]]}]).encode(), "bad-grasp"),
        "nan joint": (json.dumps([{**good, "joints": {"spread": "nan"}}]).encode(), "bad-grasp"),
        "joints list": (json.dumps([{**good, "joints": [1, 2]}]).encode(), "bad-grasp"),
        "hdf5 garbage": (b"\x89HDF\r\n\x1a\n" + b"\0" * 200, "unreadable"),
        "hdf5 without grasps": (bad_h5.read_bytes(), "bad-grasp"),
        "json called acronym": (_json_file(grasps), "unreadable"),
    }
    for what, (data, defect) in cases.items():
        form = {"format": "acronym"} if what == "json called acronym" else {}
        body = _problem(_upload(client, data, **form), 422, "invalid-grasp-file")
        assert body["defect"] == defect, (what, body)
        assert body["detail"], what
    body = _problem(_upload(client, json.dumps([good, {**good, "pose": "x"}]).encode()), 422, "invalid-grasp-file")
    assert "grasps.json[1]" in body["detail"]  # names the upload and the grasp, never a temporary path
    _problem(_upload(client, b"[" + b" " * 250_000 + b"]"), 413, "upload-too-large")
    with app.state.db.session() as s:
        assert s.scalar(sa.select(sa.func.count()).select_from(GraspFile)) == 2


def test_refinement_job_bodies_are_checked_at_submit(api, tmp_path):
    client, app = api
    oid = _object(client)
    grasps = [BARRETT_TOP_BOX, *BARRETT_GRASP_SETS["box"][:3]]
    gid = _upload(client, _json_file(grasps)).json()["id"]
    jaw = _upload(client, _h5(tmp_path, [JAW_TOP_PINCH_BOX]), name="jaw.h5").json()["id"]
    odd = _upload(client, json.dumps([{**BARRETT_TOP_BOX.to_json(), "joints": {"bogus": 1}}]).encode()).json()["id"]
    base = {"object_id": oid, "hand": "barrett", "uncertainty": {"n_samples": 4}}
    _problem(client.post("/v1/jobs", json={**base, "grasp_file": {"id": 999}}), 422, "unknown-grasp-file")
    body = _problem(client.post("/v1/jobs", json={**base, "grasp_file": {"id": jaw}}), 422, "grasps-do-not-fit-hand")
    assert "parallel_jaw" in body["detail"]
    body = _problem(client.post("/v1/jobs", json={**base, "grasp_file": {"id": odd}}), 422, "grasps-do-not-fit-hand")
    assert body["errors"][0]["loc"] == ["grasp_file", "grasps", 0] and "bogus" in body["errors"][0]["msg"]
    both = {**base, "grasp_file": {"id": gid}, "sampling": {"n_candidates": 5}}
    _problem(client.post("/v1/jobs", json=both), 422, "validation")
    r = client.post("/v1/jobs", json={**base, "grasp_file": {"id": gid, "limit": 3}, "sampling": {"seed": 4}})
    assert r.status_code == 202, r.text
    job = r.json()
    assert job["settings"]["grasp_file"] == {"id": gid, "limit": 3}
    assert job["settings"]["sampling"] == {"n_candidates": 3, "seed": 4}
    assert job["trials_planned"] == 3 * (1 + 4)
    with app.state.db.session() as s:
        assert queries.get_job(s, job["id"]).candidates_planned == 3


@pytest.fixture(params=["sqlite", "postgres"])
def store_url(request, tmp_path):
    return f"sqlite:///{tmp_path}/run.db" if request.param == "sqlite" else request.getfixturevalue("pg_url")


def test_a_refinement_job_scores_the_file_in_file_order(tmp_path, store_url):
    from sim.evaluation import candidate_rng
    from sim.hands import get_hand
    from sim.methods import evaluate_candidate
    from tests.physics.known_grasps import physics_object
    from worker.spec import JobSettings

    grasps = [BARRETT_GRASP_SETS["box"][1], BARRETT_TOP_BOX, BARRETT_GRASP_SETS["box"][0]]
    app = create_app(_settings(tmp_path, store_url), dashboard=False)  # the embedded executor: local processes
    with TestClient(app) as client:
        oid = _object(client)
        gid = _upload(client, _json_file(grasps)).json()["id"]
        body = {
            "object_id": oid,
            "hand": "barrett",
            "grasp_file": {"id": gid},
            "sampling": {"seed": 3},
            "uncertainty": {"n_samples": 2},
            # The seed's stage-2 rule, which stops after one perturbed trial here: the job's object is the uploaded
            # STL, not the in-memory box, and this grasp's second perturbed trial differs between the two (measured:
            # B = 1 in the job, 0 in this process; the first and the nominal agree).
            "early_termination": {"stopping": "seed", "stage2_samples": 1, "prefilter": False},
            "selection": {"rule": "DbU", "top_n": 3},
            "chunk_size": 2,
        }
        r = client.post("/v1/jobs", json=body)
        assert r.status_code == 202, r.text
        loc = r.headers["location"]
        deadline = time.monotonic() + 400
        while (job := client.get(loc).json())["status"] not in ("succeeded", "failed", "canceled"):
            assert time.monotonic() < deadline, job
            time.sleep(0.5)
        assert job["status"] == "succeeded", job
        assert job["sampler"]["method"] == "grasp_file" and job["counts"]["candidates_done"] == 3
        gs = client.get(f"/v1/grasp-sets/{job['grasp_set_id']}").json()
        planner = client.get(
            f"/v1/objects/{oid}/grasps", params={"hand": "barrett", "job_id": job["id"], "order_by": "trials_run"}
        ).json()
        with app.state.db.session() as s:
            cands = queries.list_candidates(s, job["id"])
            stored = queries.get_job(s, job["id"]).settings
    assert [c.index for c in cands] == [0, 1, 2]
    for c, g in zip(cands, grasps):
        assert np.allclose(c.pose, g.pose) and c.provenance["file_index"] == c.index
        assert c.provenance["sampler"] == "grasp_file"
    by_index = {c.index: c for c in cands}
    for member in gs["grasps"]:  # the set names candidates by their index in the file
        assert np.allclose(member["pose"]["matrix"], grasps[member["candidate_index"]].pose)
    assert planner["count"] == 3 and {g["seed"] for g in planner["data"]} == {3}
    # The worker's scores are those of the same evaluation in this process (candidate i: default_rng([seed, i])).
    spec = JobSettings.from_stored(stored)
    obj, hand = physics_object("box"), get_hand("barrett")
    first = evaluate_candidate(
        obj,
        hand,
        grasps[0],
        settings=spec.trial_settings(),
        policy=spec.evaluation_policy(False),
        rng=candidate_rng(3, 0),
    )
    assert (first.db, first.dbu, first.trials_run) == (by_index[0].db, by_index[0].dbu, by_index[0].trials_run)

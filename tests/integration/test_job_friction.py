"""A job records the friction its trials use (issue 8, item 3): planned on a SQLite file with no Redis, read back
through ``GET /v1/jobs/{id}``. The object is stored with the seed's Table II mug values (finger 0.47, table 0.19)."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient

from db import queries
from db.migrate import upgrade
from service.app import create_app
from worker.jobs import plan_job
from worker.runtime import get_database
from worker.settings import Settings

from .service_data_helpers import NoExecutor, job_body

MUG_MU_HAND, MUG_MU_TABLE = 0.47, 0.19  # seed Table II, mug, static (finger tip, table)


@pytest.fixture()
def api(tmp_path):
    url = f"sqlite:///{tmp_path / 'friction.db'}"
    upgrade(url)
    settings = Settings(database_url=url, redis_url=None, cache_dir=tmp_path / "cache")
    app = create_app(settings, executor=NoExecutor(), dashboard=False)
    with TestClient(app) as client:
        yield client, get_database(url), url


def _store_mug_friction_box(db, mesh) -> int:
    from sim.objects import mesh_sha256

    with db.write() as s:
        obj, _ = queries.get_or_create_object(
            s,
            sha256=mesh_sha256(mesh),
            mesh_bytes=mesh.export(file_type="ply"),
            mesh_format="ply",
            mass_kg=0.1,
            name="box",
            units_in="m",
            n_vertices=len(mesh.vertices),
            n_faces=len(mesh.faces),
            mu_hand=MUG_MU_HAND,
            mu_table=MUG_MU_TABLE,
        )
        return obj.id


@pytest.mark.parametrize(
    "trial, expected",
    [
        (
            {},
            {
                "mu_hand": MUG_MU_HAND,
                "mu_table": MUG_MU_TABLE,
                "mu_hand_source": "object",
                "mu_table_source": "object",
                "model": "cone",
            },
        ),
        (
            {"mu_hand": 0.8, "friction": "pyramid"},
            {
                "mu_hand": 0.8,
                "mu_table": MUG_MU_TABLE,
                "mu_hand_source": "trial settings",
                "mu_table_source": "object",
                "model": "pyramid",
            },
        ),
    ],
    ids=["object-values", "trial-override"],
)
def test_planned_job_reports_the_friction_it_uses(api, box_mesh, trial, expected):
    client, db, url = api
    oid = _store_mug_friction_box(db, box_mesh)
    body = job_body(oid, n=2, samples=1, trial=trial)
    r = client.post("/v1/jobs", json=body, headers={"Idempotency-Key": "friction-1"})
    assert r.status_code == 202, r.text
    job_id = r.json()["id"]
    assert r.json()["friction"] is None  # recorded when the job is planned
    plan_job(job_id, url)
    got = client.get(f"/v1/jobs/{job_id}").json()
    assert got["friction"] == expected
    assert got["settings"]["effective"]["friction"] == expected
    # The record sits beside the submitted body: re-posting that body with its key is still a replay, not a 409.
    again = client.post("/v1/jobs", json=body, headers={"Idempotency-Key": "friction-1"})
    assert again.status_code == 202 and again.json()["id"] == job_id

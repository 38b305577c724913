"""Object identity is the mesh *and* its physical properties, through ``POST /v1/objects`` on SQLite and PostgreSQL:
the same mesh with the same mass, frictions and units is the first object (200), with any of them different a new
object (201) that carries the new values — never the old object with the new values silently dropped."""

from __future__ import annotations

import io

import pytest
import sqlalchemy as sa
from fastapi.testclient import TestClient

from db.migrate import upgrade
from db.models import Object
from service.app import create_app
from worker.settings import Settings

from .service_data_helpers import NoExecutor


@pytest.fixture(params=["sqlite", "postgres"])
def client(request, tmp_path):
    url = f"sqlite:///{tmp_path / 'ident.db'}" if request.param == "sqlite" else request.getfixturevalue("pg_url")
    upgrade(url)
    settings = Settings(database_url=url, redis_url=None, cache_dir=tmp_path / "cache")
    app = create_app(settings, executor=NoExecutor(), dashboard=False)
    with TestClient(app) as c:
        yield c, app


def _stl(mesh) -> bytes:
    buf = io.BytesIO()
    mesh.export(buf, file_type="stl")
    return buf.getvalue()


def _upload(c, data: bytes, **fields):
    form = {"units": "m", "mass_kg": "0.08", "mu_hand": "0.47", "mu_table": "0.19", **fields}
    return c.post("/v1/objects", files={"file": ("box.stl", data)}, data=form)


def test_same_mesh_same_values_is_the_same_object(client, box_mesh):
    c, app = client
    data = _stl(box_mesh)
    first = _upload(c, data, name="first")
    assert first.status_code == 201, first.text
    again = _upload(c, data, name="renamed")
    assert again.status_code == 200 and again.json()["id"] == first.json()["id"]
    assert again.json()["name"] == "first"  # a name is a label, not part of the identity
    with app.state.db.session() as s:
        assert s.scalar(sa.select(sa.func.count()).select_from(Object)) == 1


@pytest.mark.parametrize(
    "field, value, key",
    [("mass_kg", "0.2", "mass_kg"), ("mu_hand", "0.9", "mu_hand"), ("mu_table", "0.05", "mu_table")],
)
def test_same_mesh_other_physical_value_is_a_new_object(client, box_mesh, field, value, key):
    c, app = client
    data = _stl(box_mesh)
    first = _upload(c, data).json()
    other = _upload(c, data, **{field: value})
    assert other.status_code == 201, other.text
    body = other.json()
    assert body["id"] != first["id"] and body[key] == pytest.approx(float(value))
    assert body["sha256"] == first["sha256"]  # the same canonical mesh
    assert c.get(f"/v1/objects/{first['id']}").json()[key] == pytest.approx(first[key])  # the old one unchanged
    assert _upload(c, data, **{field: value}).json()["id"] == body["id"]  # and the new values are found again
    with app.state.db.session() as s:
        assert s.scalar(sa.select(sa.func.count()).select_from(Object)) == 2


def test_same_file_in_other_units_is_a_new_object(client, box_mesh):
    c, _ = client
    mm = box_mesh.copy()
    mm.apply_scale(1000.0)
    data = _stl(mm)
    as_mm = _upload(c, data, units="mm")
    as_cm = _upload(c, data, units="cm")  # 10× larger canonical mesh, stored apart from the mm one
    assert as_mm.status_code == 201 and as_cm.status_code == 201
    assert as_mm.json()["extents_m"] == pytest.approx([0.05, 0.09, 0.14])
    assert as_cm.json()["extents_m"] == pytest.approx([0.5, 0.9, 1.4])
    # The same canonical mesh declared in other units (metres vs the mm file) is another object too.
    as_m = _upload(c, _stl(box_mesh), units="m")
    assert as_m.status_code == 201 and as_m.json()["id"] != as_mm.json()["id"]
    assert as_m.json()["units_in"] == "m" and as_mm.json()["units_in"] == "mm"

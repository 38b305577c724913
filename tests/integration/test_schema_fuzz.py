"""A bounded property-based run of the OpenAPI schema (schemathesis over ASGI; ``-m slow``): every operation,
random valid and invalid inputs, 0 server errors (5xx) and every error a problem+json. SQLite, no Redis; the
executor records submissions and runs nothing (the HTTP layer is what is fuzzed)."""

from __future__ import annotations

import io

import pytest

schemathesis = pytest.importorskip("schemathesis")
from hypothesis import HealthCheck, settings  # noqa: E402

pytestmark = pytest.mark.slow


class _Recorder:
    kind = "local"

    def submit_job(self, job_id):
        pass

    def cancel_job(self, job_id):
        pass

    def close(self):
        pass


def _make_app():
    """Cheap at collection: the app object only (no lifespan, no database until the fixture below runs it)."""
    import tempfile
    from pathlib import Path

    from service.app import create_app
    from worker.settings import Settings

    d = Path(tempfile.mkdtemp(prefix="graspset-fuzz."))
    return create_app(
        Settings(database_url=f"sqlite:///{d}/f.db", redis_url=None, cache_dir=d / "cache", max_upload_bytes=200_000),
        executor=_Recorder(),
        dashboard=False,
    )


APP = _make_app()
schema = schemathesis.openapi.from_asgi("/openapi.json", APP)


@pytest.fixture(scope="module", autouse=True)
def _running_app():
    """The app's lifespan (migrations, app.state) for the whole module, with one uploaded object to refer to."""
    import trimesh
    from fastapi.testclient import TestClient

    with TestClient(APP) as client:
        buf = io.BytesIO()
        trimesh.creation.box(extents=(0.05, 0.09, 0.14)).export(buf, file_type="stl")
        r = client.post("/v1/objects", files={"file": ("b.stl", buf.getvalue())}, data={"units": "m", "mass_kg": "0.1"})
        assert r.status_code == 201
        yield


@schema.parametrize()
@settings(max_examples=150, deadline=None, suppress_health_check=list(HealthCheck))
def test_no_server_errors(case):
    response = case.call()
    assert response.status_code < 500, (case.method, case.formatted_path, response.status_code, response.text[:300])
    if response.status_code >= 400:
        ctype = response.headers.get("content-type") or [""]
        ctype = ctype[0] if isinstance(ctype, list) else ctype
        assert ctype.startswith("application/problem+json"), (
            case.method,
            case.formatted_path,
            response.status_code,
            ctype,
        )

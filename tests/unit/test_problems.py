"""RFC 9457 handlers on a minimal app: our ProblemError, HTTP errors, validation errors and InvalidMesh."""

from __future__ import annotations

from fastapi import FastAPI, HTTPException
from fastapi.testclient import TestClient

from service.api.problems import PROBLEM_MEDIA_TYPE, ProblemError, install_problem_handlers
from sim.errors import InvalidMesh


def _app() -> FastAPI:
    app = FastAPI()
    install_problem_handlers(app)

    @app.get("/ours")
    def ours():
        raise ProblemError(409, "job-finished", "job x is already succeeded", job_status="succeeded")

    @app.get("/http")
    def http():
        raise HTTPException(418, detail="short and stout", headers={"X-Tea": "1"})

    @app.get("/mesh")
    def mesh():
        raise InvalidMesh("several-bodies", "the mesh has 2 separate bodies")

    @app.get("/bug")
    def bug():
        raise RuntimeError("internal detail")

    @app.get("/typed/{n}")
    def typed(n: int):
        return {"n": n}

    return app


def test_problem_bodies():
    c = TestClient(_app())
    r = c.get("/ours")
    assert r.status_code == 409 and r.headers["content-type"] == PROBLEM_MEDIA_TYPE
    assert r.json() == {
        "type": "urn:graspset:problem:job-finished",
        "title": "Conflict",
        "status": 409,
        "detail": "job x is already succeeded",
        "instance": "/ours",
        "job_status": "succeeded",
    }
    r = c.get("/http")
    assert r.status_code == 418 and r.headers["x-tea"] == "1"
    assert r.json()["type"] == "urn:graspset:problem:im-a-teapot" and r.json()["detail"] == "short and stout"
    r = c.get("/mesh")
    assert r.status_code == 422 and r.json()["defect"] == "several-bodies"
    assert r.json()["type"] == "urn:graspset:problem:invalid-mesh"
    r = c.get("/typed/abc")
    body = r.json()
    assert r.status_code == 422 and body["type"] == "urn:graspset:problem:validation"
    assert body["errors"][0]["loc"] == ["path", "n"] and "path.n" in body["detail"]
    r = c.get("/absent")
    assert r.status_code == 404 and r.json() == {
        "type": "urn:graspset:problem:not-found",
        "title": "Not Found",
        "status": 404,
        "detail": None,
        "instance": "/absent",
    }
    r = c.post("/ours")
    assert r.status_code == 405 and r.headers["content-type"] == PROBLEM_MEDIA_TYPE
    assert r.json()["type"] == "urn:graspset:problem:method-not-allowed" and "allow" in r.headers
    r = TestClient(_app(), raise_server_exceptions=False).get("/bug")
    assert r.status_code == 500 and r.headers["content-type"] == PROBLEM_MEDIA_TYPE
    assert r.json()["type"] == "urn:graspset:problem:internal-error" and "internal detail" not in r.text

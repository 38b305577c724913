"""``/v1/hands`` on a SQLite file: uploading a hand package (zip or multipart), listing built-in and uploaded hands
with their preshape DOFs, jobs naming a hand by name or id, workers building an uploaded hand from the database,
and every malformed package refused with a 4xx problem naming the defect and nothing stored."""

from __future__ import annotations

import io
import stat
import zipfile

import pytest
import sqlalchemy as sa
from fastapi.testclient import TestClient

from db.models import Hand, HandPackage
from service.app import create_app
from tests.hand_package import TINY_HAND_FILE, TINY_URDF, tiny_hand_files
from tests.unit.test_api_surface import RecordingExecutor, _assert_problem, _stl
from worker.settings import Settings


@pytest.fixture()
def env(tmp_path):
    settings = Settings(
        database_url=f"sqlite:///{tmp_path}/api.db",
        redis_url=None,
        cache_dir=tmp_path / "cache",
        max_hand_upload_bytes=2_000_000,
        max_hand_files=8,
        max_hand_unpacked_bytes=3_000_000,
    )
    executor = RecordingExecutor()
    app = create_app(settings, executor=executor, dashboard=False)
    with TestClient(app) as client:
        yield client, executor, app


def _zip(files: dict[str, bytes], prefix: str = "") -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
        for name, data in files.items():
            z.writestr(prefix + name, data)
    return buf.getvalue()


def _post_zip(client, data: bytes):
    return client.post("/v1/hands", content=data, headers={"content-type": "application/zip"})


def _n_uploaded(app) -> int:
    with app.state.db.session() as s:
        return s.scalar(sa.select(sa.func.count()).select_from(HandPackage))


def test_upload_zip_then_again_then_list_and_get(env):
    client, _, app = env
    r = _post_zip(client, _zip(tiny_hand_files(), prefix="tiny_gripper/"))  # a top folder is fine
    assert r.status_code == 201, r.text
    body = r.json()
    assert r.headers["location"] == "/v1/hands/tiny_gripper"
    assert body["source"] == "upload" and body["id"].startswith("sha256:") and len(body["id"]) == 71
    assert body["preshape_dofs"] == {"opening": {"lower": 0.0, "upper": 0.08, "default": 0.08, "unit": "m"}}
    assert body["details"]["links"] == ["base", "left_pad", "right_pad"]
    assert body["details"]["tcp_z_m"] == pytest.approx(0.09)
    # The same files (as multipart this time) → the same hand, 200.
    parts = [("files", (name, data)) for name, data in tiny_hand_files().items()]
    again = client.post("/v1/hands", files=parts)
    assert again.status_code == 200 and again.json()["id"] == body["id"]
    assert _n_uploaded(app) == 1
    listed = {h["name"]: h for h in client.get("/v1/hands").json()["data"]}
    assert set(listed) == {"barrett", "parallel_jaw", "robotiq_2f85", "tiny_gripper"}
    assert listed["barrett"]["source"] == "built-in"
    assert set(listed["barrett"]["preshape_dofs"]) == {"spread", "f1", "f2", "f3"}
    assert listed["robotiq_2f85"]["preshape_dofs"]["open_angle"]["upper"] == pytest.approx(0.8)
    assert client.get(f"/v1/hands/{body['id'][:19]}").json()["name"] == "tiny_gripper"  # a 12-hex-digit prefix
    _assert_problem(client.get("/v1/hands/nope"), 404, "not-found")


def test_a_different_hand_with_a_taken_name_is_a_conflict(env):
    client, _, app = env
    assert _post_zip(client, _zip(tiny_hand_files())).status_code == 201
    other = tiny_hand_files(hand_file=TINY_HAND_FILE.replace("tau_m = 40.0", "tau_m = 30.0"))
    _assert_problem(_post_zip(client, _zip(other)), 409, "hand-name-taken")
    builtin = tiny_hand_files(hand_file=TINY_HAND_FILE.replace('name = "tiny_gripper"', 'name = "barrett"'))
    _assert_problem(_post_zip(client, _zip(builtin)), 409, "hand-name-taken")
    assert _n_uploaded(app) == 1


def test_jobs_name_an_uploaded_hand_by_name_or_id(env, box_mesh):
    client, executor, app = env
    hand_id = _post_zip(client, _zip(tiny_hand_files())).json()["id"]
    obj = client.post("/v1/objects", files={"file": ("b.stl", _stl(box_mesh))}, data={"units": "m", "mass_kg": "0.1"})
    body = {"object_id": obj.json()["id"], "sampling": {"n_candidates": 1}, "uncertainty": {"n_samples": 1}}
    for hand in ("tiny_gripper", hand_id, hand_id[:19]):
        r = client.post("/v1/jobs", json={**body, "hand": hand, "sampling": {"n_candidates": 1, "seed": len(hand)}})
        assert r.status_code == 202, r.text
    _assert_problem(client.post("/v1/jobs", json={**body, "hand": "sha256:0123456789ab"}), 422, "unknown-hand")
    assert len(executor.submitted) == 3


def test_workers_build_an_uploaded_hand_from_the_database(env, tmp_path, monkeypatch):
    """A worker host with an empty cache gets the package from its database row (not the API's disk)."""
    import worker.hands
    from worker.hands import job_hand

    monkeypatch.setattr(worker.hands, "_uploaded", {})  # another host: no hand built in this process yet
    client, _, app = env
    sha = _post_zip(client, _zip(tiny_hand_files())).json()["id"].removeprefix("sha256:")
    fresh = tmp_path / "other-host-cache"
    hand = job_hand(app.state.db, "tiny_gripper", fresh)
    assert hand.name == "tiny_gripper" and hand.source == f"sha256:{sha}"
    assert (fresh / "hands" / sha / "tiny.hand.toml").is_file()
    assert dict(hand.motors[0].couplings) == {"left_joint": -1.0, "right_joint": -1.0}
    assert job_hand(app.state.db, "barrett", fresh).name == "barrett"


def _link_zip() -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        for name, data in tiny_hand_files().items():
            z.writestr(name, data)
        info = zipfile.ZipInfo("meshes/evil.stl")
        info.external_attr = (stat.S_IFLNK | 0o777) << 16
        z.writestr(info, "/etc/passwd")
    return buf.getvalue()


def _bomb() -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
        for name, data in tiny_hand_files().items():
            z.writestr(name, data)
        z.writestr("README.txt", b"\0" * 4_000_000)  # 4 MB of zeros, a few kB compressed
    return buf.getvalue()


MALFORMED = [
    ("traversal", lambda: _zip({**tiny_hand_files(), "../evil.txt": b"x"}), 422, "invalid-hand", "no '..'"),
    ("absolute", lambda: _zip({**tiny_hand_files(), "/etc/evil.txt": b"x"}), 422, "invalid-hand", "must be relative"),
    ("symlink", _link_zip, 422, "invalid-hand", "is a link"),
    ("bomb", _bomb, 413, "hand-package-too-large", "unpacks to more than 3000000 bytes"),
    ("too many files", lambda: _zip({**tiny_hand_files(), **{f"n{i}.txt": b"x" for i in range(8)}}), 413,
     "hand-package-too-large", "at most 8"),
    ("not a zip", lambda: b"PK\x03\x04 this is not a zip", 422, "invalid-hand", "not a readable zip"),
    ("no hand file", lambda: _zip({k: v for k, v in tiny_hand_files().items() if k != "tiny.hand.toml"}), 422,
     "invalid-hand", "exactly one *.hand.toml"),
    ("xxe urdf", lambda: _zip(tiny_hand_files(urdf='<?xml version="1.0"?><!DOCTYPE r [<!ENTITY x SYSTEM '
                                                   '"file:///etc/passwd">]>' + TINY_URDF.split("?>", 1)[1])),
     422, "invalid-hand", "tiny.urdf: <!DOCTYPE>: DTDs and entity declarations are not accepted"),
    ("urdf defect", lambda: _zip(tiny_hand_files(urdf=TINY_URDF.replace('<axis xyz="0 1 0"/>', '<axis xyz="0 1"/>'))),
     422, "invalid-hand", 'tiny.urdf: <joint name="left_joint">: <axis xyz> has 2 numbers, needs 3'),
    ("hand file defect", lambda: _zip(tiny_hand_files(hand_file=TINY_HAND_FILE.replace("v0 = 0.05", "v0 = 0"))),
     422, "invalid-hand", "tiny.hand.toml: motors[0].v0: Input should be greater than 0"),
    ("xxe mesh", lambda: _zip({**tiny_hand_files(), "meshes/palm.dae": b'<?xml version="1.0"?><!DOCTYPE c '
                                                                      b'[<!ENTITY x "y">]><COLLADA/>'}),
     422, "invalid-hand", "meshes/palm.dae: XML with a DTD or entity declarations is not accepted"),
    ("unreadable mesh", lambda: _zip({**tiny_hand_files(), "meshes/palm.stl": b"solid x\nfacet nonsense"}), 422,
     "invalid-hand", "palm.stl"),
    ("exe", lambda: _zip({**tiny_hand_files(), "run.sh": b"#!/bin/sh"}), 422, "invalid-hand", "file type .sh"),
]  # fmt: skip


@pytest.mark.parametrize("case, make, status, slug, detail", MALFORMED, ids=[m[0] for m in MALFORMED])
def test_malformed_packages_are_4xx_problems_and_nothing_is_stored(env, case, make, status, slug, detail):
    client, _, app = env
    with app.state.db.session() as s:
        n_hands = s.scalar(sa.select(sa.func.count()).select_from(Hand))
    body = _assert_problem(_post_zip(client, make()), status, slug)
    assert detail in body["detail"], body["detail"]
    assert _n_uploaded(app) == 0
    with app.state.db.session() as s:
        assert s.scalar(sa.select(sa.func.count()).select_from(Hand)) == n_hands


def test_body_over_the_hand_limit_and_wrong_media_type(env):
    client, _, app = env
    _assert_problem(_post_zip(client, b"PK\x03\x04" + b"\0" * 2_000_001), 413, "upload-too-large")
    _assert_problem(client.post("/v1/hands", json={"urdf": "x"}), 415, "unsupported-media-type")
    assert _n_uploaded(app) == 0


def test_multipart_file_count_is_limited_while_parsing(env):
    client, _, app = env
    parts = [("files", (name, data)) for name, data in tiny_hand_files().items()]
    parts += [("files", (f"notes/n{i}.txt", b"x")) for i in range(8)]  # 11 parts, the limit is 8
    _assert_problem(client.post("/v1/hands", files=parts), 413, "hand-package-too-large")
    assert _n_uploaded(app) == 0

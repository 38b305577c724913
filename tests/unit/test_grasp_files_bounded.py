"""Grasp-file uploads are parsed in a bounded child (service.api.bounded_child), never in the API process: malformed
HDF5, declared-enormous datasets, too many grasps, a timeout and the memory limit each give their problem+json and
store nothing (SQLite and PostgreSQL); the shared child machinery maps each way a child fails to one exception."""

from __future__ import annotations

import json
import os
import time

import h5py
import numpy as np
import pytest
import sqlalchemy as sa
from fastapi.testclient import TestClient

from db.models import GraspFile
from service.api.bounded_child import ChildDied, ChildOutOfMemory, ChildRaised, ChildTimeout, run_bounded
from service.app import create_app
from service.grasp_parse import MAX_GRASPS, InvalidGraspFile, parse_grasp_file_bounded
from sim.grasp_io import write_grasps
from tests.physics.known_grasps import JAW_TOP_PINCH_BOX
from tests.unit.test_api_surface import PROBLEM, RecordingExecutor
from worker.settings import Settings

_POSE = np.eye(4).tolist()


# ---------------------------------------------------------------------------------------------- the machinery
def test_bounded_child_returns_the_value():
    assert run_bounded(divmod, (7, 2), memory_bytes=256 << 20, timeout_s=30, name="t") == (3, 1)


def test_bounded_child_failures_are_typed():
    with pytest.raises(ChildTimeout):
        run_bounded(time.sleep, (30,), memory_bytes=256 << 20, timeout_s=0.5, name="t")
    with pytest.raises(ChildOutOfMemory):
        run_bounded(bytearray, (2 << 30,), memory_bytes=128 << 20, timeout_s=30, name="t")
    with pytest.raises(ChildDied) as died:
        run_bounded(os.abort, (), memory_bytes=256 << 20, timeout_s=30, name="t")
    assert died.value.exitcode is not None and died.value.exitcode < 0  # SIGABRT
    with pytest.raises(ChildRaised) as raised:
        run_bounded(int, ("not a number",), memory_bytes=256 << 20, timeout_s=30, name="t")
    assert raised.value.message.startswith("ValueError")


# ------------------------------------------------------------------------------------------------ the upload
def _json(n: int) -> bytes:
    return json.dumps([{"pose": _POSE} for _ in range(n)]).encode()


def _h5(tmp_path, build) -> bytes:
    path = tmp_path / "g.h5"
    with h5py.File(path, "w") as fh:
        build(fh)
    return path.read_bytes()


def _huge_transforms(fh) -> None:
    # declared (10^9, 4, 4) float64 = 128 GB; chunked and never written, so the file is a few KB
    fh.create_dataset("grasps/transforms", shape=(10**9, 4, 4), dtype="f8", chunks=(1, 4, 4))


def _huge_quality(fh) -> None:
    fh["grasps/transforms"] = np.eye(4)[None]
    fh.create_dataset("grasps/qualities/flex/object_in_gripper", shape=(10**10,), dtype="i8", chunks=(1024,))


def _transforms_group(fh) -> None:
    fh.create_group("grasps/transforms")


@pytest.fixture(params=["sqlite", "postgresql"])
def database_url(request, tmp_path):
    if request.param == "sqlite":
        yield f"sqlite:///{tmp_path}/grasps.db"
    else:
        yield request.getfixturevalue("pg_url")


def _client(tmp_path, url: str, **extra):
    settings = Settings(
        database_url=url,
        redis_url=None,
        max_upload_bytes=20 << 20,
        cache_dir=tmp_path / "cache",
        local_workers=1,
        **extra,
    )
    return TestClient(create_app(settings, executor=RecordingExecutor(), dashboard=False))


def _upload(client, data: bytes, name: str):
    return client.post("/v1/grasp-files", files={"file": (name, data)})


def _problem(r, status: int, defect: str | tuple[str, ...]) -> dict:
    assert r.status_code == status, r.text
    assert r.headers["content-type"].startswith(PROBLEM)
    body = r.json()
    assert body["type"] == "urn:graspset:problem:invalid-grasp-file", body
    assert body["defect"] in ((defect,) if isinstance(defect, str) else defect), body
    assert body["detail"]
    return body


def _stored(client) -> int:
    with client.app.state.db.session() as s:
        return int(s.scalar(sa.select(sa.func.count()).select_from(GraspFile)) or 0)


def test_hostile_grasp_files_are_refused_and_nothing_is_stored(tmp_path, database_url):
    with _client(tmp_path, database_url) as client:
        cases = {
            "garbage after the HDF5 signature": (b"\x89HDF\r\n\x1a\n" + os.urandom(4000), "g.h5", "unreadable"),
            "declared 10^9 transforms": (_h5(tmp_path, _huge_transforms), "g.h5", "too-many-grasps"),
            "declared 10^10 quality flags": (_h5(tmp_path, _huge_quality), "g.h5", "too-many-grasps"),
            "transforms is a group": (_h5(tmp_path, _transforms_group), "g.h5", "bad-grasp"),
            "too many JSON grasps": (_json(MAX_GRASPS + 1), "g.json", "too-many-grasps"),
            "JSON nested past the recursion limit": (b"[" * 200_000 + b"]" * 200_000, "g.json", "unreadable"),
        }
        for what, (data, name, defect) in cases.items():
            t = time.perf_counter()
            body = _problem(_upload(client, data, name), 422, defect)
            assert time.perf_counter() - t < 20, what
            assert "/tmp" not in body["detail"], (what, body)  # names the upload, never the parser's temporary file
        body = _problem(_upload(client, cases["declared 10^9 transforms"][0], "g.h5"), 422, "too-many-grasps")
        assert "(1000000000, 4, 4)" in body["detail"] and f"at most {MAX_GRASPS} grasps" in body["detail"]
        assert _stored(client) == 0
        # the normal path still works, in the same process, after all that
        good = tmp_path / "good.h5"
        write_grasps(good, [JAW_TOP_PINCH_BOX] * 3, object_scale=0.5)
        r = _upload(client, good.read_bytes(), "good.h5")
        assert r.status_code == 201, r.text
        assert (r.json()["format"], r.json()["n_grasps"], r.json()["object_scale"]) == ("acronym", 3, 0.5)
        r = _upload(client, _json(2), "good.json")
        assert r.status_code == 201 and r.json()["n_grasps"] == 2, r.text
        assert _stored(client) == 2


def test_a_parse_past_the_time_limit_is_a_422_and_nothing_is_stored(tmp_path, database_url):
    with _client(tmp_path, database_url, upload_parse_timeout_s=0.001) as client:
        _problem(_upload(client, _json(5), "g.json"), 422, "parse-timeout")
        assert _stored(client) == 0


def test_a_parse_past_the_memory_limit_is_a_413_and_nothing_is_stored(tmp_path, database_url):
    """MAX_GRASPS grasps (allowed) need far more than 64 MiB once built: the child runs out, the API does not."""
    with _client(tmp_path, database_url, upload_parse_memory_bytes=64 << 20) as client:
        _problem(_upload(client, _json(MAX_GRASPS), "g.json"), 413, ("parse-memory-limit", "parser-died"))
        assert _stored(client) == 0


def test_bounded_parse_gives_what_the_in_process_parse_gives(tmp_path):
    from service.grasp_parse import parse_grasp_file

    good = tmp_path / "good.h5"
    write_grasps(good, [JAW_TOP_PINCH_BOX] * 2, object_scale=0.5)
    data = good.read_bytes()
    assert parse_grasp_file_bounded(data, "good.h5") == parse_grasp_file(data, "good.h5")
    with pytest.raises(InvalidGraspFile) as e:
        parse_grasp_file_bounded(b"", "x.json")
    assert e.value.defect == "empty"


def test_a_parser_that_crashes_is_a_413_parser_died(monkeypatch, tmp_path):
    """A reader that kills its process (here: the real bounded child running ``os.abort`` in place of the reader, as
    a segfaulting C library would) is a 413 ``parser-died`` problem, and nothing is stored."""
    import service.grasp_parse as grasp_parse

    def crashing(fn, args, **limits):
        return run_bounded(os.abort, (), **limits)

    monkeypatch.setattr(grasp_parse, "run_bounded", crashing)
    with _client(tmp_path, f"sqlite:///{tmp_path}/grasps.db") as client:
        body = _problem(_upload(client, _json(2), "g.json"), 413, "parser-died")
        assert "exit code -6" in body["detail"]  # SIGABRT
        assert _stored(client) == 0

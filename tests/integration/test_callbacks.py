"""Job-completion callbacks against a real local HTTP receiver (SQLite and PostgreSQL): refused at submit unless the
host is allowed, POSTed the job's final JSON when the job ends (canceled, failed), retried with backoff through
errors, given up after the configured attempts, signed when a secret is set, delivered by the next API process to
start when the job ended while none ran, and sent once when two processes poll the same table."""

from __future__ import annotations

import hashlib
import hmac
import json
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import pytest
from fastapi.testclient import TestClient

from db import queries
from service.app import create_app
from tests.conftest import make_box
from tests.unit.test_api_surface import RecordingExecutor, _stl
from worker.errors import job_problem
from worker.settings import Settings


class Receiver:
    """A loopback HTTP server that records every POST and answers with the next of ``statuses`` (then 200)."""

    def __init__(self, statuses=(), delay_s: float = 0.0) -> None:
        self.statuses = list(statuses)
        self.delay_s = delay_s  # seconds before each answer
        self.calls: list[dict] = []
        outer = self

        class Handler(BaseHTTPRequestHandler):
            def do_POST(self):  # noqa: N802 - the stdlib's name
                raw = self.rfile.read(int(self.headers["Content-Length"]))
                outer.calls.append(
                    {"path": self.path, "headers": dict(self.headers), "raw": raw, "t": time.monotonic()}
                )
                status = outer.statuses.pop(0) if outer.statuses else 200
                time.sleep(outer.delay_s)
                self.send_response(status)
                self.send_header("Content-Length", "2")
                self.end_headers()
                self.wfile.write(b"ok")

            def log_message(self, *args):
                pass

        self.server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.url = f"http://127.0.0.1:{self.server.server_address[1]}"
        threading.Thread(target=self.server.serve_forever, daemon=True).start()

    def close(self):
        self.server.shutdown()
        self.server.server_close()


@pytest.fixture()
def receiver():
    r = Receiver()
    yield r
    r.close()


@pytest.fixture(params=["sqlite", "postgres"])
def make_api(request, tmp_path):
    url = f"sqlite:///{tmp_path}/cb.db" if request.param == "sqlite" else request.getfixturevalue("pg_url")
    clients = []

    def make(**extra):
        settings = Settings(
            database_url=url,
            redis_url=None,
            cache_dir=tmp_path / "cache",
            callback_allowed_hosts=["127.0.0.1"],
            callback_poll_interval_s=0.05,
            callback_backoff_base_s=0.1,
            callback_backoff_cap_s=0.4,
            callback_timeout_s=5,
            **extra,
        )
        client = TestClient(create_app(settings, executor=RecordingExecutor(), dashboard=False))
        client.__enter__()
        clients.append(client)
        oid = client.post(
            "/v1/objects", files={"file": ("box.stl", _stl(make_box()))}, data={"units": "m", "mass_kg": "0.175"}
        ).json()["id"]
        return client, oid

    yield make
    for c in clients:
        c.__exit__(None, None, None)


def _wait(predicate, timeout_s=20.0):
    deadline = time.monotonic() + timeout_s
    while not predicate():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.05)


def _body(oid, url):
    return {"object_id": oid, "hand": "barrett", "sampling": {"n_candidates": 2}, "callback_url": url}


def test_callback_hosts_outside_the_allow_list_are_refused_at_submit(make_api):
    client, oid = make_api()
    for url in (
        "http://example.org/hook",
        "ftp://127.0.0.1/x",
        "http://user:pw@127.0.0.1/x",
        "http://127.0.0.1:99999/",
    ):
        r = client.post("/v1/jobs", json=_body(oid, url))
        assert r.status_code == 422, (url, r.text)
        assert r.headers["content-type"].startswith("application/problem+json")
        assert r.json()["type"] == "urn:graspset:problem:callback-url-not-allowed", r.json()
    assert client.get("/v1/jobs").json()["count"] == 0  # nothing stored


def test_the_final_job_json_is_posted_once_when_the_job_is_canceled(make_api, receiver):
    client, oid = make_api(callback_secret="s3cret")
    r = client.post("/v1/jobs", json=_body(oid, f"{receiver.url}/done?k=1"))
    assert r.status_code == 202, r.text
    job_id = r.json()["id"]
    time.sleep(0.3)
    assert receiver.calls == []  # not while the job is queued
    assert client.delete(f"/v1/jobs/{job_id}").status_code == 200
    _wait(lambda: client.get(f"/v1/jobs/{job_id}").json()["callback"]["state"] == "delivered")
    time.sleep(0.3)
    assert len(receiver.calls) == 1
    call = receiver.calls[0]
    body = json.loads(call["raw"])
    assert call["path"] == "/done?k=1" and body["id"] == job_id and body["status"] == "canceled"
    assert body["settings"]["callback_url"] == f"{receiver.url}/done?k=1"
    assert call["headers"]["X-Graspset-Job-Id"] == job_id and call["headers"]["X-Graspset-Delivery-Attempt"] == "1"
    expected = hmac.new(b"s3cret", call["raw"], hashlib.sha256).hexdigest()
    assert call["headers"]["X-Graspset-Signature"] == f"sha256={expected}"
    cb = client.get(f"/v1/jobs/{job_id}").json()["callback"]
    assert (cb["attempts"], cb["last_status"], cb["last_error"]) == (1, 200, None) and cb["delivered_at"]


def test_failed_deliveries_are_retried_with_backoff_then_given_up(make_api, receiver):
    client, oid = make_api(callback_max_attempts=3)
    receiver.statuses = [500, 503]  # then 200
    job_id = client.post("/v1/jobs", json=_body(oid, receiver.url)).json()["id"]
    with client.app.state.db.write() as s:  # the job fails (as a worker would record it)
        queries.mark_job_failed(s, job_id, job_problem("job failed", 500, "chunk 0 failed: boom"))
    _wait(lambda: client.get(f"/v1/jobs/{job_id}").json()["callback"]["state"] == "delivered")
    assert len(receiver.calls) == 3
    assert [c["headers"]["X-Graspset-Delivery-Attempt"] for c in receiver.calls] == ["1", "2", "3"]
    gaps = [b["t"] - a["t"] for a, b in zip(receiver.calls, receiver.calls[1:])]
    assert gaps[0] >= 0.05 and gaps[1] >= 0.1  # base 0.1 s then 0.2 s, each ×U(½, 1)
    assert json.loads(receiver.calls[-1]["raw"])["error"]["detail"] == "chunk 0 failed: boom"

    receiver.statuses = [500] * 5
    job2 = client.post("/v1/jobs", json=_body(oid, receiver.url)).json()["id"]
    client.delete(f"/v1/jobs/{job2}")
    _wait(lambda: client.get(f"/v1/jobs/{job2}").json()["callback"]["state"] == "failed")
    cb = client.get(f"/v1/jobs/{job2}").json()["callback"]
    assert cb["attempts"] == 3 and cb["last_status"] == 500 and cb["last_error"].startswith("HTTP 500")
    assert len(receiver.calls) == 6


def test_an_unreachable_receiver_is_an_error_to_retry_not_a_crash(make_api):
    client, oid = make_api(callback_max_attempts=2)
    job_id = client.post("/v1/jobs", json=_body(oid, "http://127.0.0.1:9/nothing-listens")).json()["id"]
    client.delete(f"/v1/jobs/{job_id}")
    _wait(lambda: client.get(f"/v1/jobs/{job_id}").json()["callback"]["state"] == "failed")
    cb = client.get(f"/v1/jobs/{job_id}").json()["callback"]
    assert cb["attempts"] == 2 and cb["last_status"] is None and "Connect" in cb["last_error"]


def _per_job(receiver) -> dict[str, int]:
    out: dict[str, int] = {}
    for call in receiver.calls:
        job_id = call["headers"]["X-Graspset-Job-Id"]
        out[job_id] = out.get(job_id, 0) + 1
    return out


def test_a_job_that_ended_while_no_api_ran_gets_its_callback_when_an_api_starts(make_api, receiver):
    """Durability: the callback lives in job_callbacks, not in the API's memory. The job is submitted, every API
    process stops, the job ends (as a worker records it), and the next API process to start delivers it, once."""
    client, oid = make_api()
    job_id = client.post("/v1/jobs", json=_body(oid, receiver.url)).json()["id"]
    db = client.app.state.db
    client.__exit__(None, None, None)  # no API process runs from here: its dispatcher thread is stopped
    with db.write() as s:
        queries.mark_job_failed(s, job_id, job_problem("job failed", 500, "worker: boom"))
    time.sleep(0.5)
    assert receiver.calls == []  # nobody to send it
    client2, _ = make_api()  # a new API process on the same database
    _wait(lambda: client2.get(f"/v1/jobs/{job_id}").json()["callback"]["state"] == "delivered")
    time.sleep(0.5)
    assert _per_job(receiver) == {job_id: 1}
    assert json.loads(receiver.calls[0]["raw"])["error"]["detail"] == "worker: boom"


_SECOND_DISPATCHER = """
import sys, threading, time
from db.session import Database
from service.callbacks import deliver_due
from worker.settings import Settings
settings = Settings(database_url=sys.argv[1], redis_url=None, callback_allowed_hosts=["127.0.0.1"],
                    callback_poll_interval_s=0.02, callback_timeout_s=5)
db, made, stop = Database(sys.argv[1]), [0], threading.Event()
def loop():  # what CallbackDispatcher's thread does, counting the attempts this process made
    while not stop.wait(settings.callback_poll_interval_s):
        made[0] += deliver_due(db, settings)
thread = threading.Thread(target=loop)
thread.start()
print("ready", flush=True)
sys.stdin.read()  # until the test closes our stdin
stop.set()
thread.join()
print(made[0], flush=True)
"""


def test_two_api_processes_never_send_one_callback_twice(make_api, receiver):
    """A second process polls the same job_callbacks table (every 20 ms, the API every 50 ms) while 12 jobs end at
    once and the receiver takes 0.1 s per answer, so both are delivering at the same time: each callback is claimed
    by one of them (a guarded UPDATE on the attempt count) and POSTed exactly once."""
    import subprocess
    import sys

    receiver.delay_s = 0.1
    client, oid = make_api()
    url = client.app.state.settings.database_url
    other = subprocess.Popen(
        [sys.executable, "-c", _SECOND_DISPATCHER, url],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
        cwd=str(__import__("pathlib").Path(__file__).resolve().parents[2]),
    )
    try:
        assert other.stdout is not None and other.stdout.readline().strip() == "ready"
        jobs = [client.post("/v1/jobs", json=_body(oid, f"{receiver.url}/j{i}")).json()["id"] for i in range(12)]
        with client.app.state.db.write() as s:  # all end in one transaction: both dispatchers see them due at once
            for job_id in jobs:
                queries.mark_job_failed(s, job_id, job_problem("job failed", 500, "boom"))
        _wait(
            lambda: all(client.get(f"/v1/jobs/{j}").json()["callback"]["state"] == "delivered" for j in jobs),
            timeout_s=60,
        )
        time.sleep(1.0)  # a duplicate would arrive within the poll intervals
    finally:
        assert other.stdin is not None and other.stdout is not None
        other.stdin.close()
        other.wait(10)
    made_by_other = int(other.stdout.read().strip())
    assert other.returncode == 0
    assert 1 <= made_by_other < len(jobs)  # both processes delivered some: they really raced
    assert _per_job(receiver) == {j: 1 for j in jobs}
    assert all(client.get(f"/v1/jobs/{j}").json()["callback"]["attempts"] == 1 for j in jobs)

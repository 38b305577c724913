"""End to end in headless Chromium: what a new user of ``graspset serve`` sees.

The real app (``service.app.create_app``, embedded executor: SQLite + local worker processes, as ``graspset serve``
runs without Redis) serves on a loopback port; a generated box is uploaded and a small job submitted through the
REST API. The jobs page must show the job's progress rising without a reload, the job page the grasp table and a
rendered 3-D view made by the worker at finalize time, and the cancel button must cancel a second job — all with
no console errors. Screenshots: test-artifacts/e2e-*.png (and docs/screenshots/ when GRASPSET_UPDATE_SCREENSHOTS=1).
"""

from __future__ import annotations

import time

import httpx
import pytest

from tests.conftest import make_box
from tests.integration.service_data_helpers import wait_for
from tests.integration.test_browser_dashboard import Browser, ServerThread, canvas_nonwhite_fraction, chromium_or_skip

pytestmark = pytest.mark.browser

# Small enough for 2 shared cores: 6 candidates × (1 nominal + 2 perturbed) dynamic trials on a convex box (no
# decomposition). Early termination is off and the rule has no filter, so the set has 3 members whatever the scores.
JOB = {
    "hand": "barrett",
    "sampling": {"n_candidates": 6, "seed": 3},
    "uncertainty": {"n_samples": 2},
    "early_termination": {"enabled": False},
    "selection": {"rule": "DcU", "top_n": 3},
    "chunk_size": 1,
}


def test_real_job_end_to_end(tmp_path, artifacts_dir, monkeypatch):
    chromium_or_skip()
    # The local pool's processes read their settings from the environment: point them at this test's directories.
    monkeypatch.setenv("GRASPSET_DATA_DIR", str(tmp_path / "data"))
    monkeypatch.setenv("GRASPSET_CACHE_DIR", str(tmp_path / "cache"))
    for module in ("sim.trial", "sim.methods", "sim.sampler"):
        pytest.importorskip(module, reason=f"{module} is not in this build yet: no job can run")
    from service.app import create_app
    from worker.settings import Settings

    settings = Settings(
        database_url=f"sqlite:///{tmp_path}/serve.db",
        redis_url=None,
        data_dir=tmp_path / "data",
        cache_dir=tmp_path / "cache",
        local_workers=2,
    )
    app = create_app(settings)
    browser = Browser()
    try:
        with ServerThread(app) as server, httpx.Client(base_url=server.url, timeout=60) as api:
            stl = make_box().export(file_type="stl")
            r = api.post(
                "/v1/objects",
                files={"file": ("box.stl", stl, "model/stl")},
                data={"units": "m", "mass_kg": "0.2", "name": "box"},
            )
            assert r.status_code in (200, 201), r.text
            object_id = r.json()["id"]
            r = api.post("/v1/jobs", json={"object_id": object_id, **JOB})
            assert r.status_code == 202, r.text
            job_id = r.json()["id"]

            page = browser.page
            t0 = time.monotonic()
            page.goto(server.url + "/")
            row = f'tr[data-job-id="{job_id}"]'
            page.wait_for_selector(row)
            first = int(page.get_attribute(row, "data-candidates-done"))
            page.evaluate("() => { window.__noReload = 1; }")
            page.wait_for_function(
                f"() => parseInt(document.querySelector('{row}').getAttribute('data-candidates-done')) > {first}",
                timeout=300_000,
            )
            assert page.evaluate("() => window.__noReload") == 1
            browser.screenshot(artifacts_dir, "e2e-jobs-running.png")
            page.wait_for_function(
                f"() => document.querySelector('{row}').dataset.status === 'succeeded'", timeout=600_000
            )
            assert page.evaluate("() => window.__noReload") == 1
            assert page.get_attribute(row, "data-candidates-done") == "6"
            browser.screenshot(artifacts_dir, "e2e-jobs.png")
            print(f"job {job_id} succeeded {time.monotonic() - t0:.1f} s after the jobs page opened")

            job = api.get(f"/v1/jobs/{job_id}").json()
            gs_id = job["grasp_set_id"]
            n_members = api.get(f"/v1/grasp-sets/{gs_id}").json()["n_members"]
            assert n_members == 3
            # The worker renders the pictures right after it marks the job succeeded.
            wait_for(
                lambda: api.get(f"/dashboard/artefacts/{job_id}/1.glb").status_code == 200,
                180,
                poll_s=0.5,
                what="the rank-1 GLB",
            )
            wait_for(
                lambda: api.get(f"/dashboard/artefacts/{job_id}/{n_members}.png").status_code == 200,
                180,
                poll_s=0.5,
                what="the last thumbnail",
            )

            page.click(f"{row} a.job-link")
            page.wait_for_url(f"**/dashboard/jobs/{job_id}")
            assert page.locator("#grasp-table tbody tr").count() == n_members
            assert page.locator("img.thumb").count() == n_members
            page.wait_for_function("() => document.getElementById('viewer').dataset.rendered === '1'", timeout=60_000)
            assert int(page.get_attribute("#viewer", "data-meshes")) >= 3
            assert canvas_nonwhite_fraction(page) > 0.02
            for fmt in ("json", "csv"):
                href = page.get_attribute(f"a.dl-{fmt}", "href")
                assert api.get(href).status_code == 200
            browser.screenshot(artifacts_dir, "e2e-job.png")
            print(f"job page checked at {time.monotonic() - t0:.1f} s")

            # Cancel from the jobs page: a bigger job, canceled while queued or running.
            r = api.post("/v1/jobs", json={"object_id": object_id, **JOB, "sampling": {"n_candidates": 40, "seed": 4}})
            big = r.json()["id"]
            page.goto(server.url + "/dashboard")
            page.click(f'button.cancel[data-job-id="{big}"]')
            page.wait_for_function(
                f"() => document.querySelector('tr[data-job-id=\"{big}\"]').dataset.status === 'canceled'",
                timeout=120_000,
            )
            assert api.get(f"/v1/jobs/{big}").json()["status"] == "canceled"
            print(f"second job canceled at {time.monotonic() - t0:.1f} s")
            page.goto("about:blank")  # close the event stream before the server stops
        assert browser.errors == [], browser.errors
    finally:
        browser.close()

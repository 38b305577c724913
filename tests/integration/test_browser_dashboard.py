"""The dashboard in a real headless Chromium (Debian's ``chromium``, driven by Playwright).

1. ``test_live_progress_and_job_page``: jobs page while a job's DB counters advance (the rows the workers write) —
   the progress bar moves without a reload (SSE); then a finished job's page: the grasp table, thumbnails and the
   3-D view (a real GLB from ``sim.visual`` with the Barrett hand) render with no console errors.
2. ``test_real_job_end_to_end`` (in test_browser_job.py) runs an actual small job through the API.

Screenshots go to test-artifacts/ (and to docs/screenshots/ when GRASPSET_UPDATE_SCREENSHOTS=1).
"""

from __future__ import annotations

import io
import os
import shutil
import socket
import threading
import time
from datetime import UTC, datetime, timedelta
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from PIL import Image

CHROMIUM = os.environ.get("GRASPSET_CHROMIUM", "/usr/bin/chromium")
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]
DOCS_SCREENSHOTS = Path(__file__).resolve().parents[2] / "docs" / "screenshots"

pytestmark = pytest.mark.browser


def chromium_or_skip() -> str:
    if not (os.path.exists(CHROMIUM) and os.access(CHROMIUM, os.X_OK)):
        pytest.skip(f"no Chromium at {CHROMIUM}: install Debian's chromium (scripts/test.sh does) to run browser tests")
    pytest.importorskip("playwright.sync_api", reason="the playwright package is not installed")
    return CHROMIUM


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class ServerThread:
    """uvicorn serving ``app`` on a free loopback port in a background thread."""

    def __init__(self, app) -> None:
        import uvicorn

        self.port = free_port()
        # Open event streams would hold a graceful shutdown for their whole lifetime: cap the wait.
        self.server = uvicorn.Server(
            uvicorn.Config(
                app, host="127.0.0.1", port=self.port, log_level="warning", lifespan="on", timeout_graceful_shutdown=2
            )
        )
        self.thread = threading.Thread(target=self.server.run, daemon=True)

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def __enter__(self) -> ServerThread:
        self.thread.start()
        deadline = time.monotonic() + 30
        while not self.server.started:
            if time.monotonic() > deadline or not self.thread.is_alive():
                raise RuntimeError("uvicorn did not start")
            time.sleep(0.05)
        return self

    def __exit__(self, *exc) -> None:
        self.server.should_exit = True
        self.thread.join(timeout=15)


class Browser:
    """One Chromium page that records console errors and uncaught page errors."""

    def __init__(self) -> None:
        from playwright.sync_api import sync_playwright

        self._pw = sync_playwright().start()
        self.browser = self._pw.chromium.launch(executable_path=chromium_or_skip(), args=CHROMIUM_ARGS)
        self.page = self.browser.new_page(viewport={"width": 1400, "height": 1000})
        self.errors: list[str] = []
        self.page.on(
            "console", lambda m: self.errors.append(f"console.{m.type}: {m.text}") if m.type == "error" else None
        )
        self.page.on("pageerror", lambda e: self.errors.append(f"pageerror: {e}"))
        self.page.on(
            "requestfailed",
            lambda r: self.errors.append(f"requestfailed: {r.url}") if "/dashboard/events" not in r.url else None,
        )

    def screenshot(self, artifacts_dir: str, name: str) -> Path:
        path = Path(artifacts_dir) / name
        self.page.screenshot(path=str(path), full_page=True)
        if os.environ.get("GRASPSET_UPDATE_SCREENSHOTS"):
            # Refresh the committed copies only when asked, so a test run leaves the work tree clean.
            DOCS_SCREENSHOTS.mkdir(parents=True, exist_ok=True)
            shutil.copy(path, DOCS_SCREENSHOTS / name)
        return path

    def close(self) -> None:
        self.browser.close()
        self._pw.stop()


def canvas_nonwhite_fraction(page) -> float:
    """Share of the 3-D view's canvas pixels that are not the white background."""
    png = page.locator("#viewer canvas").screenshot()
    img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=int)
    return float(np.mean(np.any(img < 235, axis=2)))


def test_live_progress_and_job_page(tmp_path, artifacts_dir):
    chromium_or_skip()
    from fastapi import FastAPI
    from scipy.spatial.transform import Rotation

    from db.migrate import upgrade
    from db.models import Candidate, CandidateStatus, GraspSet, GraspSetMember, Hand, Job, JobStatus, Object
    from db.session import Database
    from service.dashboard import install
    from sim.geometry import make_pose, pose_to_pos_quat
    from sim.grasp import Grasp
    from sim.hands import get_hand
    from sim.objects import prepare_object
    from sim.visual import grasp_artefacts
    from tests.conftest import make_box
    from worker.artefacts import write_artefact

    url = f"sqlite:///{tmp_path}/browser.db"
    upgrade(url)
    db = Database(url)
    box = make_box()
    model = prepare_object(box, mass_kg=0.2, name="box")
    hand = get_hand("barrett")
    now = datetime.now(UTC)
    settings = {
        "uncertainty": {"n_samples": 20},
        "early_termination": {"stage2_samples": 10},
        "selection": {"rule": "DcU|DbU>=0.9", "top_n": 3},
    }
    with db.write() as s:
        obj = Object(
            sha256=model.sha256,
            name="box",
            mesh_bytes=box.export(file_type="ply"),
            mass_kg=0.2,
            volume_m3=float(box.volume),
            extents_m=box.extents.tolist(),
            T_world_obj=model.T_world_obj.tolist(),
        )
        h = s.query(Hand).filter_by(name="barrett").first() or Hand(name="barrett")
        s.add_all([obj, h])
        s.flush()
        running = Job(
            object_id=obj.id,
            hand_id=h.id,
            status=JobStatus.running,
            settings=settings,
            candidates_planned=20,
            candidates_done=2,
            stopped_nominal=2,
            trials_planned=420,
            trials_done=2,
            started_at=now - timedelta(seconds=5),
        )
        done = Job(
            object_id=obj.id,
            hand_id=h.id,
            status=JobStatus.succeeded,
            settings=settings,
            candidates_planned=6,
            candidates_done=6,
            stopped_nominal=2,
            stopped_stage2=1,
            ran_full=3,
            trials_planned=126,
            trials_done=2 + 11 + 63,
            started_at=now - timedelta(seconds=60),
            finished_at=now - timedelta(seconds=30),
        )
        s.add_all([running, done])
        s.flush()
        gs = GraspSet(
            job_id=done.id, object_id=obj.id, hand_id=h.id, rule={"rule": "DcU|DbU>=0.9", "top_n": 3}, n_members=3
        )
        s.add(gs)
        s.flush()
        poses = []
        for i in range(6):
            ang = 20.0 * i
            R = Rotation.from_euler("z", ang, degrees=True) * Rotation.from_euler("y", -90, degrees=True)
            T = make_pose(Rotation.from_euler("z", ang, degrees=True).apply([0.13, 0.0, 0.0]), R)
            p, q = pose_to_pos_quat(T)
            full = i >= 3
            c = Candidate(
                job_id=done.id,
                index=i,
                chunk_index=0,
                object_id=obj.id,
                hand_id=h.id,
                status=CandidateStatus.done,
                px=p[0],
                py=p[1],
                pz=p[2],
                qw=q[0],
                qx=q[1],
                qy=q[2],
                qz=q[3],
                pose=T.tolist(),
                joints={"spread": 0.0},
                trials_run=21 if full else 1,
                stopped_early=None if full else "nominal",
                db=1.0 if full else 0.0,
                dc=0.9 if full else 0.0,
                dbu=0.95 if full else None,
                dbu_se=0.02 if full else None,
                dcu=0.7 + 0.05 * i if full else None,
                dcu_se=0.03 if full else None,
            )
            s.add(c)
            s.flush()
            poses.append((c, T))
        for rank, (c, T) in enumerate(sorted(poses[3:], key=lambda ct: -ct[0].dcu), start=1):
            s.add(GraspSetMember(grasp_set_id=gs.id, rank=rank, candidate_id=c.id))
            art = grasp_artefacts(
                model,
                hand,
                Grasp(pose=T, joints={"spread": 0.0}),
                final_T_obj_hand=make_pose([-0.02, 0, 0]) @ T,
                final_joints={"spread": 0.0},
            )
            write_artefact(tmp_path, done.id, rank, "glb", art.glb)
            write_artefact(tmp_path, done.id, rank, "png", art.png)
        running_id, done_id = running.id, done.id

    app = FastAPI()
    app.state.db = db
    app.state.settings = SimpleNamespace(data_dir=tmp_path, redis_url=None, queue_name="graspset")
    install(app)
    browser = Browser()
    try:
        with ServerThread(app) as server:
            page = browser.page
            page.goto(server.url + "/dashboard")
            row = page.locator(f'tr[data-job-id="{running_id}"]')
            assert row.get_attribute("data-candidates-done") == "2"
            page.wait_for_function(
                "() => document.getElementById('live-state').textContent.includes('live')", timeout=15000
            )
            page.evaluate("() => { window.__noReload = 1; }")
            # The workers' progress lands in the DB; the page must follow without a reload.
            for done_now in (5, 9, 14):
                with db.write() as s:
                    j = s.get(Job, running_id)
                    j.candidates_done, j.stopped_nominal, j.ran_full = done_now, 2 + done_now // 3, done_now // 3
                    j.trials_done = 2 + done_now * 8
                page.wait_for_function(
                    f"() => document.querySelector('tr[data-job-id=\"{running_id}\"]')"
                    f".getAttribute('data-candidates-done') === '{done_now}'",
                    timeout=15000,
                )
            assert page.evaluate("() => window.__noReload") == 1
            widths = page.eval_on_selector_all(
                f'tr[data-job-id="{running_id}"] .seg', "els => els.map(e => parseFloat(e.style.width))"
            )
            # segments: pre-filter (none here), nominal, stage 2, full, failed
            assert widths[1] == pytest.approx(100 * (2 + 14 // 3) / 20) and widths[3] == pytest.approx(100 * 4 / 20)
            browser.screenshot(artifacts_dir, "dashboard-jobs.png")

            page.click(f'tr[data-job-id="{done_id}"] a.job-link')
            page.wait_for_url(f"**/dashboard/jobs/{done_id}")
            assert page.locator("#grasp-table tbody tr").count() == 3
            assert page.locator("img.thumb").count() == 3
            assert page.eval_on_selector_all(
                "img.thumb", "imgs => imgs.every(i => i.complete && i.naturalWidth === 200)"
            )
            page.wait_for_function("() => document.getElementById('viewer').dataset.rendered === '1'", timeout=30000)
            n_links = len(hand.link_names)
            assert int(page.get_attribute("#viewer", "data-meshes")) == 2 + 2 * n_links
            assert canvas_nonwhite_fraction(page) > 0.02
            # Rotate with the mouse (OrbitControls) and switch to rank 2: still renders.
            box_ = page.locator("#viewer canvas").bounding_box()
            page.mouse.move(box_["x"] + 200, box_["y"] + 200)
            page.mouse.down()
            page.mouse.move(box_["x"] + 300, box_["y"] + 230, steps=5)
            page.mouse.up()
            page.click('a.show3d[data-rank="2"]')
            page.wait_for_function(
                "() => document.getElementById('viewer-title').textContent === 'rank 2'", timeout=15000
            )
            page.wait_for_function("() => document.getElementById('viewer').dataset.rendered === '1'", timeout=15000)
            browser.screenshot(artifacts_dir, "dashboard-job.png")

            page.goto(server.url + f"/dashboard/jobs/{done_id}/grasps/1")
            page.wait_for_function("() => document.getElementById('viewer').dataset.rendered === '1'", timeout=30000)
            page.uncheck('input[data-group="pregrasp"]')
            assert canvas_nonwhite_fraction(page) > 0.02
            browser.screenshot(artifacts_dir, "dashboard-grasp-3d.png")

            page.goto(server.url + f"/dashboard/objects/{obj.id}")
            page.wait_for_function("() => document.getElementById('viewer').dataset.rendered === '1'", timeout=30000)
            assert page.get_attribute("#viewer", "data-meshes") == "1"
            browser.screenshot(artifacts_dir, "dashboard-object.png")
            page.goto("about:blank")  # close the event stream before the server stops
        assert browser.errors == [], browser.errors
    finally:
        browser.close()
        db.dispose()

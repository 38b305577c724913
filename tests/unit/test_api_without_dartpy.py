"""The API process must run without dartpy: build the app and use it in a subprocess where importing dartpy fails."""

from __future__ import annotations

import subprocess
import sys
import textwrap


def test_api_runs_with_dartpy_unimportable(tmp_path):
    script = textwrap.dedent(f"""
        import io, sys
        sys.modules["dartpy"] = None          # any `import dartpy` now raises ImportError
        import trimesh
        from fastapi.testclient import TestClient
        from service.app import create_app
        from worker.settings import Settings

        settings = Settings(database_url="sqlite:///{tmp_path}/nodart.db", redis_url=None,
                            cache_dir="{tmp_path}/cache", local_workers=1)
        with TestClient(create_app(settings, dashboard=False)) as c:
            assert c.get("/healthz").json()["executor"] == "local"
            buf = io.BytesIO()
            trimesh.creation.box(extents=(0.05, 0.06, 0.07)).export(buf, file_type="stl")
            r = c.post("/v1/objects", files={{"file": ("b.stl", buf.getvalue())}},
                       data={{"units": "m", "mass_kg": "0.1"}})
            assert r.status_code == 201, r.text
            r = c.post("/v1/jobs", json={{"object_id": r.json()["id"], "hand": "barrett",
                                          "sampling": {{"n_candidates": 1}}, "uncertainty": {{"n_samples": 1}}}})
            assert r.status_code == 202, r.text
            assert c.delete(r.headers["location"]).json()["status"] == "canceled"
        loaded = sorted(m for m in sys.modules if m.startswith(("sim.engine", "sim.trial", "rq.worker")))
        assert "sim.engine" not in sys.modules and "sim.trial" not in sys.modules, loaded
        print("ok")
    """)
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and out.stdout.strip().endswith("ok"), out.stderr[-3000:]

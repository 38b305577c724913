"""The malformed-upload corpus (issue 10) against a real ``graspset serve`` subprocess: every upload is a 4xx
problem+json naming a defect, nothing is stored, the server stays healthy, and its peak RSS grows < 200 MB.
The summary (one line per upload) goes to test-artifacts/malformed_corpus.json."""

from __future__ import annotations

import json
import time
from pathlib import Path

import httpx
import pytest

from .malformed_corpus import corpus
from .service_data_helpers import serving

ROOT = Path(__file__).resolve().parents[2]
MAX_UPLOAD = 8 * 1024 * 1024


def _vm(pid: int, key: str) -> int:
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith(key + ":"):
                return int(line.split()[1]) * 1024
    return 0


@pytest.fixture()
def server(tmp_path):
    with serving(
        tmp_path,
        f"sqlite:///{tmp_path}/c.db",
        {
            "GRASPSET_LOCAL_WORKERS": "1",
            "GRASPSET_MAX_UPLOAD_BYTES": str(MAX_UPLOAD),
            "GRASPSET_UPLOAD_PARSE_MEMORY_BYTES": str(512 << 20),
            "GRASPSET_UPLOAD_PARSE_TIMEOUT_S": "20",
        },
    ) as served:
        yield served


def test_malformed_corpus_is_refused_cleanly(server, box_mesh):
    import io

    base, proc = server
    client = httpx.Client(base_url=base, timeout=60)
    # Warm the upload path with one valid mesh (forkserver start, trimesh imports) before measuring.
    buf = io.BytesIO()
    box_mesh.export(buf, file_type="stl")
    r = client.post("/v1/objects", files={"file": ("warm.stl", buf.getvalue())}, data={"units": "m", "mass_kg": "0.1"})
    assert r.status_code == 201, r.text
    n_before = client.get("/v1/objects").json()["count"]
    rss0, hwm0 = _vm(proc.pid, "VmRSS"), _vm(proc.pid, "VmHWM")
    items = corpus()
    items.append(("body over the upload limit", "big.stl", b"\0" * (MAX_UPLOAD + 1), {"units": "m", "mass_kg": "1"}))
    rows, bad = [], []
    t0 = time.monotonic()
    for name, filename, data, form in items:
        t = time.monotonic()
        r = client.post("/v1/objects", files={"file": (filename, data)}, data=form)
        ms = (time.monotonic() - t) * 1000
        ok = 400 <= r.status_code < 500 and r.headers.get("content-type", "").startswith("application/problem+json")
        body = r.json() if ok else {}
        rows.append(
            {
                "upload": name,
                "bytes": len(data),
                "status": r.status_code,
                "defect": body.get("defect") or body.get("type", "").rsplit(":", 1)[-1],
                "ms": round(ms),
            }
        )
        if not ok:
            bad.append((name, r.status_code, r.text[:300]))
    elapsed = time.monotonic() - t0
    health = client.get("/healthz")
    n_after = client.get("/v1/objects").json()["count"]
    hwm1, rss1 = _vm(proc.pid, "VmHWM"), _vm(proc.pid, "VmRSS")
    summary = {
        "uploads": len(items),
        "refused_4xx_problem": len(items) - len(bad),
        "stored": n_after - n_before,
        "api_peak_rss_growth_mb": round((hwm1 - hwm0) / 2**20, 1),
        "api_rss_growth_mb": round((rss1 - rss0) / 2**20, 1),
        "elapsed_s": round(elapsed, 1),
        "healthy_after": health.status_code == 200,
        "rows": rows,
    }
    out = ROOT / "test-artifacts"
    out.mkdir(exist_ok=True)
    (out / "malformed_corpus.json").write_text(json.dumps(summary, indent=1))
    print(json.dumps({k: v for k, v in summary.items() if k != "rows"}))
    for row in rows:
        print(f"  {row['status']} {row['defect']:<22} {row['ms']:>6} ms  {row['upload']}")
    assert len(items) >= 40
    assert not bad, bad
    assert n_after == n_before, "a malformed upload was stored"
    assert health.status_code == 200 and proc.poll() is None
    assert hwm1 - hwm0 < 200 * 2**20, summary

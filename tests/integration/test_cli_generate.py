"""`graspset generate` as a subprocess on a SQLite file with local worker processes (no Redis): a small whole job
with --json, the table output, and invalid meshes (one line naming the defect, exit 2, nothing stored)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import sqlalchemy as sa

from db.models import Candidate, GraspSetMember, Job, Object


def _run(args, cwd, timeout=600):
    env = {k: v for k, v in os.environ.items() if not k.startswith("GRASPSET_")}
    env["GRASPSET_CACHE_DIR"] = str(cwd / "cache")
    return subprocess.run(
        [sys.executable, "-m", "service", *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout
    )


def test_generate_json_on_sqlite(tmp_path, mug_mesh):
    mesh = tmp_path / "mug.stl"
    mug_mesh.export(mesh)
    url = f"sqlite:///{tmp_path}/gen.db"
    out = _run(
        [
            "generate",
            str(mesh),
            "--mass",
            "0.08",
            "--hand",
            "barrett",
            "--candidates",
            "2",
            "--samples",
            "2",
            "--seed",
            "5",
            "--workers",
            "2",
            "--chunk-size",
            "1",
            "--db",
            url,
            "--json",
            "--progress-every",
            "1",
        ],
        tmp_path,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    # the cost estimate before the job, and plain progress lines (stderr is a pipe here, not a terminal)
    assert "estimate: 2 candidates × (1 + 2) trials = 6 trials at most" in out.stderr
    assert " per trial (measured on " in out.stderr
    progress = [ln for ln in out.stderr.splitlines() if ln.startswith("graspset: job ")]
    assert progress and " succeeded: 2/2 candidates" in progress[-1], out.stderr[-3000:]
    result = json.loads(out.stdout)
    assert set(result) >= {"job_id", "grasp_set", "counts", "wall_time_s"}
    assert result["status"] == "succeeded" and result["wall_time_s"] > 0
    counts = result["counts"]
    assert counts["candidates_planned"] == 2 and counts["candidates_done"] == 2
    assert (
        counts["stopped_prefilter"]
        + counts["stopped_nominal"]
        + counts["stopped_stage2"]
        + counts["ran_full"]
        + counts["candidates_failed"]
    ) == 2
    assert 2 - counts["stopped_prefilter"] <= counts["trials_done"] <= counts["trials_planned"] == 2 * (1 + 2)
    ranks = [g["rank"] for g in result["grasp_set"]]
    assert ranks == list(range(1, len(ranks) + 1)) and len(ranks) <= 30
    for g in result["grasp_set"]:
        assert len(g["pose"]["position_m"]) == 3 and len(g["pose"]["quaternion_wxyz"]) == 4

    # What it printed is what is stored: one job, one candidate row per index, the members it listed.
    engine = sa.create_engine(url)
    with engine.connect() as conn:
        assert conn.scalar(sa.select(sa.func.count()).select_from(Job)) == 1
        assert conn.scalar(sa.select(sa.func.count()).select_from(Object)) == 1
        idx = conn.scalars(sa.select(Candidate.index).where(Candidate.job_id == result["job_id"])).all()
        assert sorted(idx) == list(range(2))
        # Every candidate carries its provenance, and after evaluation the pre-filter's verdict.
        for prov, stopped in conn.execute(
            sa.select(Candidate.provenance, Candidate.stopped_early).where(Candidate.job_id == result["job_id"])
        ):
            assert prov["sampler"] == "openrave" and len(prov["approach"]) == 3 and "roll_rad" in prov
            assert prov["prefilter"]["passed"] is (stopped != "prefilter")
        assert conn.scalar(sa.select(Job.stopped_prefilter)) == sum(
            1 for s in conn.scalars(sa.select(Candidate.stopped_early)) if s == "prefilter"
        )
        assert conn.scalar(sa.select(sa.func.count()).select_from(GraspSetMember)) == len(ranks)
    engine.dispose()

    assert result["explanation"] is None or result["explanation"]["grasp_set_size"] == len(ranks) < 30

    # The same command again reuses the object and prints the table form; a rule nothing can pass gives an empty
    # grasp set, explained (counts per stage, best scores, hints) under the table, with the measure legend.
    table = _run(
        [
            "generate",
            str(mesh),
            "--mass",
            "0.08",
            "--hand",
            "barrett",
            "--candidates",
            "1",
            "--samples",
            "1",
            "--workers",
            "1",
            "--db",
            url,
            "--rule",
            "DcU|DbU>=1.5",
        ],
        tmp_path,
    )
    assert table.returncode == 0, table.stderr[-3000:]
    assert "stored in sqlite:///" in table.stdout and "succeeded" in table.stdout and "grasp set" in table.stdout
    text = " ".join(table.stdout.split())
    assert "No grasp passed the rule 'DcU|DbU>=1.5'" in text and "best scores seen:" in text, table.stdout
    assert "hint: " in text and "a drop scores C ≈ 0.5" in text
    listed = _run(["jobs", "--db", url, "--json"], tmp_path)
    assert len(json.loads(listed.stdout)) == 2


def test_generate_invalid_mesh_exits_2(tmp_path):
    url = f"sqlite:///{tmp_path}/bad.db"
    cases = {
        "empty.stl": b"",
        "garbage.stl": b"\x00not a mesh\x01" * 30,
        "nan.obj": b"v nan 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n",
    }
    for name, data in cases.items():
        (tmp_path / name).write_bytes(data)
        out = _run(
            ["generate", str(tmp_path / name), "--mass", "0.1", "--hand", "barrett", "--db", url], tmp_path, timeout=120
        )
        assert out.returncode == 2, (name, out.stderr)
        lines = out.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("graspset: error: invalid mesh") and "(" in lines[0], lines
    engine = sa.create_engine(url)
    with engine.connect() as conn:
        assert conn.scalar(sa.select(sa.func.count()).select_from(Object)) == 0
        assert conn.scalar(sa.select(sa.func.count()).select_from(Job)) == 0
    engine.dispose()
    out = _run(
        ["generate", str(tmp_path / "missing.stl"), "--mass", "0.1", "--hand", "barrett", "--db", url],
        tmp_path,
        timeout=60,
    )
    assert out.returncode == 2 and "no such mesh file" in out.stderr


def test_generate_asks_before_a_long_job_on_a_terminal(tmp_path, mug_mesh):
    """On a terminal, a job estimated past the threshold (the paper's 1000 × 100 here) waits for a yes; "n" starts
    nothing. `script` provides the pseudo-terminal; skipped where it is not installed."""
    import shlex
    import shutil

    import pytest

    if shutil.which("script") is None:
        pytest.skip("no `script` command to run generate on a pseudo-terminal")
    mesh = tmp_path / "mug.stl"
    mug_mesh.export(mesh)
    url = f"sqlite:///{tmp_path}/ask.db"
    cmd = shlex.join(
        [sys.executable, "-m", "service", "generate", str(mesh), "--mass", "0.08", "--hand", "barrett", "--db", url]
    )
    env = {k: v for k, v in os.environ.items() if not k.startswith("GRASPSET_")}
    env["GRASPSET_CACHE_DIR"] = str(tmp_path / "cache")
    out = subprocess.run(
        ["script", "-qec", cmd, "/dev/null"],
        input="n\n",
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert "101000 trials at most" in out.stdout and "Start it? [y/N]" in out.stdout, out.stdout[-2000:]
    assert "not started (pass --yes" in out.stdout and out.returncode == 1
    engine = sa.create_engine(url)
    with engine.connect() as conn:
        assert conn.scalar(sa.select(sa.func.count()).select_from(Job)) == 0
    engine.dispose()

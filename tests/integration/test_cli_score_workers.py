"""``graspset score --workers N`` (as a subprocess, like ``generate``'s tests): the grasp file scored as a refinement
job on local worker processes gives the rows of the in-process ``score`` (same seed, same numbers, file order),
stored in the given database; bad input still exits 2 with one line naming the defect."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from db import queries
from tests.conftest import make_box
from tests.physics.known_grasps import BARRETT_GRASP_SETS, BARRETT_TOP_BOX
from worker.runtime import get_database

COMPARED = ("index", "dbu", "dcu", "dbu_se", "dcu_se", "trials_run", "stopped_early", "db", "dc", "p_success")


def _run(argv: list[str], cwd) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if not k.startswith("GRASPSET_")}
    env["GRASPSET_CACHE_DIR"] = str(cwd / "cache")
    return subprocess.run(
        [sys.executable, "-m", "service", *argv], cwd=cwd, env=env, capture_output=True, text=True, timeout=500
    )


def _score(argv: list[str], cwd) -> list[dict]:
    out = _run(argv, cwd)
    assert out.returncode == 0, out.stderr[-3000:]
    return json.loads(out.stdout)


def test_score_on_workers_matches_the_in_process_score(tmp_path):
    make_box().export(tmp_path / "box.stl")
    grasps = [BARRETT_GRASP_SETS["box"][2], BARRETT_TOP_BOX, BARRETT_GRASP_SETS["box"][1]]
    (tmp_path / "g.json").write_text(json.dumps([g.to_json() for g in grasps]))
    base = ["score", str(tmp_path / "box.stl"), "--mass", "0.175", "--hand", "barrett"]
    base += ["--grasps", str(tmp_path / "g.json"), "--samples", "3", "--seed", "5", "--json"]
    here = _score(base, tmp_path)
    url = f"sqlite:///{tmp_path}/score.db"
    pooled = _score([*base, "--workers", "2", "--db", url], tmp_path)
    assert [{k: r[k] for k in COMPARED} for r in pooled] == [{k: r[k] for k in COMPARED} for r in here]
    for a, b in zip(pooled, here):
        assert (a["p_success_ci95"] is None) == (b["p_success_ci95"] is None)
        assert a["p_success_ci95"] is None or a["p_success_ci95"] == pytest.approx(b["p_success_ci95"])
    with get_database(url).session() as s:
        (job,) = queries.list_jobs(s)
        assert job.status.value == "succeeded" and job.settings["grasp_file"]["limit"] is None
    limited = _score([*base, "--workers", "2", "--db", url, "--limit", "1"], tmp_path)
    assert [r["index"] for r in limited] == [0] and limited[0]["dbu"] == here[0]["dbu"]


def test_score_on_workers_refuses_bad_input_with_exit_2(tmp_path):
    make_box().export(tmp_path / "box.stl")
    (tmp_path / "bad.json").write_text(json.dumps([{"pose": [[1, 0], [0, 1]]}]))
    argv = ["score", str(tmp_path / "box.stl"), "--mass", "0.175", "--hand", "barrett", "--workers", "2"]
    argv += ["--db", f"sqlite:///{tmp_path}/bad.db"]
    out = _run([*argv, "--grasps", str(tmp_path / "bad.json")], tmp_path)
    assert out.returncode == 2 and "invalid grasp" in out.stderr, out.stderr
    (tmp_path / "ok.json").write_text(json.dumps([BARRETT_TOP_BOX.to_json()]))
    out = _run([*argv, "--grasps", str(tmp_path / "ok.json"), "--rest", "stable"], tmp_path)
    assert out.returncode == 2 and "--rest stable" in out.stderr, out.stderr

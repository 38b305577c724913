"""``graspset score --workers N``: the grasp file scored as a refinement job on local worker processes gives the rows
of the in-process ``score`` (same seed, same numbers, file order), stored in the given database; bad input still
exits 2 with one line naming the defect."""

from __future__ import annotations

import json

import pytest

from db import queries
from service.cli import main
from tests.conftest import make_box
from tests.physics.known_grasps import BARRETT_GRASP_SETS, BARRETT_TOP_BOX
from worker.runtime import get_database

COMPARED = ("index", "dbu", "dcu", "dbu_se", "dcu_se", "trials_run", "stopped_early", "db", "dc", "p_success")


def _score(capsys, argv: list[str]) -> list[dict]:
    assert main(argv) == 0
    return json.loads(capsys.readouterr().out)


def test_score_on_workers_matches_the_in_process_score(tmp_path, capsys):
    make_box().export(tmp_path / "box.stl")
    grasps = [BARRETT_GRASP_SETS["box"][2], BARRETT_TOP_BOX, BARRETT_GRASP_SETS["box"][1]]
    (tmp_path / "g.json").write_text(json.dumps([g.to_json() for g in grasps]))
    base = ["score", str(tmp_path / "box.stl"), "--mass", "0.175", "--hand", "barrett"]
    base += ["--grasps", str(tmp_path / "g.json"), "--samples", "3", "--seed", "5", "--json"]
    here = _score(capsys, base)
    url = f"sqlite:///{tmp_path}/score.db"
    pooled = _score(capsys, [*base, "--workers", "2", "--db", url])
    assert [{k: r[k] for k in COMPARED} for r in pooled] == [{k: r[k] for k in COMPARED} for r in here]
    assert [r["p_success_ci95"] for r in pooled] == pytest.approx([r["p_success_ci95"] for r in here])
    with get_database(url).session() as s:
        (job,) = queries.list_jobs(s)
        assert job.status.value == "succeeded" and job.settings["grasp_file"]["limit"] is None
    limited = _score(capsys, [*base, "--workers", "2", "--db", url, "--limit", "1"])
    assert [r["index"] for r in limited] == [0] and limited[0]["dbu"] == here[0]["dbu"]


def test_score_on_workers_refuses_bad_input_with_exit_2(tmp_path, capsys):
    make_box().export(tmp_path / "box.stl")
    (tmp_path / "bad.json").write_text(json.dumps([{"pose": [[1, 0], [0, 1]]}]))
    argv = ["score", str(tmp_path / "box.stl"), "--mass", "0.175", "--hand", "barrett", "--workers", "2"]
    argv += ["--db", f"sqlite:///{tmp_path}/bad.db"]
    assert main([*argv, "--grasps", str(tmp_path / "bad.json")]) == 2
    assert "invalid grasp" in capsys.readouterr().err
    (tmp_path / "ok.json").write_text(json.dumps([BARRETT_TOP_BOX.to_json()]))
    assert main([*argv, "--grasps", str(tmp_path / "ok.json"), "--rest", "stable"]) == 2
    assert "--rest stable" in capsys.readouterr().err

"""The science CLI end to end on a generated box: candidates → methods → analyze scatter / correlate."""

from __future__ import annotations

import json

from service.cli import main
from tests.conftest import make_box


def test_candidates_methods_and_analyses(tmp_path, capsys):
    mesh = tmp_path / "box.stl"
    make_box().export(mesh)
    obj = ["--mass", "0.3", "--hand", "parallel_jaw", "--cache-dir", str(tmp_path / "cache")]
    cands = tmp_path / "cands.json"
    assert main(["candidates", str(mesh), *obj, "--n", "4", "--seed", "2", "--out", str(cands), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    grasps = json.loads(cands.read_text())
    assert summary["written"] == len(grasps) == 4
    assert set(grasps[0]) == {"pose", "joints"} and len(grasps[0]["pose"]) == 4

    assert (
        main(
            [
                "methods",
                str(mesh),
                *obj,
                "--grasps",
                str(cands),
                "--samples",
                "1",
                "--methods",
                "all",
                "--json",
                "--out",
                str(tmp_path / "m.json"),
            ]
        )
        == 0
    )
    rows = json.loads(capsys.readouterr().out)
    assert len(rows) == 4
    for r in rows:
        assert {"sa", "sau", "da", "dau", "db", "dbu", "dc", "dcu", "dbu_se", "trials_run"} <= set(r)
        assert r["sa"] is not None and r["db"] is not None and "trials" not in r
    assert json.loads((tmp_path / "m.json").read_text()) == rows

    out = tmp_path / "scatter"
    assert main(["analyze", "scatter", "--scores", str(tmp_path / "m.json"), "--top-n", "2", "--out", str(out)]) == 0
    assert {p.name for p in out.iterdir()} == {"scatter.json", "scatter.png", "funnel.png"}
    assert json.loads((out / "scatter.json").read_text())["funnel"]["candidates"] == 4

    csv = tmp_path / "measured.csv"
    csv.write_text("grasp_index,success_rate\n" + "".join(f"{i},{i / 4}\n" for i in range(4)))
    assert (
        main(
            [
                "analyze",
                "correlate",
                "--scores",
                str(tmp_path / "m.json"),
                "--measured",
                str(csv),
                "--out",
                str(tmp_path / "corr"),
            ]
        )
        == 0
    )
    assert json.loads((tmp_path / "corr" / "correlation.json").read_text())["n_grasps"] == 4


def test_bad_input_exits_2(tmp_path, capsys):
    assert main(["analyze", "scatter", "--scores", str(tmp_path / "missing.json"), "--out", str(tmp_path)]) == 2
    assert "cannot read scores" in capsys.readouterr().err
    mesh = tmp_path / "box.stl"
    make_box().export(mesh)
    assert (
        main(
            [
                "candidates",
                str(mesh),
                "--mass",
                "0.3",
                "--hand",
                "barrett",
                "--out",
                str(tmp_path / "c.json"),
                "--standoffs-mm",
                "0,10",
            ]
        )
        == 2
    )
    assert "standoffs" in capsys.readouterr().err

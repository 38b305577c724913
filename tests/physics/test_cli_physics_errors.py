"""`graspset trial` / `graspset score` on invalid input: one line naming the defect, exit code 2, no traceback."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
import trimesh

from service.cli import main
from tests.conftest import make_box


@pytest.fixture()
def grasp_file(tmp_path):
    path = tmp_path / "grasp.json"
    path.write_text(json.dumps({"pose": np.eye(4).tolist(), "joints": {}}))
    return path


def _two_bodies(tmp_path):
    a, b = make_box(), make_box()
    b.apply_translation((0.3, 0, 0))
    path = tmp_path / "two.stl"
    trimesh.util.concatenate([a, b]).export(path)
    return path


def test_invalid_mesh_subprocess_exit_2_one_line(tmp_path, grasp_file):
    mesh = _two_bodies(tmp_path)
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "service",
            "trial",
            str(mesh),
            "--mass",
            "0.1",
            "--hand",
            "barrett",
            "--grasp",
            str(grasp_file),
            "--json",
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2, proc.stderr
    assert proc.stdout == ""
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr
    assert "several-bodies" in lines[0] and lines[0].startswith("graspset trial: error: invalid mesh")


@pytest.mark.parametrize("command", ["trial", "score"])
def test_each_defect_is_named(tmp_path, grasp_file, capsys, command):
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=0.05)
    open_mesh = trimesh.Trimesh(sphere.vertices, sphere.faces[sphere.triangles_center[:, 2] < 0.03])
    cases = {"not-a-volume": (open_mesh, "m"), "absurd-size": (make_box(), "mm")}
    flag = "--grasp" if command == "trial" else "--grasps"
    for defect, (mesh, units) in cases.items():
        path = tmp_path / f"{defect}.ply"
        mesh.export(path)
        rc = main([command, str(path), "--mass", "0.1", "--hand", "barrett", flag, str(grasp_file), "--units", units])
        err = capsys.readouterr().err
        assert rc == 2 and f"invalid mesh ({defect})" in err and len(err.strip().splitlines()) == 1
    empty = tmp_path / "empty.stl"
    empty.write_bytes(b"\x00" * 30)
    assert main([command, str(empty), "--mass", "0.1", "--hand", "barrett", flag, str(grasp_file)]) == 2
    assert "invalid mesh (empty)" in capsys.readouterr().err


def test_bad_grasps_exit_2(tmp_path, capsys):
    mesh = tmp_path / "box.stl"
    make_box().export(mesh)
    wrong_dof = tmp_path / "g.json"
    wrong_dof.write_text(json.dumps([{"pose": np.eye(4).tolist(), "joints": {"opening": 0.05}}]))
    assert main(["score", str(mesh), "--mass", "0.1", "--hand", "barrett", "--grasps", str(wrong_dof)]) == 2
    assert "invalid grasp: grasp 0" in capsys.readouterr().err
    two = tmp_path / "two.json"
    two.write_text(json.dumps([{"pose": np.eye(4).tolist()}] * 2))
    assert main(["trial", str(mesh), "--mass", "0.1", "--hand", "barrett", "--grasp", str(two)]) == 2
    assert "exactly one grasp" in capsys.readouterr().err
    assert (
        main(["score", str(mesh), "--mass", "0.1", "--hand", "barrett", "--grasps", str(tmp_path / "none.json")]) == 2
    )
    assert "does not exist" in capsys.readouterr().err
    with pytest.raises(SystemExit) as info:  # argparse: a negative mass never reaches the library
        main(["trial", str(mesh), "--mass", "-1", "--hand", "barrett", "--grasp", str(two)])
    assert info.value.code == 2


def test_tables_without_json(capsys):
    from service.cli.physics import _print_score_table, _print_trial_table

    _print_score_table(
        [
            {
                "index": 0,
                "db": 1.0,
                "dc": 0.9,
                "dbu": 0.95,
                "dbu_se": 0.02,
                "dcu": 0.81,
                "dcu_se": 0.01,
                "trials_run": 11,
                "stopped_early": None,
                "p_success": 1.0,
                "p_success_ci95": [0.7225, 1.0],
            },
            {
                "index": 1,
                "db": 0.0,
                "dc": 0.5,
                "dbu": None,
                "dbu_se": None,
                "dcu": None,
                "dcu_se": None,
                "trials_run": 1,
                "stopped_early": "nominal",
            },
        ]
    )
    out = capsys.readouterr().out
    assert "0.950" in out and "11" in out and "nominal" in out and "—" in out
    assert "1.00 [0.72, 1.00]" in out  # 10 of 10 held: an interval, not "1.000 ± 0.000"
    _print_trial_table(
        {
            "measure_b": 0.5,
            "measure_c": 0.7,
            "lifted": True,
            "diverged": None,
            "contact_links": ["f1_distal", "f3_distal"],
            "perturbation": {"seed": 3, "translation_m": [0.003, 0, 0.004], "rotvec_rad": [0, 0, 0.1]},
        }
    )
    out = capsys.readouterr().out
    assert "f1_distal, f3_distal" in out and "5.00 mm" in out and "5.73°" in out

"""``graspset hands list | show | check``, and ``--hand`` taking a hand file."""

from __future__ import annotations

import json

import pytest

from service.cli import main
from service.cli.physics import HANDS
from sim.hands import HAND_NAMES
from tests.hand_package import TINY_HAND_FILE, write_tiny_hand

PNG = b"\x89PNG\r\n\x1a\n"


def test_cli_hand_names_are_the_built_in_hands():
    assert HANDS == HAND_NAMES


def test_list_and_show(capsys):
    assert main(["hands", "list", "--json"]) == 0
    rows = {r["name"]: r for r in json.loads(capsys.readouterr().out)}
    assert set(rows) == set(HAND_NAMES)
    assert rows["barrett"]["preshape_dofs"] == ["spread", "f1", "f2", "f3"]
    assert main(["hands", "show", "robotiq_2f85"]) == 0
    shown = json.loads(capsys.readouterr().out)
    assert shown["motors"][0]["joints"]["left_inner_finger_joint"] == -1.0
    assert {j["name"]: j["role"] for j in shown["joints"]}["finger_joint"] == "finger"


def test_check_prints_kinematics_and_draws_open_and_closed(tmp_path, capsys):
    hand_file = write_tiny_hand(tmp_path / "hand")
    assert main(["hands", "check", str(hand_file), "--out-dir", str(tmp_path / "png"), "--size", "120"]) == 0
    out = capsys.readouterr().out
    assert "tiny_gripper: 3 links, 2 joints, 1 motor(s)" in out and "TCP z 90.0 mm" in out
    # Open: each pad 40 mm out (+ its 5 mm joint offset); closed: both joints at 0.
    assert "left_pad                     xyz mm     45.0      0.0      0.0" in out
    assert "closed: left_joint=0.0000, right_joint=0.0000" in out
    for name in ("tiny_gripper_open.png", "tiny_gripper_closed.png"):
        assert (tmp_path / "png" / name).read_bytes()[:8] == PNG


def test_check_names_the_defect(tmp_path, capsys):
    hand_file = write_tiny_hand(tmp_path, hand_file=TINY_HAND_FILE.replace('urdf = "tiny.urdf"', 'urdf = "no.urdf"'))
    assert main(["hands", "check", str(hand_file)]) == 2
    assert "tiny.hand.toml: urdf: 'no.urdf' not found beside the hand file" in capsys.readouterr().err


def test_hand_option_takes_a_hand_file(tmp_path):
    from service.cli.physics import _hand_arg

    hand_file = write_tiny_hand(tmp_path)
    assert _hand_arg(str(hand_file)) == str(hand_file)
    assert _hand_arg("robotiq_2f85") == "robotiq_2f85"
    with pytest.raises(Exception, match="neither a built-in hand"):
        _hand_arg("my_robotiq")


def test_readme_example_hand_is_the_shipped_one():
    """The README's "Your own hand" URDF and hand file are examples/my_gripper's files, which build."""
    import re
    from pathlib import Path

    from sim.hands.loader import load_hand_file

    root = Path(__file__).resolve().parents[2]
    text = (root / "README.md").read_text()
    section = text[text.index("## Your own hand") :]
    xml = re.search(r"```xml\n<!-- my_gripper/my_gripper.urdf -->\n(.*?)```", section, re.S)
    toml = re.search(r"```toml\n# my_gripper/my_gripper.hand.toml[^\n]*\n(.*?)```", section, re.S)
    assert xml and toml
    folder = root / "examples" / "my_gripper"
    assert (folder / "my_gripper.urdf").read_text() == xml.group(1)
    assert (folder / "my_gripper.hand.toml").read_text() == toml.group(1)
    hand = load_hand_file(folder / "my_gripper.hand.toml")
    assert hand.name == "my_gripper" and hand.tcp_z_m == pytest.approx(0.09)

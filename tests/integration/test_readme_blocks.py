"""Every README code block fenced as ```` ```bash runnable ```` runs as written, from a copy of the repository root.

The block runs with ``bash -euo pipefail`` in a temporary directory laid out like a fresh checkout after the two
set-up commands: ``examples/`` and ``scripts/`` (symlinks to this checkout) and ``.venv/bin/graspset`` (a shim that
runs this interpreter's ``graspset``). ``HOME`` and ``GRASPSET_DATA_DIR`` point into the temporary directory, so the
blocks write nothing outside it (decomposition cache, SQLite file, outputs). The README's runnable commands use
small settings themselves (tens of candidates, a few perturbed trials), so they are run unchanged.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
README = ROOT / "README.md"
FENCE = re.compile(r"^```bash runnable[ \t]*\n(.*?)^```[ \t]*$", re.S | re.M)


def runnable_blocks(text: str) -> list[tuple[int, str]]:
    """``(line number, body)`` of every ```` ```bash runnable ```` block of a Markdown text."""
    return [(text.count("\n", 0, m.start()) + 1, m.group(1)) for m in FENCE.finditer(text)]


def test_readme_has_runnable_blocks() -> None:
    blocks = runnable_blocks(README.read_text())
    assert len(blocks) >= 3
    for line, body in blocks:
        # commands use the set-up's CLI, not a bare `graspset` that is not on PATH after the set-up
        for cmd in re.findall(r"(?m)^\s*(graspset\b.*)$", body):
            pytest.fail(f"README line {line}: bare `{cmd}` (use .venv/bin/graspset)")


@pytest.fixture(scope="module")
def checkout(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, str]]:
    """A directory that looks like the repository root after the set-up, and the environment to run blocks in."""
    root = tmp_path_factory.mktemp("readme-checkout")
    for name in ("examples", "scripts"):
        (root / name).symlink_to(ROOT / name)
    bin_dir = root / ".venv" / "bin"
    bin_dir.mkdir(parents=True)
    shim = bin_dir / "graspset"
    shim.write_text(f'#!/bin/sh\nexec "{sys.executable}" -m service "$@"\n')
    shim.chmod(0o755)
    (bin_dir / "python").symlink_to(sys.executable)
    home = root / "home"
    home.mkdir()
    env = {k: v for k, v in os.environ.items() if not k.startswith("GRASPSET_")}
    env.update(
        {
            "HOME": str(home),
            "XDG_CACHE_HOME": str(home / ".cache"),
            "PYTHONPATH": str(ROOT),
            "GRASPSET_DATA_DIR": str(root / "graspset-data"),
            "COLUMNS": "100",
        }
    )
    return root, env


@pytest.mark.parametrize(
    "line,body", runnable_blocks(README.read_text()), ids=lambda v: f"line{v}" if isinstance(v, int) else ""
)
def test_readme_block_runs(checkout: tuple[Path, dict[str, str]], line: int, body: str) -> None:
    root, env = checkout
    proc = subprocess.run(
        ["bash", "-euo", "pipefail", "-c", body],
        cwd=root,
        env=env,
        capture_output=True,
        text=True,
        timeout=900,
        stdin=subprocess.DEVNULL,
    )
    assert proc.returncode == 0, (
        f"README block at line {line} failed ({proc.returncode}):\n{body}\n"
        f"--- stdout\n{proc.stdout[-3000:]}\n--- stderr\n{proc.stderr[-3000:]}"
    )

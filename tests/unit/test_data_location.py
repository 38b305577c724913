"""One default data location: ``demo.sh``, ``generate``, ``serve`` and ``jobs`` open the same SQLite file."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from service.cli import build_parser
from service.cli.jobs import _settings

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture
def clean_env(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> Path:
    """No inherited GRASPSET_* store settings; run from an empty directory."""
    for name in ("GRASPSET_DATABASE_URL", "GRASPSET_DATA_DIR", "GRASPSET_REDIS_URL"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.chdir(tmp_path)
    return tmp_path


def test_generate_serve_jobs_share_the_default_database(clean_env: Path) -> None:
    parser = build_parser()
    urls = {
        cmd: _settings(parser.parse_args(argv)).database_url
        for cmd, argv in {
            "generate": ["generate", "m.stl", "--mass", "0.1", "--hand", "barrett"],
            "serve": ["serve"],
            "jobs": ["jobs"],
            "db": ["db", "upgrade"],
        }.items()
    }
    expected = f"sqlite:///{(clean_env / 'graspset-data' / 'graspset.db').resolve()}"
    assert set(urls.values()) == {expected}, urls


def test_data_dir_moves_every_command(clean_env: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("GRASPSET_DATA_DIR", str(clean_env / "elsewhere"))
    parser = build_parser()
    assert _settings(parser.parse_args(["serve"])).database_url.endswith("/elsewhere/graspset.db")
    assert _settings(parser.parse_args(["jobs"])).database_url.endswith("/elsewhere/graspset.db")


def test_demo_uses_the_default_store() -> None:
    """The demo must not point generate at a private database (its job would not show in `graspset serve`)."""
    script = (ROOT / "scripts" / "demo.sh").read_text()
    commands = re.sub(r"(?m)^\s*#.*$", "", script)
    assert "--db" not in commands and "GRASPSET_DATABASE_URL=" not in commands
    assert "graspset-data" in commands


def test_the_suite_writes_data_under_a_temporary_directory() -> None:
    """conftest points GRASPSET_DATA_DIR into a temporary directory for every test and the processes they start."""
    import tempfile

    from worker.settings import Settings

    data_dir = Path(Settings().data_dir).resolve()
    assert data_dir.is_relative_to(Path(tempfile.gettempdir()).resolve())
    assert not data_dir.is_relative_to(ROOT)

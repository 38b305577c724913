"""Apply the Alembic migrations shipped in this package: ``upgrade(url)`` (idempotent, safe to call at start-up)."""

from __future__ import annotations

from pathlib import Path

from alembic import command
from alembic.config import Config
from alembic.runtime.migration import MigrationContext
from alembic.script import ScriptDirectory

from .session import make_engine, normalize_url

_HERE = Path(__file__).resolve().parent


def alembic_config(url: str) -> Config:
    """An Alembic ``Config`` pointing at the packaged ``alembic.ini`` and ``migrations/``, for ``url``."""
    cfg = Config(str(_HERE / "alembic.ini"))
    cfg.set_main_option("script_location", str(_HERE / "migrations"))
    cfg.set_main_option("sqlalchemy.url", normalize_url(url).replace("%", "%%"))
    return cfg


def head_revision() -> str:
    head = ScriptDirectory.from_config(alembic_config("sqlite://")).get_current_head()
    if head is None:
        raise RuntimeError("db/migrations has no revisions")
    return head


def current_revision(url: str) -> str | None:
    engine = make_engine(url)
    try:
        with engine.connect() as conn:
            return MigrationContext.configure(conn).get_current_revision()
    finally:
        engine.dispose()


def upgrade(url: str, revision: str = "head") -> str:
    """Bring the database at ``url`` to ``revision`` (default the newest); returns the revision it is at."""
    command.upgrade(alembic_config(url), revision)
    return current_revision(url) or ""


def downgrade(url: str, revision: str = "base") -> None:
    command.downgrade(alembic_config(url), revision)

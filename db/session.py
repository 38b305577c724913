"""Engines and sessions for SQLite (default, embedded) and PostgreSQL (psycopg 3).

SQLite connections get WAL, a busy timeout, ``synchronous=NORMAL`` and foreign keys on; transactions are begun
explicitly (the sqlite3 driver's legacy mode would not), and write transactions use ``BEGIN IMMEDIATE`` so two
writers queue on the busy timeout instead of failing on a read→write lock upgrade.

Engines are per process: create them after ``fork`` (``worker.runtime`` does) and never share a connection
across a fork.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator

import sqlalchemy as sa
from sqlalchemy import event
from sqlalchemy.engine import Engine
from sqlalchemy.orm import Session, sessionmaker

#: How long a SQLite writer waits for the lock before failing (s). Workers hold it for one candidate's rows.
SQLITE_BUSY_TIMEOUT_S = 60.0


def normalize_url(url: str) -> str:
    """Map ``postgresql://`` / ``postgres://`` to the psycopg 3 driver; other URLs are returned unchanged."""
    for prefix in ("postgresql://", "postgres://"):
        if url.startswith(prefix):
            return "postgresql+psycopg://" + url[len(prefix) :]
    return url


def is_sqlite(url: str) -> bool:
    return sa.engine.make_url(url).get_backend_name() == "sqlite"


def _ensure_sqlite_dir(url: sa.engine.URL) -> None:
    path = url.database
    if path and path != ":memory:" and not path.startswith("file:"):
        directory = os.path.dirname(os.path.abspath(path))
        os.makedirs(directory, exist_ok=True)


def make_engine(url: str, *, echo: bool = False) -> Engine:
    """An engine for ``url`` with the project's connection settings (see the module docstring)."""
    url = normalize_url(url)
    parsed = sa.engine.make_url(url)
    if parsed.get_backend_name() == "sqlite":
        _ensure_sqlite_dir(parsed)
        engine = sa.create_engine(url, echo=echo, connect_args={"timeout": SQLITE_BUSY_TIMEOUT_S})
        _configure_sqlite(engine)
        return engine
    return sa.create_engine(url, echo=echo, pool_pre_ping=True, pool_size=5, max_overflow=5)


def _configure_sqlite(engine: Engine) -> None:
    @event.listens_for(engine, "connect")
    def _on_connect(dbapi_conn, _record) -> None:
        dbapi_conn.isolation_level = None  # we emit BEGIN ourselves (see the "begin" hook)
        cur = dbapi_conn.cursor()
        if engine.url.database not in (None, "", ":memory:"):
            cur.execute("PRAGMA journal_mode=WAL")
        cur.execute(f"PRAGMA busy_timeout={int(SQLITE_BUSY_TIMEOUT_S * 1000)}")
        cur.execute("PRAGMA synchronous=NORMAL")
        cur.execute("PRAGMA foreign_keys=ON")
        cur.close()

    @event.listens_for(engine, "begin")
    def _on_begin(conn) -> None:
        immediate = conn.get_execution_options().get("sqlite_immediate", False)
        conn.exec_driver_sql("BEGIN IMMEDIATE" if immediate else "BEGIN")


def make_sessionmaker(engine: Engine, *, write: bool = False) -> sessionmaker[Session]:
    """A session factory. ``write=True`` begins every transaction with ``BEGIN IMMEDIATE`` on SQLite."""
    bind = engine.execution_options(sqlite_immediate=True) if write else engine
    return sessionmaker(bind=bind, expire_on_commit=False)


class Database:
    """One engine plus its read and write session factories.

    ``db.session()`` is a plain session (reads, or writes that tolerate a retry); ``with db.write() as s:`` is a
    write transaction that commits on success and rolls back on error.
    """

    def __init__(self, url: str, *, echo: bool = False) -> None:
        self.url = normalize_url(url)
        self.engine = make_engine(self.url, echo=echo)
        self.Session = make_sessionmaker(self.engine)
        self.WriteSession = make_sessionmaker(self.engine, write=True)

    @property
    def dialect(self) -> str:
        return self.engine.dialect.name

    def session(self) -> Session:
        return self.Session()

    @contextlib.contextmanager
    def write(self) -> Iterator[Session]:
        with self.WriteSession() as s, s.begin():
            yield s

    def dispose(self) -> None:
        self.engine.dispose()

    def ping(self) -> bool:
        """True if the database answers ``SELECT 1``."""
        try:
            with self.engine.connect() as conn:
                conn.execute(sa.text("SELECT 1"))
            return True
        except sa.exc.SQLAlchemyError:
            return False

"""Alembic environment: the URL and (optionally) a connection come from ``db.migrate``; SQLite uses batch mode."""

from __future__ import annotations

from alembic import context

from db.models import Base
from db.session import make_engine

config = context.config
target_metadata = Base.metadata

# A fixed key for PostgreSQL's advisory lock, so concurrent start-ups run the migrations once.
_PG_LOCK_KEY = 7_424_001


def _sqlite_foreign_keys(connection, on: bool) -> None:
    """``PRAGMA foreign_keys`` on the driver connection, outside any transaction (inside one it is a no-op). Alembic
    commits each migration of a non-transactional-DDL dialect itself, so what is still open here is a read."""
    if connection.in_transaction():
        connection.rollback()
    connection.connection.driver_connection.execute(f"PRAGMA foreign_keys={'ON' if on else 'OFF'}")


def _run(connection) -> None:
    # SQLite: a batch table rebuild drops the old table, which with foreign keys on fails for a table other rows
    # refer to (jobs -> objects) or cascades (jobs -> candidates). Alembic's advice: foreign keys off while migrating,
    # then a foreign_key_check before they go back on.
    sqlite = connection.dialect.name == "sqlite"
    if sqlite:
        _sqlite_foreign_keys(connection, False)
    try:
        context.configure(
            connection=connection,
            target_metadata=target_metadata,
            render_as_batch=sqlite,
            compare_type=True,
        )
        with context.begin_transaction():
            if connection.dialect.name == "postgresql":
                connection.exec_driver_sql(f"SELECT pg_advisory_xact_lock({_PG_LOCK_KEY})")
            context.run_migrations()
        if sqlite:
            broken = connection.exec_driver_sql("PRAGMA foreign_key_check").fetchall()
            if broken:
                raise RuntimeError(f"migration left rows whose foreign keys point nowhere: {broken[:5]}")
    finally:
        if sqlite:
            _sqlite_foreign_keys(connection, True)


def run_migrations_offline() -> None:
    context.configure(
        url=config.get_main_option("sqlalchemy.url"),
        target_metadata=target_metadata,
        literal_binds=True,
        render_as_batch=True,
    )
    with context.begin_transaction():
        context.run_migrations()


def run_migrations_online() -> None:
    connection = config.attributes.get("connection")
    if connection is not None:
        _run(connection)
        return
    url = config.get_main_option("sqlalchemy.url")
    if not url:
        raise RuntimeError("alembic: no sqlalchemy.url configured")
    engine = make_engine(url)
    try:
        with engine.connect() as conn:
            _run(conn)
    finally:
        engine.dispose()


if context.is_offline_mode():
    run_migrations_offline()
else:
    run_migrations_online()

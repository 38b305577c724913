"""Per-process resources created lazily *after* fork: the SQL engine and (in job processes) object models.

An RQ work-horse or a local pool process inherits its parent's memory; an engine created before the fork would
share sockets with the parent. Everything here is keyed by ``os.getpid()`` so a forked child builds its own.
"""

from __future__ import annotations

import os
import threading

from db.migrate import upgrade
from db.session import Database

_lock = threading.Lock()
_databases: dict[tuple[int, str], Database] = {}
_migrated: set[str] = set()


def get_database(url: str, *, migrate: bool = False) -> Database:
    """This process's :class:`db.session.Database` for ``url`` (created on first use in this pid).

    ``migrate=True`` applies the migrations once per process and URL first (API/CLI start-up; workers leave it
    to them but it is harmless).
    """
    key = (os.getpid(), url)
    with _lock:
        db = _databases.get(key)
        if db is None:
            # Drop the parent's engines without closing their connections (they belong to the parent).
            for (pid, u), other in list(_databases.items()):
                if pid != os.getpid():
                    other.engine.dispose(close=False)
                    del _databases[(pid, u)]
            if migrate and url not in _migrated:
                upgrade(url)
                _migrated.add(url)
            db = Database(url)
            _databases[key] = db
        return db


def _after_fork_in_child() -> None:
    """A fresh lock (another thread may have held it at the fork) and the parent's engines dropped unclosed."""
    global _lock
    _lock = threading.Lock()
    for (pid, u), other in list(_databases.items()):
        if pid != os.getpid():
            other.engine.dispose(close=False)
            del _databases[(pid, u)]


os.register_at_fork(after_in_child=_after_fork_in_child)


def reset() -> None:
    """Dispose every engine this process created (tests; worker shutdown)."""
    with _lock:
        for (pid, _u), db in list(_databases.items()):
            if pid == os.getpid():
                db.dispose()
            else:
                db.engine.dispose(close=False)
        _databases.clear()

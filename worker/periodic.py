"""A daemon thread that runs one pass of some upkeep every ``interval_s`` seconds until stopped (the reaper in the
API process, the callback dispatcher): a failing pass is logged and the thread carries on."""

from __future__ import annotations

import contextlib
import logging
import threading
from collections.abc import Callable
from contextlib import AbstractContextManager
from typing import Any

log = logging.getLogger(__name__)


class PeriodicThread:
    """Calls ``tick(resource)`` every ``interval_s`` (s; the first call one interval after :meth:`start`), where
    ``resource`` is what ``context()`` enters once for the thread's life (default: None). ``what`` names the pass
    in the log line of a failure."""

    def __init__(
        self,
        name: str,
        interval_s: float,
        tick: Callable[[Any], object],
        what: str,
        context: Callable[[], AbstractContextManager[Any]] = contextlib.nullcontext,
    ) -> None:
        self._interval_s, self._tick, self._what, self._context = interval_s, tick, what, context
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name=name, daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self, timeout: float = 5.0) -> None:
        """Ask the thread to end after its current pass and wait up to ``timeout`` s for it."""
        self._stop.set()
        self._thread.join(timeout)

    def _loop(self) -> None:
        with self._context() as resource:
            while not self._stop.wait(self._interval_s):
                try:
                    self._tick(resource)
                except Exception:  # the loop must outlive a database or Redis outage, or a bug in one pass
                    log.exception("%s failed", self._what)

"""Running an untrusted-input parser in a child process with memory and wall-clock limits, so a hostile upload cannot
hurt the API process. Shared by the mesh parser (:mod:`service.api.mesh_parse`), the hand-package builder
(:mod:`service.api.hand_upload`) and the grasp-file parser (:mod:`service.grasp_parse`).

:func:`run_bounded` calls ``fn(*args)`` in a child forked from multiprocessing's fork server (so the API's threads and
locks are not inherited), with an address-space limit (``RLIMIT_AS``: the child may grow by ``memory_bytes``) and a
wall-clock limit (``timeout_s``; the child is killed on breach). Only ``fn``'s picklable return value comes back.
Every way the child can fail is a :class:`ChildFailure` subclass that the caller maps to its own 4xx problem:

* :class:`ChildTimeout` — no answer within ``timeout_s`` (the child is killed);
* :class:`ChildOutOfMemory` — ``fn`` (or pickling its value) raised :class:`MemoryError` under the limit;
* :class:`ChildDied` — the child ended without an answer (a signal such as SIGSEGV/SIGABRT/SIGKILL, often a C
  library failing an allocation under the limit, or a crash); ``exitcode`` as :attr:`multiprocessing.Process.exitcode`;
* :class:`ChildRaised` — ``fn`` raised something else; ``message`` is ``"<type>: <text>"`` (at most 300 characters of
  text). A caller's *expected* errors are best returned by ``fn`` as values: exceptions with extra constructor
  arguments do not always survive pickling, so they are never sent.
"""

from __future__ import annotations

import multiprocessing as mp
from collections.abc import Callable, Sequence
from typing import Any


class ChildFailure(Exception):
    """The bounded child gave no value."""


class ChildTimeout(ChildFailure):
    """No answer within the wall-clock limit (s); the child was killed."""

    def __init__(self, timeout_s: float) -> None:
        super().__init__(f"no answer within {timeout_s:g} s")
        self.timeout_s = timeout_s


class ChildOutOfMemory(ChildFailure):
    """The child raised :class:`MemoryError` under its address-space limit (bytes)."""

    def __init__(self, memory_bytes: int) -> None:
        super().__init__(f"needs more than {memory_bytes >> 20} MiB")
        self.memory_bytes = memory_bytes


class ChildDied(ChildFailure):
    """The child ended without an answer; ``exitcode`` is negative for a signal (e.g. -11 SIGSEGV)."""

    def __init__(self, exitcode: int | None) -> None:
        super().__init__(f"the child died (exit code {exitcode})")
        self.exitcode = exitcode


class ChildRaised(ChildFailure):
    """``fn`` raised an exception other than :class:`MemoryError`; ``message`` names its type and text."""

    def __init__(self, message: str) -> None:
        super().__init__(message)
        self.message = message


def _vm_size_bytes() -> int:
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmSize:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return 0


def limit_address_space(memory_bytes: int) -> None:
    """In a child: let this process grow by at most ``memory_bytes`` of address space (``RLIMIT_AS``)."""
    try:
        import resource

        limit = _vm_size_bytes() + int(memory_bytes)
        resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
    except (ImportError, ValueError, OSError):
        pass


def _child_main(conn: Any, fn: Callable[..., Any], args: Sequence[Any], memory_bytes: int) -> None:
    limit_address_space(memory_bytes)
    out: tuple[str, Any]
    try:
        out = ("ok", fn(*args))
    except MemoryError:
        out = ("memory", None)
    except BaseException as exc:  # noqa: BLE001 - whatever the parser raised, the parent gets a message
        out = ("raised", f"{type(exc).__name__}: {str(exc)[:300]}")
    try:
        conn.send(out)
    except MemoryError:
        conn.send(("memory", None))
    conn.close()


_CTX = None


def context():
    """The fork-server context every bounded child comes from (trimesh, h5py and the grasp readers preloaded once in
    the server, when this starts it; the embedded executor's own preload list applies when it starts it first)."""
    global _CTX
    if _CTX is None:
        _CTX = mp.get_context("forkserver")
        _CTX.set_forkserver_preload(["sim.objects", "h5py", "sim.grasp_io", "service.grasp_parse"])
    return _CTX


def run_bounded(fn: Callable[..., Any], args: Sequence[Any], *, memory_bytes: int, timeout_s: float, name: str) -> Any:
    """``fn(*args)`` (a module-level function, picklable arguments) in a bounded child; its return value, or a
    :class:`ChildFailure`. ``memory_bytes``: address space the child may add; ``timeout_s``: wall clock, s."""
    ctx = context()
    parent_conn, child_conn = ctx.Pipe(duplex=False)
    proc = ctx.Process(target=_child_main, args=(child_conn, fn, tuple(args), memory_bytes), name=name, daemon=True)
    proc.start()
    child_conn.close()
    try:
        if not parent_conn.poll(timeout_s):
            raise ChildTimeout(timeout_s)
        try:
            kind, value = parent_conn.recv()
        except (EOFError, OSError):
            proc.join(5)
            raise ChildDied(proc.exitcode) from None
    finally:
        if proc.is_alive():
            proc.kill()
        proc.join(5)
        parent_conn.close()
    if kind == "memory":
        raise ChildOutOfMemory(memory_bytes)
    if kind == "raised":
        raise ChildRaised(value)
    return value

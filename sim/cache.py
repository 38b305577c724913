"""The on-disk cache pattern of graspset, written once: hash the input → write a temp file beside the target →
``os.replace`` it into place.

The rename is atomic on one file system, so a reader (another worker process, the API reading a picture) sees either
no file or a whole one, never a half-written one, and two processes computing the same entry at once both succeed
(the last rename wins; the contents are the same). Pure standard library.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import BinaryIO


def content_key(*parts: bytes, length: int = 32) -> str:
    """The first ``length`` hex digits of the SHA-256 of ``parts`` (a cache file name)."""
    h = hashlib.sha256()
    for part in parts:
        h.update(part)
    return h.hexdigest()[:length]


def write_atomic(path: str | Path, write: Callable[[BinaryIO], object], *, mode: int | None = None) -> Path:
    """Create or replace ``path`` with what ``write(binary_file)`` writes, atomically (the parents are created).

    ``mode`` sets the file's permissions (``mkstemp`` makes 0600, which another user sharing the directory, e.g.
    the API reading the workers' pictures, cannot read). On any error the temp file is removed and the error raised.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".tmp-", suffix=path.suffix)
    try:
        with os.fdopen(fd, "wb") as fh:
            write(fh)
        if mode is not None:
            os.chmod(tmp, mode)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    return path

"""Atomic file writes: a reader sees the old file or the new one, never half of one.

``write_atomic`` writes a temporary file beside the target (``.<name>.<8 characters>.tmp``), syncs
it and renames it over the target. A writer killed mid-write leaves that temporary file behind;
``ATOMIC_TEMP`` recognises one in ``git status`` (it is no part of the source, see
``mqme_bench.provenance.git_state``), and the folder's owner removes it (a leaderboard build in
its folders, a run in its run folder).
"""

from __future__ import annotations

import os
import re
import tempfile
from pathlib import Path
from typing import Final

ATOMIC_TEMP: Final = re.compile(r'\?\? "?(?:.*/)?\.[^/]+\.[A-Za-z0-9_]{8}\.tmp"?')
"""``git status --porcelain`` of an untracked temporary file ``write_atomic`` left when killed mid-write."""


def write_atomic(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to a temporary file beside ``path``, sync it, then rename it over ``path``.

    A reader never sees half a file; a link at ``path`` is replaced, never written through; the
    file gets the umask's permissions (``mkstemp`` alone makes 0600).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o666 & ~current_umask())
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def current_umask() -> int:
    """The process's umask (read by setting it and setting it back)."""
    mask = os.umask(0)
    os.umask(mask)
    return mask

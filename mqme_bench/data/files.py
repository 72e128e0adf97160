"""File access under the data root and the frame cache: bounded reads of regular files, atomic writes, swap locks.

Everything here treats the folders as shared with other processes (concurrent builds and loads)
and possibly with other people (a shared data root or cache):

* ``read_regular`` opens without blocking (a FIFO cannot hang it), reads only regular files
  (not ``/dev/zero``, not a FIFO) of at most a given size, optionally never through a symbolic
  link, and returns the bytes it read: the caller hashes and parses those same bytes.
* ``atomic_write`` writes a temporary file beside the target (created exclusively, never through
  a link) and renames it over the target: readers see the old file or the new one, never a part.
  ``remove_stale_temps`` removes the temporary files of writers killed before their rename.
* ``swap_lock`` is the dataset's reader/writer lock: ``load`` holds it shared while it reads a
  dataset's files, a build holds it exclusively only while it renames a new build into place.
"""

from __future__ import annotations

import fcntl
import os
import secrets
import stat
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Final

TEMP_MARK: Final = ".tmp"
"""What ``atomic_write`` puts between a target's name and its temporary file's random suffix."""
STALE_TEMP_S: Final = 60.0
"""A temporary file older than this belongs to a writer that died: a write takes milliseconds."""


def read_regular(path: Path, limit: int, follow_links: bool = True) -> bytes:
    """The bytes of the regular file ``path``; ``OSError`` if it cannot be opened, ``ValueError`` if it is not a
    regular file (a FIFO, a device), holds more than ``limit`` bytes, or (without ``follow_links``) is a link."""
    flags = os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC | (0 if follow_links else os.O_NOFOLLOW)
    try:
        fd = os.open(path, flags)
    except OSError as err:
        if not follow_links and path.is_symlink():
            raise ValueError(f"{path} is a symbolic link") from err
        raise
    with os.fdopen(fd, "rb") as f:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            raise ValueError(f"{path} is not a regular file")
        if info.st_size > limit:
            raise ValueError(f"{path} holds {info.st_size} bytes, more than the {limit} it may")
        data = f.read(limit + 1)  # the file may grow after fstat
    if len(data) > limit:
        raise ValueError(f"{path} holds more than the {limit} bytes it may")
    return data


def atomic_write(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file renamed over it (made with the umask's permissions)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f"{path.name}{TEMP_MARK}{os.getpid()}.{secrets.token_hex(4)}")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | os.O_CLOEXEC, 0o666)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def remove_stale_temps(path: Path) -> int:
    """Remove ``atomic_write``'s temporary files for ``path`` older than ``STALE_TEMP_S``; how many were removed."""
    removed, now = 0, time.time()
    for tmp in path.parent.glob(f"{path.name}{TEMP_MARK}*"):
        try:
            if now - tmp.lstat().st_mtime > STALE_TEMP_S:
                tmp.unlink()
                removed += 1
        except FileNotFoundError:  # another process removed it first
            continue
    return removed


def swap_lock_file(root: Path, dataset_id: str) -> Path:
    """The lock ``load`` shares and a build's swap holds exclusively: ``<root>/<id>.swap.lock``."""
    return root / f"{dataset_id}.swap.lock"


@contextmanager
def swap_lock(root: Path, dataset_id: str, exclusive: bool) -> Iterator[None]:
    """Hold ``swap_lock_file`` shared (a reader) or exclusively (a build renaming its result into place).

    A reader that can neither create nor open the lock file (a read-only data root that no build
    has locked: none can swap there) reads without it; a writer that cannot raises ``OSError``.
    """
    path = swap_lock_file(root, dataset_id)
    try:
        fd: int | None = os.open(path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC, 0o666)
    except OSError:
        if exclusive:
            raise
        try:
            fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_CLOEXEC)
        except OSError:
            fd = None
    try:
        if fd is not None:
            fcntl.flock(fd, fcntl.LOCK_EX if exclusive else fcntl.LOCK_SH)
        yield
    finally:
        if fd is not None:
            os.close(fd)

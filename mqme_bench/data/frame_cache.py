"""The frame cache: rendered episodes kept on disk, returned only if this user's own key vouches for them.

``Episode.frames(size, cache_dir=...)`` keeps an episode's frames as
``<cache_dir>/<dataset>/<embodiment>/<split>/<H>x<W>/<episode_id>.npy`` with a record beside it,
``<episode_id>.json``: ``{"hmac": ..., "shape": [T + 1, H, W, 3], "dtype": "uint8"}``. The HMAC-SHA256
is keyed by a secret of this user (``key_file()``, mode 0600, made on first use) over the entry's
content key and the file's bytes. The content key binds the entry to what the frames are a
function of: the episode's world states (the bytes a load verified against the card's manifest),
its scene, the size and the renderer version.

So a cached file is returned only if it is exactly what this user's renderer wrote for exactly
this episode: a damaged file, one copied from another episode or renderer version, or one edited
by anybody who cannot read the key (a shared cache folder) is a miss, rendered again and
rewritten. Whoever can read the key (the user, root) can forge entries, as they could edit the
package itself. Where the key file can be neither read nor made, a random key for this process
(and the workers it forks) is used: the cache then serves only this process.

Reads are bounded (a regular file of at most the expected size, never through a link, never a
FIFO or a device); writes are atomic, and a write removes the temporary files an earlier, killed
writer left for the same entry.
"""

from __future__ import annotations

import functools
import hashlib
import hmac
import io
import json
import os
import secrets
import stat
from pathlib import Path
from typing import Final

import numpy as np
from numpy.typing import NDArray

from mqme_bench.data.files import atomic_write, read_regular, remove_stale_temps
from mqme_bench.envs.render import RENDERER_VERSION, SceneStyle

KEY_BYTES: Final = 32
RECORD_LIMIT: Final = 4096
"""Largest record read (a record is about 120 bytes)."""
HEADER_LIMIT: Final = 4096
"""Bytes a cached ``.npy`` may hold beyond its frames (numpy's header is 128)."""


def key_file() -> Path:
    """Where this user's frame-cache key lives: ``~/.cache/mqme-bench/frame-cache.key``."""
    return Path.home() / ".cache" / "mqme-bench" / "frame-cache.key"


@functools.cache
def _key() -> bytes:
    """This user's key: ``key_file()`` if it is a 0600 regular file of ``KEY_BYTES`` owned by this user (made now if
    absent), else a random key for this process."""
    path = key_file()
    try:
        if not path.exists() and not path.is_symlink():
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_name(f"{path.name}.{os.getpid()}.{secrets.token_hex(4)}")
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | os.O_CLOEXEC, 0o600)
            with os.fdopen(fd, "wb") as f:
                f.write(secrets.token_bytes(KEY_BYTES))
            try:
                os.link(tmp, path)  # fails if another process made it first: then its key is read below
            except FileExistsError:
                pass
            finally:
                tmp.unlink()
        info = path.lstat()
        key = read_regular(path, KEY_BYTES, follow_links=False)
        if len(key) == KEY_BYTES and info.st_uid == os.getuid() and not stat.S_IMODE(info.st_mode) & 0o077:
            return key
    except (OSError, ValueError):
        pass
    return secrets.token_bytes(KEY_BYTES)


def entry_path(
    cache_dir: Path, dataset_id: str, embodiment: str, split: str, episode_id: int, hw: tuple[int, int]
) -> Path:
    """The cached ``.npy`` of an episode at ``hw`` = (height, width) pixels."""
    return Path(cache_dir) / dataset_id / embodiment / split / f"{hw[0]}x{hw[1]}" / f"{episode_id}.npy"


def record_path(path: Path) -> Path:
    """The record beside a cached ``.npy``."""
    return path.with_suffix(".json")


def content_key(states: NDArray[np.float64], style: SceneStyle, hw: tuple[int, int]) -> bytes:
    """sha256 of what an episode's frames are a function of: its world states, scene, size and renderer version."""
    digest = hashlib.sha256(np.ascontiguousarray(states, np.float64).tobytes())
    digest.update(repr((style, hw, RENDERER_VERSION)).encode())
    return digest.digest()


def _mac(key: bytes, data: bytes) -> str:
    return hmac.new(_key(), key + data, hashlib.sha256).hexdigest()


def read(path: Path, key: bytes, shape: tuple[int, ...]) -> NDArray[np.uint8] | None:
    """The frames cached at ``path`` for content ``key``, or ``None`` (a miss) unless the record's HMAC vouches for
    the file and both give ``shape`` uint8."""
    try:
        record = json.loads(read_regular(record_path(path), RECORD_LIMIT, follow_links=False))
        data = read_regular(path, int(np.prod(shape)) + HEADER_LIMIT, follow_links=False)
    except (OSError, ValueError, RecursionError):
        return None
    if not isinstance(record, dict) or record.get("shape") != list(shape) or record.get("dtype") != "uint8":
        return None
    if not hmac.compare_digest(str(record.get("hmac")), _mac(key, data)):
        return None
    try:
        frames = np.load(io.BytesIO(data), allow_pickle=False)
    except (OSError, ValueError):
        return None
    return frames if frames.shape == shape and frames.dtype == np.uint8 else None


def write(path: Path, key: bytes, frames: NDArray[np.uint8]) -> None:
    """Cache ``frames`` for content ``key`` at ``path`` and their record beside it, each atomically, after removing
    what killed writers left for this entry."""
    buffer = io.BytesIO()
    np.save(buffer, frames, allow_pickle=False)
    data = buffer.getvalue()
    record = {"hmac": _mac(key, data), "shape": list(frames.shape), "dtype": str(frames.dtype)}
    for stale in (path, record_path(path)):
        remove_stale_temps(stale)
    atomic_write(path, data)
    atomic_write(record_path(path), (json.dumps(record) + "\n").encode())

"""The protocol's run folder on disk: checkpoints (save, restore, load, set aside), the run lock, atomic writes.

A checkpoint, ``checkpoints/step-<steps>/``, holds no pickles: ``state.json`` (run state, SB3
counters, generator states), ``tensors.pt`` (read with ``weights_only=True``) and ``replay.npz``
(read with ``allow_pickle=False``). One that cannot be parsed is set aside as ``*.unreadable``;
a disk or permission error raises ``CheckpointError``. ``run_lock`` holds a folder for one run,
refuses links where the run writes, and removes what interrupted writes left behind;
``check_writable`` and ``write_result`` guard ``result.json``, reporting a disk error as one.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import random
import shutil
import stat
import sys
import warnings
from collections import deque
from dataclasses import asdict
from pathlib import Path
from typing import Any, Final, cast

import numpy as np
import torch
from numpy.typing import NDArray
from stable_baselines3 import SAC
from stable_baselines3.common.vec_env import VecEnv

from mqme_bench import results
from mqme_bench.metrics import RewardMetrics
from mqme_bench.protocol.config import ProtocolConfig
from mqme_bench.protocol.sac import _SAC, _new_model
from mqme_bench.results import EvalPoint

CHECKPOINTS: Final = "checkpoints"
CHECKPOINT_FORMAT: Final = "mqme-checkpoint/2"
_KEEP_CHECKPOINTS: Final = 2
"""Checkpoints kept: the newest and the one before it, the fallback if the newest cannot be read."""
_FATAL_ERRNOS: Final = frozenset({errno.EIO, errno.EACCES, errno.EPERM, errno.ENOSPC, errno.EROFS})
"""I/O errors that say nothing about the checkpoint itself: the run stops and touches nothing."""
_REPLAY_ARRAYS: Final = ("observations", "next_observations", "actions", "rewards", "dones", "timeouts")
_UNREADABLE: Final = ".unreadable"
_LegacyState = tuple[str, NDArray[np.uint32], int, int, float]


class CheckpointError(RuntimeError):
    """A checkpoint cannot be read for a reason that is not its own (a disk or permission error)."""


def _save_checkpoint(folder: Path, model: _SAC, venv: VecEnv, state: dict[str, Any]) -> None:
    """Write a checkpoint folder that holds no pickles (renamed into place: atomic), then prune old ones.

    ``state.json``: the run state, SB3's counters and every generator's state (JSON);
    ``tensors.pt``: torch state dicts and RNG tensors (read back with ``weights_only=True``);
    ``replay.npz``: the replay buffer's arrays (read back with ``allow_pickle=False``).
    """
    name = f"step-{model.num_timesteps:010d}"
    tmp = folder / f"{name}.tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    # The legacy global generator is an MT19937: its legacy state is the tuple form.
    numpy_state = cast(_LegacyState, np.random.get_state())  # noqa: NPY002 - SB3 samples replay minibatches from it
    python_state = random.getstate()
    doc = {
        "format": CHECKPOINT_FORMAT,
        "identity": state["identity"],
        "curve": [asdict(p) for p in state["curve"]],
        "wall_time_s": state["wall_time_s"],
        "resumed_at": list(state["resumed_at"]),
        "reward_metrics": None if state["reward_metrics"] is None else asdict(state["reward_metrics"]),
        # At an episode boundary every sub-env has just been reset: resume replays that reset.
        "next_episode": [k - 1 for k in venv.get_attr("next_episode")],
        "sb3": {
            "num_timesteps": model.num_timesteps,
            "n_updates": model._n_updates,
            "episode_num": model._episode_num,
            "ep_info_buffer": [dict(e) for e in (model.ep_info_buffer or ())],
        },
        "rng": {
            "python": [python_state[0], list(python_state[1]), python_state[2]],
            "numpy": [numpy_state[0], int(numpy_state[2]), int(numpy_state[3]), float(numpy_state[4])],
            "action_space": model.action_space.np_random.bit_generator.state,
        },
    }
    # _new_model's SAC learns its temperature ("auto_..."): it holds both from construction on, and its buffer.
    assert model.log_ent_coef is not None and model.ent_coef_optimizer is not None
    tensors = {
        "policy": model.policy.state_dict(),
        "actor_optimizer": model.actor.optimizer.state_dict(),
        "critic_optimizer": model.critic.optimizer.state_dict(),
        "log_ent_coef": model.log_ent_coef.detach().cpu(),
        "ent_coef_optimizer": model.ent_coef_optimizer.state_dict(),
        "torch_rng": torch.get_rng_state(),
        "cuda_rng": torch.cuda.get_rng_state_all() if torch.cuda.is_available() else [],
    }
    torch.save(tensors, tmp / "tensors.pt")
    buffer = model.replay_buffer
    assert buffer is not None
    arrays = {k: getattr(buffer, k) for k in _REPLAY_ARRAYS}
    np.savez(tmp / "replay.npz", numpy_keys=numpy_state[1], pos=buffer.pos, full=buffer.full, **arrays)
    (tmp / "state.json").write_text(json.dumps(results.jsonable(doc), allow_nan=False))
    shutil.rmtree(folder / name, ignore_errors=True)
    os.replace(tmp, folder / name)
    kept = sorted(folder.glob("step-??????????"), reverse=True)[:_KEEP_CHECKPOINTS]
    for old in folder.glob("step-*"):
        if old not in kept and not old.name.endswith(_UNREADABLE):
            shutil.rmtree(old, ignore_errors=True)


def _read_json(path: Path) -> dict[str, Any]:
    doc = json.loads(path.read_text())
    if not isinstance(doc, dict) or doc.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(f"{path}: not a {CHECKPOINT_FORMAT} checkpoint")
    return doc


def _restore(
    path: Path, doc: dict[str, Any], config: ProtocolConfig, venv: VecEnv, seed: int, device: str
) -> tuple[_SAC, dict[str, Any]]:
    """A fresh model with the checkpoint's weights, optimisers, replay buffer, counters and generators."""
    tensors = torch.load(path / "tensors.pt", map_location=device, weights_only=True)
    with np.load(path / "replay.npz", allow_pickle=False) as replay:
        arrays = {k: replay[k] for k in (*_REPLAY_ARRAYS, "numpy_keys", "pos", "full")}
    model = _new_model(config, venv, seed, device)
    model.policy.load_state_dict(tensors["policy"])
    model.actor.optimizer.load_state_dict(tensors["actor_optimizer"])
    model.critic.optimizer.load_state_dict(tensors["critic_optimizer"])
    assert model.log_ent_coef is not None and model.ent_coef_optimizer is not None  # as in _save_checkpoint
    with torch.no_grad():
        model.log_ent_coef.copy_(tensors["log_ent_coef"])
    model.ent_coef_optimizer.load_state_dict(tensors["ent_coef_optimizer"])
    buffer = model.replay_buffer
    assert buffer is not None
    for k in _REPLAY_ARRAYS:
        if arrays[k].shape != getattr(buffer, k).shape:
            raise ValueError(f"replay buffer {k} has shape {arrays[k].shape}, want {getattr(buffer, k).shape}")
        getattr(buffer, k)[...] = arrays[k]
    buffer.pos, buffer.full = int(arrays["pos"]), bool(arrays["full"])
    sb3 = doc["sb3"]
    model.num_timesteps, model._n_updates, model._episode_num = (
        sb3["num_timesteps"],
        sb3["n_updates"],
        sb3["episode_num"],
    )
    model.ep_info_buffer = deque(sb3["ep_info_buffer"], maxlen=model._stats_window_size)
    model.ep_success_buffer = deque(maxlen=model._stats_window_size)
    for i, k in enumerate(doc["next_episode"]):
        venv.set_attr("next_episode", k, indices=i)
    rng = doc["rng"]
    version, keys, gauss = rng["python"]
    random.setstate((version, tuple(keys), gauss))
    name, pos, has_gauss, cached = rng["numpy"]
    np.random.set_state((name, arrays["numpy_keys"], pos, has_gauss, cached))  # noqa: NPY002
    torch.set_rng_state(tensors["torch_rng"].cpu())
    if tensors["cuda_rng"] and torch.cuda.is_available():
        torch.cuda.set_rng_state_all([t.cpu() for t in tensors["cuda_rng"]])
    model.action_space.np_random.bit_generator.state = rng["action_space"]
    state = {
        "identity": doc["identity"],
        "curve": [EvalPoint(**p) for p in doc["curve"]],
        "wall_time_s": doc["wall_time_s"],
        "resumed_at": doc["resumed_at"],
        "reward_metrics": None if doc["reward_metrics"] is None else RewardMetrics(**doc["reward_metrics"]),
    }
    return model, state


def _load_checkpoint(
    folder: Path, identity: dict[str, Any], config: ProtocolConfig, venv: VecEnv, seed: int, device: str
) -> tuple[_SAC, dict[str, Any]] | None:
    """The model and run state of the newest readable checkpoint, or None if there is none.

    The identity in ``state.json`` is compared before any tensor is read (``ValueError`` for a
    checkpoint of another run). A checkpoint that cannot be parsed is renamed ``*.unreadable``,
    with a warning, and the one before it is tried; nothing is deleted. A disk or permission
    error (EIO, EACCES, ENOSPC, ...) raises ``CheckpointError`` and changes nothing.
    """
    if not folder.is_dir():
        return None
    for path in sorted(folder.glob("step-??????????"), reverse=True):
        try:
            doc = _read_json(path / "state.json")
            theirs = doc["identity"]
        except OSError as err:
            if err.errno in _FATAL_ERRNOS:
                raise CheckpointError(
                    f"cannot read the checkpoint {path}: {err.strerror}; nothing was changed"
                ) from err
            _set_aside(path, err)
            continue
        except (ValueError, KeyError, TypeError) as err:
            _set_aside(path, err)
            continue
        if theirs != results.jsonable(identity):
            raise ValueError(
                f"{folder} holds a checkpoint of a different run ({theirs}); use another out_dir, "
                f"or overwrite=True to discard it"
            )
        try:
            return _restore(path, doc, config, venv, seed, device)
        except OSError as err:
            if err.errno in _FATAL_ERRNOS:
                raise CheckpointError(
                    f"cannot read the checkpoint {path}: {err.strerror}; nothing was changed"
                ) from err
            _set_aside(path, err)
        except Exception as err:  # a damaged tensor or array file: torch and numpy raise many kinds
            _set_aside(path, err)
    return None


OUTPUT_FOLDERS: Final = (CHECKPOINTS, "tb", "videos", "wandb")
"""The folders a run writes in: never symbolic links (writes would land, and prunes delete, elsewhere)."""
LOCK_FILE: Final = ".lock"


@contextlib.contextmanager
def run_lock(folder: Path):
    """Hold an exclusive lock on a run folder (``<folder>/.lock``) or fail at once naming the holder.

    Two runs in one folder would overwrite each other's checkpoints and logs; the lock is released
    when the run ends, also when it is killed (the operating system drops it with the process),
    and its file is removed on release (one a killed run leaves behind is taken over by the next run).
    Holding it, no other writer is alive, so temporary files of interrupted writes are removed.

    Links never redirect the run's writes: ``ValueError`` naming the path if ``.lock`` is not a
    plain file of its own (a symbolic or hard link, a FIFO) or if one of ``OUTPUT_FOLDERS`` is a
    symbolic link.
    """
    import fcntl

    folder.mkdir(parents=True, exist_ok=True)
    path = folder / LOCK_FILE
    while True:
        fd = _open_lock(path)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.read(fd, 200).decode(errors="replace").strip() or "another process"
            os.close(fd)
            raise RuntimeError(f"{folder} is in use by {holder}; wait for it or use another out_dir") from None
        if _same_file(fd, path):
            break
        os.close(fd)  # the holder removed the file between our open and our lock: lock the new one
    try:
        _refuse_linked_outputs(folder)
        os.ftruncate(fd, 0)
        os.write(fd, f"process {os.getpid()}".encode())
        stale = _remove_stale_temps(folder)
        if stale:
            print(f"{folder}: removed {stale} temporary file(s) an interrupted write left behind", file=sys.stderr)
        yield
    finally:
        if _same_file(fd, path):
            path.unlink()  # while still holding it: an opener that got the old file sees it gone and retries
        os.close(fd)


def _open_lock(path: Path) -> int:
    """``path`` opened for the lock, never through a link: ``ValueError`` unless it is a plain file of its own."""
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC, 0o666)
    except OSError as err:
        if err.errno != errno.ELOOP:
            raise
        raise ValueError(f"{path} is a symbolic link: a run's lock is never written through one; remove it") from None
    info = os.fstat(fd)
    if not stat.S_ISREG(info.st_mode) or info.st_nlink > 1:  # 0: its holder just removed it (run_lock retries)
        os.close(fd)
        what = "a hard link" if stat.S_ISREG(info.st_mode) else "not a regular file"
        raise ValueError(f"{path} is {what}: a run's lock is a plain file of its own; remove it")
    return fd


def _same_file(fd: int, path: Path) -> bool:
    try:
        now = path.lstat()
    except FileNotFoundError:
        return False
    mine = os.fstat(fd)
    return (mine.st_dev, mine.st_ino) == (now.st_dev, now.st_ino)


def _refuse_linked_outputs(folder: Path) -> None:
    for name in OUTPUT_FOLDERS:
        if (folder / name).is_symlink():
            raise ValueError(
                f"{folder / name} is a symbolic link: a run writes (and prunes) its {name}/ folder itself, never "
                f"through a link; remove the link"
            )


def check_writable(path: Path) -> None:
    """``results.check_writable``, with a disk or permission error reported as one: ``OSError`` naming the file.

    ``results`` reads a file it cannot read as "not a valid result; remove it or pass
    overwrite=True", and that remedy would discard the run's checkpoints over a disk fault.
    """
    try:
        results.check_writable(path)
    except (FileExistsError, results.ResultsError) as err:
        cause = _os_cause(err)
        if cause is None:
            raise
        raise OSError(
            cause.errno,
            f"cannot read {path} ({cause.strerror}): a disk or permission error, not an invalid result; "
            f"nothing was changed",
        ) from err


def _os_cause(err: BaseException) -> OSError | None:
    """The operating system's error behind ``err`` (along ``__cause__``), if any."""
    cause = err.__cause__
    while cause is not None:
        if isinstance(cause, OSError) and cause.errno is not None:
            return cause
        cause = cause.__cause__
    return None


def write_result(result: results.Result, path: Path, overwrite: bool) -> None:
    """``results.write_result``, its check for a finished result done by ``check_writable``."""
    if not overwrite:
        check_writable(path)
    results.write_result(result, path, overwrite=True)


def _drop_checkpoints(folder: Path) -> None:
    """After a finished run: remove its checkpoints, keeping any set aside as unreadable (for inspection)."""
    for path in folder.glob("step-*"):
        if not path.name.endswith(_UNREADABLE):
            shutil.rmtree(path, ignore_errors=True)
    with contextlib.suppress(OSError):
        folder.rmdir()  # only if nothing was set aside


def _set_aside(path: Path, err: BaseException) -> None:
    aside = path.with_name(path.name + _UNREADABLE)
    warnings.warn(f"setting aside the unreadable checkpoint {path} as {aside.name} ({err!r})", stacklevel=4)
    shutil.rmtree(aside, ignore_errors=True)
    os.replace(path, aside)


def _save_model(model: SAC, path: Path) -> None:
    """SB3's ``model.zip``, written beside and renamed: never half a file, never through a link at ``path``."""
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp.zip")
    model.save(tmp)
    os.chmod(tmp, 0o666 & ~results.current_umask())
    os.replace(tmp, path)


_STALE: Final = (".*.tmp", ".*.tmp.mp4", ".*.tmp.zip", "videos/.*.tmp.mp4", f"{CHECKPOINTS}/step-*.tmp")


def _remove_stale_temps(folder: Path) -> int:
    """Delete what writes killed mid-way left in ``folder`` (called holding its lock: no writer is alive)."""
    removed = 0
    for pattern in _STALE:
        for path in folder.glob(pattern):
            if path.is_dir() and not path.is_symlink():
                shutil.rmtree(path, ignore_errors=True)
            else:
                path.unlink(missing_ok=True)
            removed += 1
    return removed

"""Deterministic dataset generation: scripted experts degraded by epsilon-random actions, or held short of the goal.

For each embodiment, episode k resets with seed ``card.seed + 1_000_000 * e + k`` and plays the
expert, replacing each action by a uniform random one with probability ``eps`` (the card's noise
levels, cycled episode by episode; the coin flips come from a generator seeded with the same
episode seed). An episode is kept while its final blocks-in-goal level still needs episodes,
train before test; identical episodes are never kept twice. The same card gives the same bytes.

A build holds ``<root>/<id>.lock`` from start to end (concurrent builds of one dataset run one after
the other; the later finds the earlier's result), writes into ``<id>.partial`` and renames it into
place; an existing dataset is reused only if it verifies, and replaced only under ``force``. The
renames happen under the dataset's swap lock (``files.swap_lock``), which every ``load`` shares
while it reads: a load during a ``--force`` rebuild gets the old dataset or the new one, whole.

Generator ``"near_miss"`` (the near-miss stress set): episode k may end with at most
``k mod 3`` blocks in the goal. Before every step that has a block near the goal band, the step
is tried on a copy of the world; if it would put more blocks in than allowed, the robot backs
off instead (full reverse, then standing still, whichever keeps the count). The expert thus
pushes the other blocks up to the band's edge and no further. An episode is kept only if it ends
with exactly its allowed count and at least one block across the band's lower edge (its box
partly in the band, not inside): frames that look almost like successes.
"""

from __future__ import annotations

import copy
import hashlib
import os
import shutil
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager, nullcontext
from multiprocessing import get_context
from multiprocessing.pool import Pool
from pathlib import Path
from typing import TYPE_CHECKING, cast

import gymnasium as gym
import numpy as np
from filelock import FileLock, Timeout
from gymnasium import spaces
from tqdm import tqdm

import mqme_bench
from mqme_bench.data.cards import CARDS_DIR, SPLITS, DatasetCard, get_card, resolve_card
from mqme_bench.data.dataset import (
    DATA_DIR_ENV,
    DatasetError,
    Episode,
    data_root,
    find_problems,
    manifest_of,
    write_generation,
    write_split,
)
from mqme_bench.data.files import swap_lock
from mqme_bench.envs import geometry as g
from mqme_bench.envs.embodiments import get_embodiment
from mqme_bench.experts import make_expert

if TYPE_CHECKING:
    from mqme_bench.envs.sweep import SweepEnv

SEED_STRIDE = 1_000_000
MAX_ATTEMPTS_PER_EPISODE = 50  # give up (with a clear error) if a level stays out of reach
CHUNK = 64  # candidate episodes simulated per round


def play_episode(embodiment: str, seed: int, noise: float, env_kwargs: dict | None = None) -> tuple:
    """One noisy-expert episode: (states (T+1, 20), actions (T, dim), rewards (T,), final blocks)."""
    env = _env(embodiment, tuple(sorted((env_kwargs or {}).items())))
    expert = make_expert(embodiment)
    expert.reset()
    rng = np.random.default_rng([seed, 1])
    _, info = env.reset(seed=seed)
    states, actions, rewards = [info["world_state"]], [], []
    truncated = terminated = False
    dim = cast(spaces.Box, env.action_space).shape[0]
    while not (truncated or terminated):
        if rng.random() < noise:
            action = rng.uniform(-1.0, 1.0, dim).astype(np.float32)
        else:
            action = expert.act(info["world_state"])
        _, reward, terminated, truncated, info = env.step(action)
        states.append(info["world_state"])
        actions.append(action)
        rewards.append(reward)
    return np.array(states), np.array(actions, np.float32), np.array(rewards, np.float64), int(info["blocks_in_goal"])


NEAR_BAND: float = 0.3
"""A step is tried on a copy of the world once a block's box reaches this close below the goal band."""
COAST_STEPS: int = 4
"""Steps of standing still after a tried step during which no further block may drift in."""


def _stays_out(world, action: np.ndarray, shapes: tuple[str, ...], allowed: int) -> bool:
    """Whether ``action``, then ``COAST_STEPS`` of standing still, keeps at most ``allowed`` blocks in the goal."""
    probe = copy.deepcopy(world)
    still = np.zeros_like(action, dtype=np.float64)
    for step in range(COAST_STEPS + 1):
        probe.step(action.astype(np.float64) if step == 0 else still)
        if g.blocks_in_goal(probe.state(), shapes)[0] > allowed:
            return False
    return True


def play_near_miss(embodiment: str, seed: int, noise: float, env_kwargs: dict | None, allowed: int) -> tuple:
    """One episode of the expert held short of the goal: at most ``allowed`` blocks ever in (see the module doc).

    Returns (states, actions, rewards, final blocks, whether it ends with a block across the edge).
    """
    env = _env(embodiment, tuple(sorted((env_kwargs or {}).items())))
    expert = make_expert(embodiment)
    expert.reset()
    rng = np.random.default_rng([seed, 1])
    _, info = env.reset(seed=seed)
    sweep = cast("SweepEnv", env.unwrapped)
    world, shapes = sweep._world, sweep.style.debris_shapes
    dim = cast(spaces.Box, env.action_space).shape[0]
    states, actions, rewards = [info["world_state"]], [], []
    truncated = terminated = False
    while not (truncated or terminated):
        if rng.random() < noise:
            action = rng.uniform(-1.0, 1.0, dim).astype(np.float32)
        else:
            action = np.asarray(expert.act(info["world_state"]), np.float32)
        if g.debris_boxes(info["world_state"], shapes)[0, :, 3].max() > g.GOAL_BOTTOM - NEAR_BAND:
            back_off = np.zeros(dim, np.float32)
            back_off[0] = -1.0
            if dim > 2:
                back_off[2:] = action[2:]  # the gripper keeps its grip
            for candidate in (action, back_off):
                if _stays_out(world, candidate, shapes, allowed):
                    action = candidate
                    break
            else:
                action = back_off
        _, reward, terminated, truncated, info = env.step(action)
        states.append(info["world_state"])
        actions.append(action)
        rewards.append(reward)
    final = info["world_state"]
    across = int(g.blocks_across_goal_edge(final, shapes)[0]) > 0
    return (
        np.array(states),
        np.array(actions, np.float32),
        np.array(rewards, np.float64),
        int(info["blocks_in_goal"]),
        across,
    )


_ENVS: dict[tuple, gym.Env] = {}


def _env(embodiment: str, kwargs: tuple) -> gym.Env:
    key = (embodiment, kwargs)
    if key not in _ENVS:
        _ENVS[key] = gym.make(get_embodiment(embodiment).env_id, **dict(kwargs))
    return _ENVS[key]


def _play(job: tuple[str, int, float, dict, str, int]) -> tuple:
    """One candidate episode of a card's generator: (states, actions, rewards, final blocks, acceptable)."""
    embodiment, seed, noise, env_kwargs, generator, k = job
    if generator == "near_miss":
        return play_near_miss(embodiment, seed, noise, env_kwargs, allowed=k % 3)
    return (*play_episode(embodiment, seed, noise, env_kwargs), True)


def generate_embodiment(
    card: DatasetCard, embodiment: str, pool: Pool | None = None, progress: Callable[[int], None] | None = None
) -> dict[str, list[Episode]]:
    """All episodes of one embodiment, per split, in the card's order.

    Candidates are simulated in chunks (in parallel with a ``pool``) but accepted strictly in
    episode order, so the result does not depend on the number of workers.
    """
    index = card.embodiments.index(embodiment)
    need = {s: dict(card.per_level[s]) for s in SPLITS}
    kept: dict[str, list[Episode]] = {s: [] for s in SPLITS}
    seen: set[bytes] = set()
    total = sum(card.episodes_per_split(s) for s in SPLITS)
    k = 0
    while sum(len(v) for v in kept.values()) < total:
        if k > MAX_ATTEMPTS_PER_EPISODE * total:
            raise DatasetError(f"{card.id}/{embodiment}: levels still missing after {k} episodes: {need}")
        jobs = [
            (
                embodiment,
                card.seed + SEED_STRIDE * index + c,
                card.noise_levels[c % len(card.noise_levels)],
                card.env_kwargs,
                card.generator,
                c,
            )
            for c in range(k, k + CHUNK)
        ]
        k += CHUNK
        results = pool.map(_play, jobs) if pool is not None else [_play(j) for j in jobs]
        for (_, seed, noise, *_), (states, actions, rewards, blocks, acceptable) in zip(jobs, results):
            split = next((s for s in SPLITS if need[s].get(blocks, 0) > 0), None) if acceptable else None
            digest = hashlib.sha256(states.tobytes()).digest()
            if split is None or digest in seen:
                continue
            seen.add(digest)
            need[split][blocks] -= 1
            policy = "expert" if noise == 0 else "expert+eps"
            if card.generator == "near_miss":
                policy = "expert-held-short" if noise == 0 else "expert-held-short+eps"
            kept[split].append(
                Episode(
                    card.id, embodiment, split, len(kept[split]), states, actions, rewards, blocks, noise, seed, policy
                )
            )
            if progress is not None:
                progress(1)
    return kept


def lock_file(root: Path, dataset_id: str) -> Path:
    """The lock a build of ``dataset_id`` under ``root`` holds from start to end."""
    return root / f"{dataset_id}.lock"


@contextmanager
def _build_lock(root: Path, dataset_id: str, progress: bool) -> Iterator[None]:
    """Hold ``lock_file`` exclusively, waiting (with a note on stderr) while another process builds the dataset."""
    lock = FileLock(str(lock_file(root, dataset_id)))
    try:
        lock.acquire(timeout=0)
    except Timeout:
        if progress:
            print(f"waiting for another build of {dataset_id} to finish (it holds {lock.lock_file})", file=sys.stderr)
        lock.acquire()
    try:
        yield
    finally:
        lock.release()


def build(
    dataset: str | DatasetCard,
    root: Path | None = None,
    force: bool = False,
    progress: bool = True,
    check: bool = True,
    workers: int | None = None,
) -> Path:
    """Build a dataset into ``<root>/<id>`` (atomically: a temporary folder renamed at the end), under its lock.

    Returns the folder. An existing build is kept unless ``force``, if it verifies (``_check_existing``);
    otherwise ``DatasetError`` names what is wrong and the ``--force`` that rebuilds it. ``workers``
    processes simulate candidate episodes (default: one per CPU); the bytes do not depend on it. The result must
    match the card's manifest; a mismatch raises ``DatasetError`` (and keeps the build aside
    for inspection as ``<id>.mismatch``). A data root that cannot be written is a one-line
    ``DatasetError`` naming it and ``$MQME_DATA_DIR``.
    """
    card = resolve_card(dataset)
    root = root or data_root()
    try:
        root.mkdir(parents=True, exist_ok=True)
        with _build_lock(root, card.id, progress):
            return _build_locked(card, root, force, progress, check, workers)
    except OSError as err:
        where = f"{err.strerror or err}: {err.filename}" if err.filename else f"{err.strerror or err}"
        raise DatasetError(
            f"cannot build {card.id} in the data root {root} ({where}); "
            f"set ${DATA_DIR_ENV} to a writable folder to build it there"
        ) from err


def _build_locked(card: DatasetCard, root: Path, force: bool, progress: bool, check: bool, workers: int | None) -> Path:
    """``build``'s work, with the lock held: nothing else writes the dataset's folders meanwhile."""
    dataset_id = card.id
    final = root / dataset_id
    if (final.exists() or final.is_symlink()) and not force:
        _check_existing(final, card, check)
        return final
    tmp = root / f"{dataset_id}.partial"
    if tmp.exists() or tmp.is_symlink():  # left by a build that died: the lock says none is running
        if progress:
            print(f"removing {tmp}, left unfinished by an earlier build", file=sys.stderr)
        _remove(tmp)
    total = len(card.embodiments) * sum(card.episodes_per_split(s) for s in SPLITS)
    n_workers = workers or os.cpu_count() or 1
    with (
        tqdm(total=total, desc=f"building {dataset_id}", unit="episode", disable=not progress) as bar,
        get_context("fork").Pool(n_workers) if n_workers > 1 else nullcontext() as pool,
    ):
        for emb in card.embodiments:
            bar.set_postfix(embodiment=emb)
            for split, episodes in generate_embodiment(card, emb, pool, bar.update).items():
                write_split(tmp / emb / split, episodes)
    write_generation(tmp, card)
    manifest = manifest_of(tmp, card)
    if check and manifest != card.manifest:
        aside = root / f"{dataset_id}.mismatch"
        _remove(aside)
        tmp.rename(aside)
        differ = sorted(k for k in manifest if manifest[k] != card.manifest.get(k))
        raise DatasetError(
            f"building {dataset_id} did not reproduce its manifest ({len(differ)} files differ, e.g. "
            f"{differ[:3]}); the build is kept at {aside}. mqme-bench {mqme_bench.__version__}"
        )
    _replace(tmp, final)
    return final


def _check_existing(final: Path, card: DatasetCard, check: bool) -> None:
    """Reuse ``final`` only if it is a whole build of ``card``: a folder with every file, each matching the manifest
    (with ``check`` and a card that has one), and the card's generating fields; else ``DatasetError``."""
    parts = [(e, s) for e in card.embodiments for s in SPLITS]
    if not final.is_dir():
        bad = [f"{final} is not a folder"]
    else:
        bad = find_problems(final, card, parts, hashes=check and bool(card.manifest))
    if bad:
        shown = bad[:8] + ([f"... and {len(bad) - 8} more"] if len(bad) > 8 else [])
        raise DatasetError(
            f"{card.id} at {final} exists but is not a valid build (kept as it is):\n  "
            + "\n  ".join(shown)
            + f"\nrebuild it with `mqme-bench dataset build {card.id} --force`"
        )


def _replace(tmp: Path, final: Path) -> None:
    """Rename the finished ``tmp`` to ``final``. An existing ``final`` (``force``) is first renamed aside to
    ``<id>.old`` and removed after; both renames happen under the swap lock, so no load runs between them
    (it would find no dataset) or reads a file of the old one as it is removed."""
    old = final.with_name(final.name + ".old")
    _remove(old)
    with swap_lock(final.parent, final.name, exclusive=True):
        if final.exists() or final.is_symlink():
            final.rename(old)
        tmp.rename(final)
    _remove(old)


def _remove(path: Path) -> None:
    """Remove a folder tree, or a file or link (a link's target is left alone); nothing if absent."""
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path)
    else:
        path.unlink(missing_ok=True)


def record_manifest(dataset_id: str, folder: Path) -> Path:
    """Write the sha256 manifest of a fresh build into the shipped card (maintainers, editable installs)."""
    card = get_card(dataset_id)
    recorded = DatasetCard(**{**card.__dict__, "manifest": manifest_of(folder, card)})
    path = CARDS_DIR / f"{dataset_id}.json"
    path.write_text(recorded.to_json())
    return path

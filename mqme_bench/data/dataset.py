"""Episodes on disk: layout, integrity checks and loading.

A built dataset lives under ``<root>/<dataset-id>/<embodiment>/<split>/`` as plain ``.npy``
arrays (no pickles), one set per embodiment and split:

| file | shape | content |
|---|---|---|
| ``states.npy`` | ``(sum(T_i + 1), 20)`` float64 | world states, reset state first, episode after episode |
| ``actions.npy`` | ``(sum(T_i), action_dim)`` float32 | actions taken |
| ``rewards.npy`` | ``(sum(T_i),)`` float64 | ground-truth rewards (fraction of blocks in the goal) |
| ``episodes.npy`` | ``(E,)`` structured | per episode: id, length, final blocks, noise, seed, policy |

Beside them, ``generation.json`` records the card's generating fields (``GENERATING_FIELDS``: what
the bytes depend on). Frames are not stored: they are rendered on demand from the world states by
the environment's own renderer, at any size. Every load checks each file's sha256 against the
card's manifest and the recorded generating fields against the card's, and parses the very bytes
it hashed (each file is read once, a regular file of at most ``MAX_FILE_BYTES``), holding the
dataset's swap lock shared meanwhile: a ``--force`` rebuild renames its result into place only
between loads, so a load sees the old dataset or the new one, whole.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import cast

import numpy as np
from numpy.typing import NDArray

from mqme_bench.data import frame_cache
from mqme_bench.data.cards import SPLITS, DatasetCard, resolve_card
from mqme_bench.data.files import atomic_write, read_regular, swap_lock
from mqme_bench.envs.embodiments import get_embodiment
from mqme_bench.envs.geometry import STATE_DIM
from mqme_bench.envs.render import SceneStyle, get_renderer

DATA_DIR_ENV = "MQME_DATA_DIR"
FILES = ("states.npy", "actions.npy", "rewards.npy", "episodes.npy")
GENERATION_FILE = "generation.json"
MAX_FILE_BYTES = 2**30
"""Largest data file read (the largest shipped one is about 15 MB)."""
GENERATING_FIELDS = ("embodiments", "per_level", "noise_levels", "seed", "env_kwargs", "generator")
"""The card's fields the data's bytes depend on (not the renderer version: frames are not stored)."""
EPISODE_DTYPE = np.dtype(
    [
        ("episode_id", "<i8"),
        ("length", "<i8"),
        ("final_blocks", "<i8"),
        ("noise", "<f8"),
        ("seed", "<i8"),
        ("policy", "<U32"),
    ]
)


class DatasetError(RuntimeError):
    """A dataset is missing, incomplete or does not match its manifest."""


def data_root() -> Path:
    """Where datasets are built and read: ``$MQME_DATA_DIR``, else ``~/.cache/mqme-bench/datasets``."""
    env = os.environ.get(DATA_DIR_ENV)
    return Path(env) if env else Path.home() / ".cache" / "mqme-bench" / "datasets"


def sha256_file(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()


@dataclass(frozen=True)
class Episode:
    """One demonstration: world states, actions and rewards, plus how it was made.

    Attributes:
        dataset_id: the dataset version it belongs to.
        embodiment: lowercase embodiment name.
        split: ``"train"`` or ``"test"``.
        episode_id: index unique within (dataset, embodiment, split).
        states: ``(T + 1, 20)`` float64 world states (the reset state first).
        actions: ``(T, action_dim)`` float32.
        rewards: ``(T,)`` float64 ground-truth rewards.
        final_blocks: blocks in the goal at the last step (0..3).
        noise: probability of a random action at each step of the generating policy.
        seed: the ``reset(seed=...)`` that produced the layout.
        policy: name of the generating policy.
    """

    dataset_id: str
    embodiment: str
    split: str
    episode_id: int
    states: NDArray[np.float64]
    actions: NDArray[np.float32]
    rewards: NDArray[np.float64]
    final_blocks: int
    noise: float
    seed: int
    policy: str

    @property
    def key(self) -> tuple[str, str, int]:
        """(embodiment, split, episode_id): unique within a dataset."""
        return (self.embodiment, self.split, self.episode_id)

    @property
    def length(self) -> int:
        return len(self.rewards)

    @property
    def ground_truth_return(self) -> float:
        return float(self.rewards.sum())

    @property
    def mean_reward(self) -> float:
        """Mean ground-truth reward per step: the quality score q the labelers rank by."""
        return float(self.rewards.mean())

    def frames(self, size: int | tuple[int, int] = 112, cache_dir: Path | None = None) -> NDArray[np.uint8]:
        """All ``T + 1`` frames ``(T + 1, H, W, 3)`` uint8, rendered from the world states.

        With ``cache_dir``, frames are kept there after the first render (``frame_cache``): a
        cached file is returned only if this user's key vouches that it was rendered from exactly
        these world states, scene, size and renderer; anything else is rendered again and rewritten.
        """
        style = SceneStyle(embodiment=self.embodiment)
        if cache_dir is None:
            return get_renderer(style, size).render_batch(self.states)
        hw = (size, size) if isinstance(size, int) else cast(tuple[int, int], tuple(size))
        path = frame_cache.entry_path(cache_dir, self.dataset_id, self.embodiment, self.split, self.episode_id, hw)
        key = frame_cache.content_key(self.states, style, hw)
        cached = frame_cache.read(path, key, (len(self.states), *hw, 3))
        if cached is not None:
            return cached
        frames = get_renderer(style, size).render_batch(self.states)
        frame_cache.write(path, key, frames)
        return frames


class EpisodeSet(Sequence[Episode]):
    """An ordered, read-only collection of episodes (one or more embodiments and splits)."""

    def __init__(self, episodes: Sequence[Episode]):
        self._episodes = tuple(episodes)

    def __len__(self) -> int:
        return len(self._episodes)

    def __getitem__(self, i):
        if isinstance(i, slice):
            return EpisodeSet(self._episodes[i])
        return self._episodes[i]

    def __iter__(self) -> Iterator[Episode]:
        return iter(self._episodes)

    @cached_property
    def embodiments(self) -> tuple[str, ...]:
        return tuple(dict.fromkeys(e.embodiment for e in self._episodes))

    def where(self, embodiments: str | Sequence[str] | None = None, split: str | None = None) -> EpisodeSet:
        """The episodes of the given embodiments (a name or names) and/or split."""
        keep = {embodiments} if isinstance(embodiments, str) else None if embodiments is None else set(embodiments)
        return EpisodeSet(
            [
                e
                for e in self._episodes
                if (keep is None or e.embodiment in keep) and (split is None or e.split == split)
            ]
        )

    def counts(self) -> dict[tuple[str, str, int], int]:
        """Episodes per (embodiment, split, final blocks)."""
        out: dict[tuple[str, str, int], int] = {}
        for e in self._episodes:
            k = (e.embodiment, e.split, e.final_blocks)
            out[k] = out.get(k, 0) + 1
        return out


def _atomic_save(path: Path, array: np.ndarray) -> None:
    buffer = io.BytesIO()
    np.save(buffer, array, allow_pickle=False)
    atomic_write(path, buffer.getvalue())


def write_split(folder: Path, episodes: Sequence[Episode]) -> None:
    """Write one (embodiment, split) of episodes as the four arrays, each atomically."""
    meta = np.array(
        [(e.episode_id, e.length, e.final_blocks, e.noise, e.seed, e.policy) for e in episodes], dtype=EPISODE_DTYPE
    )
    if not episodes:  # a split a card leaves empty (e.g. a test-only stress set)
        _atomic_save(folder / "states.npy", np.empty((0, STATE_DIM)))
        _atomic_save(folder / "actions.npy", np.empty((0, 0), np.float32))
        _atomic_save(folder / "rewards.npy", np.empty(0))
        _atomic_save(folder / "episodes.npy", meta)
        return
    _atomic_save(folder / "states.npy", np.concatenate([e.states for e in episodes]))
    _atomic_save(folder / "actions.npy", np.concatenate([e.actions for e in episodes]))
    _atomic_save(folder / "rewards.npy", np.concatenate([e.rewards for e in episodes]))
    _atomic_save(folder / "episodes.npy", meta)


def manifest_of(folder: Path, card: DatasetCard) -> dict[str, str]:
    """sha256 of every file a built dataset must have; ``DatasetError`` naming any that are missing."""
    out, missing = {}, []
    for emb in card.embodiments:
        for split in SPLITS:
            for name in FILES:
                rel = f"{emb}/{split}/{name}"
                path = folder / rel
                if path.is_file():
                    out[rel] = sha256_file(path)
                else:
                    missing.append(rel)
    if missing:
        raise DatasetError(
            f"{card.id} at {folder} is incomplete, missing {missing[:4]}{' ...' if len(missing) > 4 else ''}; "
            f"run `mqme-bench dataset build {card.id}`"
        )
    return out


def verify(dataset: str | DatasetCard, root: Path | None = None) -> DatasetCard:
    """Check every file of a built dataset against its card's manifest, and its generating fields against the
    card's (``generation_problems``); ``DatasetError`` on any difference."""
    card = resolve_card(dataset)
    root = root or data_root()
    with swap_lock(root, card.id, exclusive=False):
        _check(root / card.id, card, [(e, s) for e in card.embodiments for s in SPLITS])
    return card


def generating_fields(card: DatasetCard) -> dict:
    """The card's ``GENERATING_FIELDS`` as JSON values: what a build records in ``generation.json``."""
    data = json.loads(card.to_json())
    return {name: data[name] for name in GENERATING_FIELDS}


def write_generation(folder: Path, card: DatasetCard) -> None:
    """Record the card's generating fields in ``<folder>/generation.json`` (atomically)."""
    atomic_write(folder / GENERATION_FILE, (json.dumps(generating_fields(card), indent=2) + "\n").encode())


def generation_problems(folder: Path, card: DatasetCard, record_if_absent: bool) -> list[str]:
    """The generating fields in which ``<folder>/generation.json`` differs from the card, one line each.

    A folder without the file was built before builds wrote it. With ``record_if_absent`` (the
    caller has just matched its files to the card's manifest, so the card describes them) the
    card's fields are accepted and written there now (skipped if the folder is read-only), and
    later checks compare against them; without it, the absent file is itself the problem.
    """
    path = folder / GENERATION_FILE
    if not path.is_file():
        if not record_if_absent:
            return [f"{GENERATION_FILE}: missing"]
        try:
            write_generation(folder, card)
        except OSError:
            pass
        return []
    try:
        recorded = json.loads(path.read_text())
    except (OSError, ValueError) as err:
        return [f"{GENERATION_FILE}: unreadable ({err})"]
    if not isinstance(recorded, dict):
        return [f"{GENERATION_FILE}: not a JSON object"]
    expected = generating_fields(card)
    return [
        f"{GENERATION_FILE}: built with {name} {recorded.get(name)!r}, the card has {expected[name]!r}"
        for name in GENERATING_FIELDS
        if recorded.get(name) != expected[name]
    ]


def find_problems(
    folder: Path,
    card: DatasetCard,
    parts: Sequence[tuple[str, str]],
    hashes: bool = True,
    verified: dict[str, bytes] | None = None,
) -> list[str]:
    """What is wrong with the ``parts`` (embodiment, split) of a built dataset, one line each: a part's folder or a
    file missing, not a regular file, too large, or (with ``hashes``) not matching the card's manifest; if the files
    are fine, ``generation_problems``. With ``verified``, the bytes of each file that matched go there under its
    relative path: the caller parses those, never the file a second time."""
    bad = []
    for emb, split in parts:
        if not (folder / emb / split).is_dir():
            bad.append(f"{emb}/{split}/: missing")
            continue
        for name in FILES:
            rel = f"{emb}/{split}/{name}"
            path = folder / rel
            if not hashes:
                bad += [] if path.is_file() else [f"{rel}: missing"]
                continue
            try:
                data = read_regular(path, MAX_FILE_BYTES)
            except FileNotFoundError:
                bad.append(f"{rel}: missing")
                continue
            except (OSError, ValueError) as err:
                bad.append(f"{rel}: unreadable ({err})")
                continue
            digest = hashlib.sha256(data).hexdigest()
            if digest != card.manifest.get(rel):
                bad.append(f"{rel}: sha256 {digest[:12]}... != manifest {card.manifest.get(rel, 'none')[:12]}...")
            elif verified is not None:
                verified[rel] = data
    return bad or generation_problems(folder, card, record_if_absent=hashes)


def _check(
    folder: Path, card: DatasetCard, parts: Sequence[tuple[str, str]], verified: dict[str, bytes] | None = None
) -> None:
    if not folder.is_dir():
        raise DatasetError(
            f"dataset {card.id} is not built at {folder}; run `mqme-bench dataset build {card.id}` "
            f"(or set ${DATA_DIR_ENV} to where it is)"
        )
    if not card.manifest:
        raise DatasetError(f"card {card.id} has no manifest to check against")
    bad = find_problems(folder, card, parts, verified=verified)
    if bad:
        raise DatasetError(
            f"dataset {card.id} at {folder} does not match its card:\n  "
            + "\n  ".join(bad)
            + f"\nrebuild it with `mqme-bench dataset build {card.id} --force`"
        )


def load(
    dataset: str | DatasetCard,
    split: str | None = "train",
    embodiments: str | Sequence[str] | None = None,
    root: Path | None = None,
) -> EpisodeSet:
    """Load a built dataset, offline, after checking its files against the card's manifest.

    Args:
        dataset: a dataset id, e.g. ``"mqme-sweep-v0"``, or a card.
        split: ``"train"``, ``"test"`` or ``None`` for both.
        embodiments: names to load, each at most once, or one name (default ``None``: all of the card's;
            an empty list is an error, not "all").
        root: data root (default ``data_root()``).
    """
    card = resolve_card(dataset)
    splits = SPLITS if split is None else (split,)
    if any(s not in SPLITS for s in splits):
        raise ValueError(f"unknown split {split!r}; choose one of {list(SPLITS)} or None")
    if isinstance(embodiments, str):
        embodiments = (embodiments,)
    if embodiments is not None and len(embodiments) == 0:
        raise ValueError(f"no embodiments asked for; name some of {list(card.embodiments)}, or pass None for all")
    embs = tuple(get_embodiment(e).name for e in (card.embodiments if embodiments is None else embodiments))
    twice = sorted({e for e in embs if embs.count(e) > 1})
    if twice:
        raise ValueError(f"embodiments {twice} are asked for more than once; name each at most once")
    missing = [e for e in embs if e not in card.embodiments]
    if missing:
        raise ValueError(f"{card.id} has no embodiments {missing}; it has {list(card.embodiments)}")
    root = root or data_root()
    parts = [(e, s) for e in embs for s in splits]
    verified: dict[str, bytes] = {}
    with swap_lock(root, card.id, exclusive=False):
        _check(root / card.id, card, parts, verified)
    episodes: list[Episode] = []
    for emb, s in parts:
        arrays = {name: verified.pop(f"{emb}/{s}/{name}") for name in FILES}
        episodes.extend(_parse_split(arrays, card.id, emb, s))
    return EpisodeSet(episodes)


def _parse_split(files: dict[str, bytes], dataset_id: str, embodiment: str, split: str) -> list[Episode]:
    """The episodes of one (embodiment, split) from the bytes of its ``FILES``."""
    arrays = {name: np.load(io.BytesIO(data), allow_pickle=False) for name, data in files.items()}
    meta = arrays["episodes.npy"]
    episodes, s0, a0 = [], 0, 0
    for row in meta:
        t = int(row["length"])
        episodes.append(
            Episode(
                dataset_id=dataset_id,
                embodiment=embodiment,
                split=split,
                episode_id=int(row["episode_id"]),
                states=arrays["states.npy"][s0 : s0 + t + 1],
                actions=arrays["actions.npy"][a0 : a0 + t],
                rewards=arrays["rewards.npy"][a0 : a0 + t],
                final_blocks=int(row["final_blocks"]),
                noise=float(row["noise"]),
                seed=int(row["seed"]),
                policy=str(row["policy"]),
            )
        )
        s0, a0 = s0 + t + 1, a0 + t
    return episodes

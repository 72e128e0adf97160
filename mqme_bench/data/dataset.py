"""Episodes on disk: layout, integrity checks and loading.

A built dataset lives under ``<root>/<dataset-id>/<embodiment>/<split>/`` as plain ``.npy``
arrays (no pickles), one set per embodiment and split:

| file | shape | content |
|---|---|---|
| ``states.npy`` | ``(sum(T_i + 1), 20)`` float64 | world states, reset state first, episode after episode |
| ``actions.npy`` | ``(sum(T_i), action_dim)`` float32 | actions taken |
| ``rewards.npy`` | ``(sum(T_i),)`` float64 | ground-truth rewards (fraction of blocks in the goal) |
| ``episodes.npy`` | ``(E,)`` structured | per episode: id, length, final blocks, noise, seed, policy |

Frames are not stored: they are rendered on demand from the world states by the environment's
own renderer, at any size. Every load checks each file's sha256 against the card's manifest.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from mqme_bench.data.cards import SPLITS, DatasetCard, resolve_card
from mqme_bench.envs.embodiments import get_embodiment
from mqme_bench.envs.geometry import STATE_DIM
from mqme_bench.envs.render import SceneStyle, get_renderer

DATA_DIR_ENV = "MQME_DATA_DIR"
FILES = ("states.npy", "actions.npy", "rewards.npy", "episodes.npy")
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

        With ``cache_dir``, frames are kept there as ``.npy`` after the first render.
        """
        style = SceneStyle(embodiment=self.embodiment)
        if cache_dir is None:
            return get_renderer(style, size).render_batch(self.states)
        h, w = (size, size) if isinstance(size, int) else size
        path = Path(cache_dir) / self.dataset_id / self.embodiment / self.split / f"{h}x{w}" / f"{self.episode_id}.npy"
        if path.is_file():
            return np.load(path, allow_pickle=False)
        frames = get_renderer(style, size).render_batch(self.states)
        _atomic_save(path, frames)
        return frames


class EpisodeSet(Sequence[Episode]):
    """An ordered, read-only collection of episodes (one or more embodiments and splits)."""

    def __init__(self, episodes: Sequence[Episode]):
        self._episodes = tuple(episodes)

    def __len__(self) -> int:
        return len(self._episodes)

    def __getitem__(self, i):  # type: ignore[override]
        if isinstance(i, slice):
            return EpisodeSet(self._episodes[i])
        return self._episodes[i]

    def __iter__(self) -> Iterator[Episode]:
        return iter(self._episodes)

    @cached_property
    def embodiments(self) -> tuple[str, ...]:
        return tuple(dict.fromkeys(e.embodiment for e in self._episodes))

    def where(self, embodiments: Sequence[str] | None = None, split: str | None = None) -> EpisodeSet:
        """The episodes of the given embodiments and/or split."""
        keep = set(embodiments) if embodiments is not None else None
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
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + f".tmp{os.getpid()}")
    with open(tmp, "wb") as f:
        np.save(f, array, allow_pickle=False)
    os.replace(tmp, path)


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
    """Check every file of a built dataset against its card's manifest; ``DatasetError`` on any difference."""
    card = resolve_card(dataset)
    folder = (root or data_root()) / card.id
    _check(folder, card, [(e, s) for e in card.embodiments for s in SPLITS])
    return card


def _check(folder: Path, card: DatasetCard, parts: Sequence[tuple[str, str]]) -> None:
    if not folder.is_dir():
        raise DatasetError(
            f"dataset {card.id} is not built at {folder}; run `mqme-bench dataset build {card.id}` "
            f"(or set ${DATA_DIR_ENV} to where it is)"
        )
    if not card.manifest:
        raise DatasetError(f"card {card.id} has no manifest to check against")
    bad = []
    for emb, split in parts:
        for name in FILES:
            rel = f"{emb}/{split}/{name}"
            path = folder / rel
            if not path.is_file():
                bad.append(f"{rel}: missing")
            elif (digest := sha256_file(path)) != card.manifest.get(rel):
                bad.append(f"{rel}: sha256 {digest[:12]}... != manifest {card.manifest.get(rel, 'none')[:12]}...")
    if bad:
        raise DatasetError(
            f"dataset {card.id} at {folder} does not match its manifest:\n  "
            + "\n  ".join(bad)
            + f"\nrebuild it with `mqme-bench dataset build {card.id} --force`"
        )


def load(
    dataset: str | DatasetCard,
    split: str | None = "train",
    embodiments: Sequence[str] | None = None,
    root: Path | None = None,
) -> EpisodeSet:
    """Load a built dataset, offline, after checking its files against the card's manifest.

    Args:
        dataset: a dataset id, e.g. ``"mqme-sweep-v0"``, or a card.
        split: ``"train"``, ``"test"`` or ``None`` for both.
        embodiments: lowercase names to load (default: all of the card's).
        root: data root (default ``data_root()``).
    """
    card = resolve_card(dataset)
    splits = SPLITS if split is None else (split,)
    if any(s not in SPLITS for s in splits):
        raise ValueError(f"unknown split {split!r}; choose one of {list(SPLITS)} or None")
    embs = tuple(get_embodiment(e).name for e in (embodiments or card.embodiments))
    missing = [e for e in embs if e not in card.embodiments]
    if missing:
        raise ValueError(f"{card.id} has no embodiments {missing}; it has {list(card.embodiments)}")
    folder = (root or data_root()) / card.id
    parts = [(e, s) for e in embs for s in splits]
    _check(folder, card, parts)
    episodes: list[Episode] = []
    for emb, s in parts:
        episodes.extend(_read_split(folder / emb / s, card.id, emb, s))
    return EpisodeSet(episodes)


def _read_split(folder: Path, dataset_id: str, embodiment: str, split: str) -> list[Episode]:
    arrays = {name: np.load(folder / name, allow_pickle=False) for name in FILES}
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

"""PyTorch datasets over episodes: frame clips, preference pairs and ranked triplets.

This is the only module of the package that imports torch (``pip install "mqme-bench[torch]"``).

Every item is a *clip*: ``frames_per_clip`` frame indices drawn from the episode's ``T + 1``
frames uniformly without replacement (with replacement if the episode has fewer frames), sorted
ascending, and those frames rendered on demand (``render_frames``: the pixels of
``Episode.frames(size)``, from ``cache_dir`` when given). A clip is a dict:

| key | type | content |
|---|---|---|
| ``frames`` | uint8 tensor ``(K, 3, H, W)`` | RGB in 0..255, channels first; use ``frames.float() / 255`` |
| ``frame_idx`` | int64 tensor ``(K,)`` | the sampled frame indices, sorted (0 = reset state) |
| ``num_frames`` | int64 tensor ``()`` | ``T + 1``, to normalise ``frame_idx`` to episode progress |
| ``episode`` | int64 tensor ``()`` | the episode's index in the ``EpisodeSet`` |
| ``embodiment`` | str | lowercase embodiment name (a list of str once batched) |
| ``quality`` | float32 tensor ``()`` | mean ground-truth reward per step, in [0, 1] |

Frames stay uint8 so DataLoader workers move 4x fewer bytes; convert on the device.

Sampling is a pure function of ``(seed, epoch, index)``: item ``index`` draws from
``numpy.random.default_rng([seed, epoch, index])``, so any number of DataLoader workers (and the
main process) return the same items. Call ``set_epoch(epoch)`` before iterating each epoch for
fresh clips; the epoch lives in shared memory, so ``persistent_workers=True`` sees it too.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from numpy.typing import ArrayLike, NDArray
from torch.utils.data import Dataset
from tqdm import tqdm

from mqme_bench.data.dataset import Episode
from mqme_bench.envs.render import SceneStyle, get_renderer

Clip = dict[str, Any]


def sample_frame_indices(num_frames: int, frames_per_clip: int, rng: np.random.Generator) -> NDArray[np.int64]:
    """``frames_per_clip`` sorted indices into ``num_frames`` frames.

    Uniform without replacement when ``num_frames >= frames_per_clip``, else with replacement
    (so indices repeat), always sorted ascending: ``(frames_per_clip,)`` int64.
    """
    if num_frames < 1 or frames_per_clip < 1:
        raise ValueError(f"need num_frames >= 1 and frames_per_clip >= 1, got {num_frames} and {frames_per_clip}")
    idx = rng.choice(num_frames, size=frames_per_clip, replace=num_frames < frames_per_clip)
    return np.sort(idx).astype(np.int64)


def render_frames(
    episode: Episode, frame_idx: NDArray[np.int64], size: int | tuple[int, int] = 112, cache_dir: Path | None = None
) -> NDArray[np.uint8]:
    """Frames ``frame_idx`` of an episode: ``(K, H, W, 3)`` uint8, equal to ``episode.frames(size)[frame_idx]``.

    Without ``cache_dir`` only the K requested frames are drawn (the renderer is safe in forked
    DataLoader workers: they render serially). With ``cache_dir`` the whole episode is rendered
    once and read back from the cache afterwards (``warm_cache`` fills it up front).
    """
    if cache_dir is not None:
        return episode.frames(size, cache_dir=cache_dir)[frame_idx]
    return get_renderer(SceneStyle(embodiment=episode.embodiment), size).render_batch(episode.states[frame_idx])


class _ClipDataset(Dataset):
    """Shared machinery: the episodes, the clip sampler and the epoch."""

    def __init__(
        self,
        episodes: Sequence[Episode],
        frames_per_clip: int = 40,
        size: int | tuple[int, int] = 112,
        seed: int = 0,
        cache_dir: Path | None = None,
    ):
        if frames_per_clip < 1:
            raise ValueError(f"frames_per_clip must be >= 1, got {frames_per_clip}")
        if seed < 0:
            raise ValueError(f"seed must be >= 0, got {seed}")
        self.episodes = episodes
        self.frames_per_clip = int(frames_per_clip)
        self.size = size
        self.seed = int(seed)
        self.cache_dir = cache_dir
        # In shared memory: workers (forked, spawned or persistent) see set_epoch.
        self._epoch = torch.zeros((), dtype=torch.int64).share_memory_()

    if TYPE_CHECKING:  # each subclass defines its length

        def __len__(self) -> int: ...

    @property
    def epoch(self) -> int:
        return int(self._epoch.item())

    def set_epoch(self, epoch: int) -> None:
        """Draw the clips of ``epoch`` from now on (call it before iterating the DataLoader)."""
        if epoch < 0:
            raise ValueError(f"epoch must be >= 0, got {epoch}")
        self._epoch.fill_(int(epoch))

    def warm_cache(self, progress: bool = False) -> None:
        """Render every episode into ``cache_dir`` now (in this process), so workers only read it."""
        if self.cache_dir is None:
            raise ValueError("warm_cache needs a cache_dir")
        for episode in tqdm(self.episodes, desc="render frames", unit="episode", disable=not progress):
            episode.frames(self.size, cache_dir=self.cache_dir)

    def rng(self, index: int) -> np.random.Generator:
        """The generator item ``index`` draws from this epoch: ``default_rng([seed, epoch, index])``."""
        return np.random.default_rng([self.seed, self.epoch, int(index)])

    def clip(self, episode_index: int, rng: np.random.Generator) -> Clip:
        """One clip of episode ``episode_index`` (see the module docstring for the keys)."""
        episode = self.episodes[episode_index]
        idx = sample_frame_indices(len(episode.states), self.frames_per_clip, rng)
        frames = render_frames(episode, idx, self.size, self.cache_dir)  # (K, H, W, 3)
        return {
            "frames": torch.from_numpy(np.ascontiguousarray(frames.transpose(0, 3, 1, 2))),
            "frame_idx": torch.from_numpy(idx),
            "num_frames": torch.tensor(len(episode.states), dtype=torch.int64),
            "episode": torch.tensor(int(episode_index), dtype=torch.int64),
            "embodiment": episode.embodiment,
            "quality": torch.tensor(episode.mean_reward, dtype=torch.float32),
        }

    def _check_index(self, index: int) -> int:
        n = len(self)
        if not -n <= index < n:
            raise IndexError(f"index {index} out of range for {type(self).__name__} of length {n}")
        return index % n


class FrameClips(_ClipDataset):
    """One clip per episode: item ``i`` is a clip of ``episodes[i]`` (a dict, module docstring).

    Args:
        episodes: an ``EpisodeSet`` (or any sequence of episodes).
        frames_per_clip: K, frames per clip.
        size: frame size, ``int`` for square or ``(height, width)``.
        seed: base seed (>= 0) of the clip sampling.
        cache_dir: passed to ``Episode.frames`` to keep rendered frames on disk.
    """

    def __len__(self) -> int:
        return len(self.episodes)

    def __getitem__(self, index: int) -> Clip:
        index = self._check_index(index)
        return self.clip(index, self.rng(index))


def _index_array(name: str, values: ArrayLike, n_episodes: int) -> NDArray[np.int64]:
    arr = np.asarray(values)
    if arr.ndim != 1 or (arr.size and not np.issubdtype(arr.dtype, np.integer)):
        raise ValueError(f"{name} must be a 1-D integer array, got shape {arr.shape} dtype {arr.dtype}")
    arr = arr.astype(np.int64)
    if arr.size and (arr.min() < 0 or arr.max() >= n_episodes):
        raise ValueError(f"{name} indexes outside the {n_episodes} episodes (min {arr.min()}, max {arr.max()})")
    return arr


def _same_lengths(**arrays: NDArray) -> None:
    lengths = {k: len(v) for k, v in arrays.items()}
    if len(set(lengths.values())) > 1:
        raise ValueError(f"label arrays differ in length: {lengths}")


class PreferencePairs(_ClipDataset):
    """Preference-labelled pairs: item ``i`` is ``{"first": clip, "second": clip, "p_first": float32 ()}``.

    ``p_first[i]`` is the probability that ``episodes[first[i]]`` is preferred (1.0, 0.0, or soft,
    e.g. 0.5 for a tie). Both clips draw from the item's one generator, first then second.

    Args:
        episodes: the labelled ``EpisodeSet``.
        first, second: ``(N,)`` integer indices into ``episodes``.
        p_first: ``(N,)`` floats in [0, 1].
        frames_per_clip, size, seed, cache_dir: as for ``FrameClips``.
    """

    def __init__(
        self,
        episodes: Sequence[Episode],
        first: ArrayLike,
        second: ArrayLike,
        p_first: ArrayLike,
        frames_per_clip: int = 40,
        size: int | tuple[int, int] = 112,
        seed: int = 0,
        cache_dir: Path | None = None,
    ):
        super().__init__(episodes, frames_per_clip, size, seed, cache_dir)
        n = len(episodes)
        self.first = _index_array("first", first, n)
        self.second = _index_array("second", second, n)
        self.p_first = np.asarray(p_first, np.float64).reshape(-1)
        _same_lengths(first=self.first, second=self.second, p_first=self.p_first)
        if self.p_first.size and not (np.all(self.p_first >= 0.0) and np.all(self.p_first <= 1.0)):
            raise ValueError("p_first must lie in [0, 1]")

    @classmethod
    def from_labels(cls, episodes: Sequence[Episode], labels: Any, **kwargs: Any) -> PreferencePairs:
        """From any object with ``first``, ``second`` and ``p_first`` arrays (e.g. ``PreferenceLabels``)."""
        return cls(episodes, labels.first, labels.second, labels.p_first, **kwargs)

    def __len__(self) -> int:
        return len(self.first)

    def __getitem__(self, index: int) -> dict[str, Any]:
        index = self._check_index(index)
        rng = self.rng(index)
        return {
            "first": self.clip(int(self.first[index]), rng),
            "second": self.clip(int(self.second[index]), rng),
            "p_first": torch.tensor(self.p_first[index], dtype=torch.float32),
        }


class Triplets(_ClipDataset):
    """Ranked triplets ``best > middle > worst``: item ``i`` is ``{"best": clip, "middle": clip, "worst": clip}``.

    The three clips draw from the item's one generator, in that order.

    Args:
        episodes: the labelled ``EpisodeSet``.
        best, middle, worst: ``(N,)`` integer indices into ``episodes``.
        frames_per_clip, size, seed, cache_dir: as for ``FrameClips``.
    """

    ROLES = ("best", "middle", "worst")

    def __init__(
        self,
        episodes: Sequence[Episode],
        best: ArrayLike,
        middle: ArrayLike,
        worst: ArrayLike,
        frames_per_clip: int = 40,
        size: int | tuple[int, int] = 112,
        seed: int = 0,
        cache_dir: Path | None = None,
    ):
        super().__init__(episodes, frames_per_clip, size, seed, cache_dir)
        n = len(episodes)
        self.best = _index_array("best", best, n)
        self.middle = _index_array("middle", middle, n)
        self.worst = _index_array("worst", worst, n)
        _same_lengths(best=self.best, middle=self.middle, worst=self.worst)

    @classmethod
    def from_labels(cls, episodes: Sequence[Episode], labels: Any, **kwargs: Any) -> Triplets:
        """From any object with ``best``, ``middle`` and ``worst`` arrays (e.g. ``TripletLabels``)."""
        return cls(episodes, labels.best, labels.middle, labels.worst, **kwargs)

    def __len__(self) -> int:
        return len(self.best)

    def __getitem__(self, index: int) -> dict[str, Any]:
        index = self._check_index(index)
        rng = self.rng(index)
        return {role: self.clip(int(getattr(self, role)[index]), rng) for role in self.ROLES}

"""Torch datasets: sorted, deterministic clips (any number of DataLoader workers) and labels passed through."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from conftest import play_up

from mqme_bench.data.dataset import EpisodeSet

torch = pytest.importorskip("torch")
from torch.utils.data import DataLoader  # noqa: E402

from mqme_bench.data.torch_data import FrameClips, PreferencePairs, Triplets, sample_frame_indices  # noqa: E402

K, SIZE = 8, 32


@pytest.fixture(scope="module")
def episodes() -> EpisodeSet:
    """Three LongStick episodes (51 frames), a Gripper one (101) and a 5-frame cut (shorter than a clip)."""
    eps = [play_up("longstick", s, s) for s in range(3)] + [play_up("gripper", 1, 0)]
    short = eps[1]
    short = dataclasses.replace(
        short, episode_id=9, states=short.states[:5], actions=short.actions[:4], rewards=short.rewards[:4]
    )
    return EpisodeSet(eps + [short])


def items(dataset: Any, num_workers: int, **kwargs: Any) -> list[Any]:
    loader = DataLoader(dataset, batch_size=2, shuffle=False, num_workers=num_workers, **kwargs)
    return list(loader)


def assert_same(a: Any, b: Any) -> None:
    if isinstance(a, dict):
        assert a.keys() == b.keys()
        for k in a:
            assert_same(a[k], b[k])
    elif isinstance(a, torch.Tensor):
        assert a.dtype == b.dtype and torch.equal(a, b)
    else:
        assert a == b


def test_sample_frame_indices_are_sorted_and_unique_when_the_episode_is_long_enough() -> None:
    rng = np.random.default_rng(0)
    idx = sample_frame_indices(51, 40, rng)
    assert idx.dtype == np.int64 and idx.shape == (40,)
    assert np.all(np.diff(idx) > 0) and idx.min() >= 0 and idx.max() < 51
    np.testing.assert_array_equal(sample_frame_indices(40, 40, rng), np.arange(40))


def test_sample_frame_indices_repeat_sorted_when_the_episode_is_short() -> None:
    idx = sample_frame_indices(5, 12, np.random.default_rng(0))
    assert idx.shape == (12,) and np.all(np.diff(idx) >= 0) and idx.max() < 5


def test_frame_clip_has_sorted_indices_and_the_episode_frames(episodes: EpisodeSet) -> None:
    ds = FrameClips(episodes, frames_per_clip=K, size=SIZE, seed=3)
    assert len(ds) == len(episodes)
    for i, e in enumerate(episodes):
        clip = ds[i]
        assert clip["frames"].dtype == torch.uint8 and clip["frames"].shape == (K, 3, SIZE, SIZE)
        idx = clip["frame_idx"].numpy()
        assert np.all(np.diff(idx) >= 0) and idx.max() < len(e.states)
        if len(e.states) >= K:
            assert len(set(idx.tolist())) == K  # without replacement
        want = e.frames(SIZE)[idx].transpose(0, 3, 1, 2)
        np.testing.assert_array_equal(clip["frames"].numpy(), want)
        assert clip["episode"].item() == i and clip["embodiment"] == e.embodiment
        assert clip["num_frames"].item() == len(e.states)
        assert clip["quality"].dtype == torch.float32
        assert clip["quality"].item() == pytest.approx(e.mean_reward)


def test_frame_clips_are_deterministic_per_seed_epoch_and_index(episodes: EpisodeSet) -> None:
    ds = FrameClips(episodes, frames_per_clip=K, size=SIZE, seed=3)
    again = FrameClips(episodes, frames_per_clip=K, size=SIZE, seed=3)
    assert_same(ds[0], again[0])
    rng = np.random.default_rng([3, 0, 2])
    np.testing.assert_array_equal(ds[2]["frame_idx"].numpy(), sample_frame_indices(51, K, rng))
    epoch0 = [ds[i]["frame_idx"] for i in range(3)]
    ds.set_epoch(1)
    assert ds.epoch == 1
    epoch1 = [ds[i]["frame_idx"] for i in range(3)]
    assert any(not torch.equal(a, b) for a, b in zip(epoch0, epoch1))
    other_seed = FrameClips(episodes, frames_per_clip=K, size=SIZE, seed=4)
    assert any(not torch.equal(a, other_seed[i]["frame_idx"]) for i, a in enumerate(epoch0))


def test_frame_clips_are_the_same_with_zero_and_two_workers(episodes: EpisodeSet) -> None:
    episodes[0].frames(SIZE)  # the parent has run the parallel batch renderer: forked workers must still work
    ds = FrameClips(episodes, frames_per_clip=K, size=SIZE, seed=5)
    ds.set_epoch(2)
    serial, parallel = items(ds, 0), items(ds, 2)
    assert len(serial) == 3
    for a, b in zip(serial, parallel):
        assert_same(a, b)
    assert serial[0]["frames"].shape == (2, K, 3, SIZE, SIZE)
    assert serial[0]["embodiment"] == ["longstick", "longstick"]


def test_frame_clips_from_a_warm_cache_dir_match_and_work_with_workers(episodes: EpisodeSet, tmp_path: Path) -> None:
    cached = FrameClips(episodes, frames_per_clip=K, size=SIZE, seed=5, cache_dir=tmp_path)
    cached.warm_cache()
    assert len(list(tmp_path.rglob("*.npy"))) == len(episodes)
    plain = FrameClips(episodes, frames_per_clip=K, size=SIZE, seed=5)
    for a, b, c in zip(items(cached, 2), items(cached, 0), items(plain, 0)):
        assert_same(a, b)
        assert_same(a, c)


def test_set_epoch_reaches_persistent_workers(episodes: EpisodeSet) -> None:
    ds = FrameClips(episodes[:2], frames_per_clip=K, size=SIZE, seed=5)
    loader = DataLoader(ds, batch_size=2, num_workers=2, persistent_workers=True)
    seen = []
    for epoch in range(2):
        ds.set_epoch(epoch)
        [batch] = list(loader)
        seen.append(batch["frame_idx"])
        ref = FrameClips(episodes[:2], frames_per_clip=K, size=SIZE, seed=5)
        ref.set_epoch(epoch)
        assert torch.equal(seen[-1], torch.stack([ref[0]["frame_idx"], ref[1]["frame_idx"]]))
    assert not torch.equal(seen[0], seen[1])


def test_preference_pairs_pass_labels_and_clips_through(episodes: EpisodeSet) -> None:
    first, second, p_first = np.array([0, 3, 4]), np.array([1, 2, 0]), np.array([1.0, 0.0, 0.5])
    ds = PreferencePairs(episodes, first, second, p_first, frames_per_clip=K, size=SIZE, seed=1)
    assert len(ds) == 3
    for i in range(3):
        item = ds[i]
        assert item["p_first"].dtype == torch.float32 and item["p_first"].item() == p_first[i]
        assert item["first"]["episode"].item() == first[i] and item["second"]["episode"].item() == second[i]
        rng = np.random.default_rng([1, 0, i])  # one generator per item: first's clip, then second's
        for role, j in (("first", first[i]), ("second", second[i])):
            idx = sample_frame_indices(len(episodes[j].states), K, rng)
            np.testing.assert_array_equal(item[role]["frame_idx"].numpy(), idx)
            np.testing.assert_array_equal(
                item[role]["frames"].numpy(), episodes[j].frames(SIZE)[idx].transpose(0, 3, 1, 2)
            )
    for a, b in zip(items(ds, 0), items(ds, 2)):
        assert_same(a, b)


def test_triplets_pass_labels_and_clips_through(episodes: EpisodeSet) -> None:
    labels = type(
        "TripletLabels", (), {"best": np.array([2, 3]), "middle": np.array([0, 1]), "worst": np.array([4, 2])}
    )
    ds = Triplets.from_labels(episodes, labels, frames_per_clip=K, size=SIZE, seed=2)
    assert len(ds) == 2
    batches = items(ds, 2)
    assert len(batches) == 1
    for role in ("best", "middle", "worst"):
        assert batches[0][role]["episode"].tolist() == getattr(labels, role).tolist()
        assert batches[0][role]["frames"].shape == (2, K, 3, SIZE, SIZE)
    assert_same(batches[0], items(ds, 0)[0])


def test_label_datasets_reject_bad_labels(episodes: EpisodeSet) -> None:
    n = len(episodes)
    with pytest.raises(ValueError, match="outside"):
        PreferencePairs(episodes, [0], [n], [1.0])
    with pytest.raises(ValueError, match="length"):
        PreferencePairs(episodes, [0, 1], [1], [1.0])
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        PreferencePairs(episodes, [0], [1], [1.5])
    with pytest.raises(ValueError, match="integer"):
        Triplets(episodes, [0.5], [1], [2])
    with pytest.raises(IndexError):
        FrameClips(episodes)[n]

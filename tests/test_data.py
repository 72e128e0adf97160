"""Datasets: deterministic builds, balanced splits, integrity checks, offline loading."""

from __future__ import annotations

import socket
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import mqme_bench
from mqme_bench.data import DatasetCard, DatasetError, get_card, load, verify
from mqme_bench.data.build import build, generate_embodiment
from mqme_bench.data.cards import SPLITS
from mqme_bench.data.dataset import FILES, manifest_of, sha256_file, write_split

TINY = DatasetCard(
    id="tiny-sweep-v0",
    description="two embodiments, a handful of episodes: for tests",
    embodiments=("longstick", "gripper"),
    per_level={"train": {0: 2, 3: 2}, "test": {0: 1, 3: 1}},
    noise_levels=(0.0, 1.0),
    seed=123,
)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory) -> tuple[DatasetCard, object]:
    """The tiny dataset, built once, with its manifest recorded in its card."""
    root = tmp_path_factory.mktemp("data")
    folder = build(TINY, root=root, check=False, progress=False, workers=1)
    card = DatasetCard(**{**TINY.__dict__, "manifest": manifest_of(folder, TINY)})
    return card, root


def test_shipped_cards_describe_the_papers_splits():
    mixed = get_card("mqme-sweep-v0")
    assert mixed.per_level == {"train": {0: 50, 1: 50, 2: 50, 3: 50}, "test": {0: 100, 1: 100, 2: 100, 3: 100}}
    assert mixed.embodiments == tuple(mqme_bench.EMBODIMENTS)
    expert = get_card("mqme-sweep-expert-v0")
    assert expert.per_level == {"train": {3: 900}, "test": {3: 100}}


def test_two_builds_give_the_same_manifest(tiny, tmp_path):
    card, _ = tiny
    again = build(TINY, root=tmp_path, check=False, progress=False, workers=2)  # workers do not change bytes
    assert manifest_of(again, TINY) == card.manifest


def test_each_split_is_balanced_across_final_blocks(tiny):
    card, root = tiny
    counts = load(card, split=None, root=root).counts()
    for emb in card.embodiments:
        for split, levels in card.per_level.items():
            for level, n in levels.items():
                assert counts[(emb, split, level)] == n


def test_no_two_episodes_are_identical(tiny):
    card, root = tiny
    episodes = load(card, split=None, root=root)
    assert len({e.states.tobytes() for e in episodes}) == len(episodes)


def test_an_episode_replays_bit_for_bit_from_its_seed_and_actions(tiny):
    card, root = tiny
    episode = load(card, split="train", embodiments=["gripper"], root=root)[0]
    env = gym.make(mqme_bench.get_embodiment("gripper").env_id)
    _, info = env.reset(seed=episode.seed)
    states = [info["world_state"]]
    for a in episode.actions:
        info = env.step(a)[4]
        states.append(info["world_state"])
    np.testing.assert_array_equal(np.array(states), episode.states)
    assert episode.final_blocks == info["blocks_in_goal"]


def test_frames_are_the_environments_frames(tiny, tmp_path):
    card, root = tiny
    episode = load(card, split="test", embodiments=["longstick"], root=root)[0]
    frames = episode.frames(112)
    assert frames.shape == (episode.length + 1, 112, 112, 3)
    np.testing.assert_array_equal(frames[-1], mqme_bench.render_states(episode.states[-1], "longstick")[0])
    cached = episode.frames(112, cache_dir=tmp_path)
    np.testing.assert_array_equal(cached, frames)
    np.testing.assert_array_equal(episode.frames(112, cache_dir=tmp_path), frames)  # read back from the cache


def test_a_flipped_byte_fails_loudly_naming_the_file(tiny, tmp_path):
    card, _root = tiny
    folder = build(TINY, root=tmp_path, check=False, progress=False)
    path = folder / "gripper" / "train" / "rewards.npy"
    data = bytearray(path.read_bytes())
    data[-1] ^= 0x01
    path.write_bytes(bytes(data))
    with pytest.raises(DatasetError, match=r"gripper/train/rewards\.npy"):
        load(card, root=tmp_path)
    with pytest.raises(DatasetError, match="rebuild"):
        verify(card, root=tmp_path)
    load(card, embodiments=["longstick"], root=tmp_path)  # untouched parts still load


def test_missing_data_names_the_path_and_the_build_command(tmp_path, tiny):
    card, _ = tiny
    with pytest.raises(DatasetError, match=f"{tmp_path}.*mqme-bench dataset build {card.id}"):
        load(card, root=tmp_path)


def test_data_root_comes_from_the_environment(monkeypatch, tmp_path):
    monkeypatch.setenv("MQME_DATA_DIR", str(tmp_path))
    assert mqme_bench.data.data_root() == tmp_path


def test_unknown_dataset_split_or_embodiment_is_a_clear_error(tiny):
    card, root = tiny
    with pytest.raises(ValueError, match="known datasets"):
        get_card("mqme-sweep-v9")
    with pytest.raises(ValueError, match="split"):
        load(card, split="valid", root=root)
    with pytest.raises(ValueError, match="no embodiments"):
        load(card, embodiments=["mediumstick"], root=root)


def test_building_and_loading_touch_no_network(monkeypatch, tmp_path, tiny):
    card, root = tiny

    def refuse(*args, **kwargs):
        raise AssertionError("network access attempted")

    monkeypatch.setattr(socket, "socket", refuse)
    load(card, split=None, root=root)


def test_bad_cards_are_rejected():
    with pytest.raises(ValueError, match="name-v0"):
        DatasetCard(**{**TINY.__dict__, "id": "Tiny"})
    with pytest.raises(ValueError, match="embodiments"):
        DatasetCard(**{**TINY.__dict__, "embodiments": ("disk",)})
    with pytest.raises(ValueError, match="noise"):
        DatasetCard(**{**TINY.__dict__, "noise_levels": (1.5,)})


@pytest.mark.slow
def test_the_shipped_mixed_dataset_reproduces_its_manifest(tmp_path):
    # One embodiment of the real card, regenerated here: the same bytes as the recorded build.
    card = get_card("mqme-sweep-v0")
    for split, episodes in generate_embodiment(card, "gripper").items():
        write_split(tmp_path / "gripper" / split, episodes)
    for split in SPLITS:
        for name in FILES:
            assert sha256_file(tmp_path / "gripper" / split / name) == card.manifest[f"gripper/{split}/{name}"]


@pytest.mark.parametrize("dataset_id", ["mqme-sweep-v0", "mqme-sweep-expert-v0", "mqme-sweep-nearmiss-v0"])
def test_the_markdown_cards_in_datasets_match_the_shipped_cards(dataset_id):
    path = Path(__file__).parents[1] / "datasets" / f"{dataset_id}.md"
    assert path.read_text() == get_card(dataset_id).to_markdown(), (
        f"regenerate {path.name} with `mqme-bench dataset card`"
    )


NEAR = DatasetCard(
    id="tiny-nearmiss-v0",
    description="near misses of two embodiments: for tests",
    embodiments=("longstick", "mediumstick"),
    per_level={"train": {}, "test": {0: 1, 1: 1, 2: 1}},
    noise_levels=(0.0,),
    seed=30000000,
    generator="near_miss",
)


def test_a_near_miss_set_holds_blocks_across_the_goals_edge_and_builds_the_same_twice(tmp_path, monkeypatch):
    from mqme_bench.data import build as build_module
    from mqme_bench.envs.geometry import blocks_across_goal_edge, blocks_in_goal

    monkeypatch.setattr(build_module, "CHUNK", 4)  # candidates per round: a few suffice here

    folder = build(NEAR, root=tmp_path, check=False, progress=False, workers=1)
    card = DatasetCard(**{**NEAR.__dict__, "manifest": manifest_of(folder, NEAR)})
    again = build(NEAR, root=tmp_path / "again", check=False, progress=False, workers=2)
    assert manifest_of(again, NEAR) == card.manifest
    test = load(card, split="test", root=tmp_path)
    assert sorted(e.final_blocks for e in test.where(["longstick"])) == [0, 1, 2]
    for e in test:
        shapes = ("square",) * 3
        assert blocks_in_goal(e.states, shapes).max() == e.final_blocks  # never more in than allowed
        assert blocks_across_goal_edge(e.states[-1], shapes)[0] >= 1
        assert e.policy.startswith("expert-held-short")
    assert len(load(card, split="train", root=tmp_path)) == 0


def test_the_shipped_near_miss_card_is_a_test_only_stress_set():
    card = get_card("mqme-sweep-nearmiss-v0")
    assert card.generator == "near_miss" and card.per_level["train"] == {}
    assert card.per_level["test"] == {0: 40, 1: 40, 2: 40}

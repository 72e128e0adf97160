"""Dataset build time, load time (with the sha256 check), and episode frames rendered per second.

Run: ``pytest benchmarks/test_data_speed.py --benchmark-enable``. Build and load are timed on a
small card (two embodiments, 12 episodes) so the figures scale per episode; frames/s on one
100-step episode rendered at 112 px.
"""

from __future__ import annotations

import pytest

from mqme_bench.data import DatasetCard, load
from mqme_bench.data.build import build
from mqme_bench.data.dataset import manifest_of

CARD = DatasetCard(
    id="bench-sweep-v0",
    description="benchmark card",
    embodiments=("mediumstick", "longstick"),
    per_level={"train": {0: 2, 3: 2}, "test": {0: 1, 3: 1}},
    noise_levels=(0.0, 1.0),
    seed=7,
)


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    root = tmp_path_factory.mktemp("bench-data")
    folder = build(CARD, root=root, check=False, progress=False)
    return DatasetCard(**{**CARD.__dict__, "manifest": manifest_of(folder, CARD)}), root


def test_build_small_card(benchmark, tmp_path):
    benchmark.extra_info["episodes"] = 12
    benchmark.pedantic(lambda: build(CARD, root=tmp_path, force=True, check=False, progress=False), rounds=2)


def test_load_with_manifest_check(benchmark, built):
    card, root = built
    benchmark(load, card, None, None, root)


def test_render_episode_frames(benchmark, built):
    card, root = built
    episode = load(card, split="train", embodiments=["mediumstick"], root=root)[0]
    benchmark.extra_info["frames_per_round"] = episode.length + 1
    benchmark(episode.frames, 112)

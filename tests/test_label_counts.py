"""Label counts: every labeler's output says how many labels it holds, and a results file records that count.

One label is one answer a (synthetic) human gave: a preferred episode of a pair, a ranked triplet, an episode's
quality bucket, a goal state. ``len()`` is not that count for every output (a few buckets hold hundreds of
ratings), so ``LabelsUsed.of`` reads ``n_labels``.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from mqme_bench.data import Episode, EpisodeSet, goal_set, preference_pairs, quality_buckets, ranked_triplets
from mqme_bench.results import LabelsUsed

ROOT = Path(__file__).resolve().parent.parent
TRAIN = ("gripper", "shortstick", "longstick")


def _episodes(per_embodiment: int = 40) -> EpisodeSet:
    """Synthetic episodes with random step rewards; a third of them successful (3 blocks)."""
    rng = np.random.default_rng(0)
    out = []
    for emb in TRAIN:
        for k in range(per_embodiment):
            blocks = k % 4 if k % 3 else 3
            rewards = np.where(np.arange(50) >= rng.integers(50), blocks / 3, 0.0)
            states = np.zeros((51, 20))
            states[-1, 0] = k
            out.append(
                Episode(
                    "synthetic-v0", emb, "train", k, states, np.zeros((50, 2), np.float32), rewards, blocks, 0.0, k, "x"
                )
            )
    return EpisodeSet(out)


def test_quality_buckets_count_one_label_per_rated_episode_not_per_bucket():
    buckets = quality_buckets(_episodes(), held_out="mediumstick", n_buckets=4)
    assert len(buckets) == 4
    assert buckets.n_labels == 4 * (120 // 4) == buckets.n_labelled
    assert LabelsUsed.of("buckets", buckets).count == 120


def test_quality_buckets_of_a_fixed_size_count_the_episodes_kept():
    buckets = quality_buckets(_episodes(), held_out="mediumstick", bucket_size=32)
    assert len(buckets) == 3 and buckets.n_labels == 96  # 24 left over, dropped from the bottom, unrated
    assert LabelsUsed.of("buckets", buckets).count == 96


@pytest.mark.parametrize(
    ("labeler", "expected"),
    [
        (lambda e: preference_pairs(e, held_out="mediumstick", n_pairs=300), 300),
        (lambda e: ranked_triplets(e, held_out="mediumstick", n_triplets=70), 70),
        (lambda e: goal_set(e, held_out="mediumstick", per_embodiment=5), 15),
    ],
    ids=["preference_pairs", "ranked_triplets", "goal_set"],
)
def test_every_other_labeler_counts_one_label_per_item(labeler, expected):
    labels = labeler(_episodes())
    assert labels.n_labels == len(labels) == expected
    assert LabelsUsed.of("x", labels) == LabelsUsed("x", expected, labels.params)


def test_an_output_without_n_labels_is_refused_never_counted_by_len():
    class Plain(list):
        @property
        def params(self) -> dict:
            return {"labeler": "mine"}

    with pytest.raises(TypeError, match="n_labels"):
        LabelsUsed.of("mine", Plain([1, 2, 3]))


def _committed_labels():
    for folder in ("results", "submissions"):
        for path in sorted((ROOT / "leaderboard" / folder).rglob("*.json")):
            data = json.loads(path.read_text())
            if isinstance(data, dict) and "labels" in data and "schema_version" in data:
                for label in data["labels"]:
                    yield path.relative_to(ROOT), data["method"], label


def _count_from_params(params: dict) -> tuple[int, int]:
    """The least and the most labels a labeler with these ``params`` gives (``n_labels``)."""
    labeler = params["labeler"]
    if labeler == "preference_pairs":
        return params["n_pairs"], params["n_pairs"]
    if labeler == "ranked_triplets":
        return params["n_triplets"], params["n_triplets"]
    if labeler == "quality_buckets":
        return params["n_buckets"] * params["bucket_size"], params["n_buckets"] * params["bucket_size"]
    if labeler == "goal_set":  # at most per_embodiment successful demos of each embodiment
        return 1, params["per_embodiment"] * len(params["embodiments"])
    raise AssertionError(f"unknown labeler {labeler!r}: add its n_labels rule here")


def test_every_committed_label_count_is_the_labelers_n_labels():
    seen = 0
    for path, method, label in _committed_labels():
        if "labeler" not in label["params"]:  # counted by the method itself, not a labeler's output
            assert label["type"] in ("expert_demos", "none"), (path, label["type"])
            continue
        least, most = _count_from_params(label["params"])
        assert least <= label["count"] <= most, (path, method, label["type"], label["count"], (least, most))
        seen += 1
    assert seen > 0

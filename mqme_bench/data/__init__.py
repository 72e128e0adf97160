"""Versioned MQME datasets: cards, build, verify, load, and synthetic labelers.

from mqme_bench import data
train = data.load_or_build("mqme-sweep-v0", split="train", embodiments=["gripper", "shortstick", "longstick"])
prefs = data.preference_pairs(train, held_out="mediumstick", n_pairs=5000, seed=0)
"""

from __future__ import annotations

from mqme_bench.data.cards import DatasetCard, dataset_ids, get_card
from mqme_bench.data.dataset import DatasetError, Episode, EpisodeSet, data_root, load, verify
from mqme_bench.data.labels import (
    LABELER_VERSION,
    BucketLabels,
    GoalSet,
    LeakageError,
    PreferenceLabels,
    Teacher,
    TripletLabels,
    goal_set,
    preference_pairs,
    quality_buckets,
    quality_scores,
    ranked_triplets,
)
from mqme_bench.data.splits import EXPERT_DATASET, MQME_DATASET, load_or_build, test_demos, training_embodiments

__all__ = [
    "EXPERT_DATASET",
    "LABELER_VERSION",
    "MQME_DATASET",
    "BucketLabels",
    "DatasetCard",
    "DatasetError",
    "Episode",
    "EpisodeSet",
    "GoalSet",
    "LeakageError",
    "PreferenceLabels",
    "Teacher",
    "TripletLabels",
    "data_root",
    "dataset_ids",
    "get_card",
    "goal_set",
    "load",
    "load_or_build",
    "preference_pairs",
    "quality_buckets",
    "quality_scores",
    "ranked_triplets",
    "test_demos",
    "training_embodiments",
    "verify",
]

"""Labelers: deterministic, faithful to their definitions, and blind to the held-out embodiment."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from mqme_bench.data import (
    Episode,
    EpisodeSet,
    LeakageError,
    Teacher,
    goal_set,
    preference_pairs,
    quality_buckets,
    quality_scores,
    ranked_triplets,
)

TRAIN = ("gripper", "shortstick", "longstick")


def _episodes(per_embodiment: int = 200, seed: int = 0, embodiments=TRAIN) -> EpisodeSet:
    """Synthetic episodes with random step rewards (no simulation needed to test labels)."""
    rng = np.random.default_rng(seed)
    out = []
    for emb in embodiments:
        length = 50 if emb == "longstick" else 100
        for k in range(per_embodiment):
            blocks = int(rng.integers(4))
            rewards = np.where(np.arange(length) >= rng.integers(length), blocks / 3, 0.0)
            states = np.zeros((length + 1, 20))
            states[-1, 0] = k
            out.append(
                Episode(
                    "synthetic-v0",
                    emb,
                    "train",
                    k,
                    states,
                    np.zeros((length, 2), np.float32),
                    rewards,
                    blocks,
                    0.0,
                    k,
                    "synthetic",
                )
            )
    return EpisodeSet(out)


def test_oracle_preferences_prefer_the_higher_mean_reward_per_step():
    episodes = _episodes()
    labels = preference_pairs(episodes, held_out="mediumstick", n_pairs=5000, seed=0)
    q = quality_scores(episodes)
    assert len(labels) == 5000
    assert set(np.unique(labels.p_first)) == {0.0, 1.0}
    preferred = np.where(labels.p_first == 1.0, labels.first, labels.second)
    other = np.where(labels.p_first == 1.0, labels.second, labels.first)
    assert (q[preferred] > q[other]).all()
    assert 0.4 < labels.p_first.mean() < 0.6  # the preferred one is not always first


def test_preferences_are_cross_embodiment_distinct_and_seeded():
    episodes = _episodes()
    a = preference_pairs(episodes, held_out="mediumstick", n_pairs=1000, seed=3)
    b = preference_pairs(episodes, held_out="mediumstick", n_pairs=1000, seed=3)
    c = preference_pairs(episodes, held_out="mediumstick", n_pairs=1000, seed=4)
    np.testing.assert_array_equal(a.first, b.first)
    np.testing.assert_array_equal(a.p_first, b.p_first)
    assert not np.array_equal(a.first, c.first)
    emb = np.array([e.embodiment for e in episodes])
    assert (emb[a.first] != emb[a.second]).all()
    assert len({tuple(sorted(p)) for p in zip(a.first, a.second)}) == 1000
    assert a.params["teacher"]["beta"] == float("inf") and a.params["held_out"] == "mediumstick"


def test_the_held_out_embodiment_can_never_be_labelled():
    with_held_out = _episodes(20, embodiments=(*TRAIN, "mediumstick"))
    for labeler in (
        lambda e: preference_pairs(e, held_out="mediumstick", n_pairs=10),
        lambda e: ranked_triplets(e, held_out="mediumstick", n_triplets=10),
        lambda e: quality_buckets(e, held_out="mediumstick", n_buckets=4),
        lambda e: goal_set(e, held_out="mediumstick"),
    ):
        with pytest.raises(LeakageError, match="mediumstick"):
            labeler(with_held_out)


def test_triplets_are_ranked_best_middle_worst():
    episodes = _episodes()
    q = quality_scores(episodes)
    t = ranked_triplets(episodes, held_out="mediumstick", n_triplets=2000, seed=0)
    assert (q[t.best] >= q[t.middle]).all() and (q[t.middle] >= q[t.worst]).all()
    assert ((t.best != t.middle) & (t.middle != t.worst) & (t.best != t.worst)).all()


def test_buckets_have_the_papers_and_the_codes_sizes():
    episodes = _episodes()  # 600 training episodes, as the paper's 3 x 200
    paper = quality_buckets(episodes, held_out="mediumstick", bucket_size=32)
    assert len(paper) == 18 and all(len(b) == 32 for b in paper)
    quantile = quality_buckets(episodes, held_out="mediumstick", n_buckets=4)
    assert [len(b) for b in quantile] == [150] * 4
    q = quality_scores(episodes)
    assert all(q[a].max() <= q[b].min() for a, b in itertools.pairwise(quantile))
    with pytest.raises(ValueError, match="exactly one"):
        quality_buckets(episodes, held_out="mediumstick")


def test_goal_set_takes_the_last_state_of_successful_demos_capped_per_embodiment():
    episodes = _episodes(50)
    goals = goal_set(episodes, held_out="mediumstick", per_embodiment=5)
    assert len(goals) <= 15 and set(goals.embodiments) <= set(TRAIN)
    successful = [e for e in episodes if e.final_blocks == 3]
    assert any(np.array_equal(goals.states[0], e.states[-1]) for e in successful)
    assert goals.frames(64).shape == (len(goals), 64, 64, 3)


def test_noisy_teachers_make_the_mistakes_they_are_asked_to():
    episodes = _episodes()
    q = quality_scores(episodes)
    noisy = preference_pairs(episodes, held_out="mediumstick", n_pairs=4000, seed=0, teacher=Teacher(mistake_rate=0.2))
    correct = np.where(q[noisy.first] > q[noisy.second], 1.0, 0.0)
    decided = q[noisy.first] != q[noisy.second]
    assert 0.15 < (noisy.p_first[decided] != correct[decided]).mean() < 0.25
    ties = preference_pairs(episodes, held_out="mediumstick", n_pairs=2000, seed=0, teacher=Teacher(tie_margin=0.05))
    assert (ties.p_first == 0.5).any()
    boltzmann = preference_pairs(episodes, held_out="mediumstick", n_pairs=2000, seed=0, teacher=Teacher(beta=5.0))
    agree = boltzmann.p_first == np.where(q[boltzmann.first] > q[boltzmann.second], 1.0, 0.0)
    assert 0.55 < agree.mean() < 0.99
    myopic = quality_scores(episodes, gamma=0.9)
    assert not np.allclose(myopic, q)


def test_bad_teacher_settings_are_rejected():
    for kwargs in ({"beta": 0.0}, {"mistake_rate": 0.7}, {"gamma": 0.0}, {"tie_margin": -1.0}):
        with pytest.raises(ValueError):
            Teacher(**kwargs)

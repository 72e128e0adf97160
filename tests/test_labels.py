"""Labelers: deterministic, faithful to their definitions, blind to the held-out embodiment, and
independent of input order: no label depends on where an episode or an embodiment sits in the input."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from mqme_bench.data import (
    LABELER_VERSION,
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
    assert a.params["pairing"] == "cross" and "cross_embodiment" not in a.params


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


def _shuffled(episodes: EpisodeSet, seed: int = 1) -> EpisodeSet:
    """The same episodes in a random order (embodiments interleaved, none first)."""
    return EpisodeSet([episodes[int(i)] for i in np.random.default_rng(seed).permutation(len(episodes))])


def _keys(episodes: EpisodeSet, idx) -> list[tuple]:
    return [episodes[int(i)].key for i in idx]


def test_every_labeler_records_its_version():
    episodes = _episodes(30)
    assert LABELER_VERSION == 2
    for labels in (
        preference_pairs(episodes, held_out="mediumstick", n_pairs=10),
        ranked_triplets(episodes, held_out="mediumstick", n_triplets=10),
        goal_set(episodes, held_out="mediumstick"),
    ):
        assert labels.params["labeler_version"] == LABELER_VERSION


def test_permuting_the_input_changes_no_labels_content():
    episodes = _episodes()
    shuffled = _shuffled(episodes)
    teacher = Teacher(beta=5.0, mistake_rate=0.1, gamma=0.95)
    for pairing in ("cross", "same", "combined"):
        a = preference_pairs(episodes, held_out="mediumstick", n_pairs=2000, seed=2, pairing=pairing, teacher=teacher)
        b = preference_pairs(shuffled, held_out="mediumstick", n_pairs=2000, seed=2, pairing=pairing, teacher=teacher)
        assert list(zip(_keys(episodes, a.first), _keys(episodes, a.second), a.p_first, strict=True)) == list(
            zip(_keys(shuffled, b.first), _keys(shuffled, b.second), b.p_first, strict=True)
        )
    a = ranked_triplets(episodes, held_out="mediumstick", n_triplets=2000, seed=2)
    b = ranked_triplets(shuffled, held_out="mediumstick", n_triplets=2000, seed=2)
    for name in ("best", "middle", "worst"):
        assert _keys(episodes, getattr(a, name)) == _keys(shuffled, getattr(b, name))
    for kwargs in ({"bucket_size": 32}, {"n_buckets": 4}):
        a = quality_buckets(episodes, held_out="mediumstick", seed=2, **kwargs)
        b = quality_buckets(shuffled, held_out="mediumstick", seed=2, **kwargs)
        assert [set(_keys(episodes, x)) for x in a] == [set(_keys(shuffled, x)) for x in b]
    a = goal_set(episodes, held_out="mediumstick", per_embodiment=20)
    b = goal_set(shuffled, held_out="mediumstick", per_embodiment=20)
    np.testing.assert_array_equal(a.states, b.states)
    np.testing.assert_array_equal(a.embodiments, b.embodiments)


def test_tied_episodes_of_different_embodiments_land_in_a_bucket_at_random():
    episodes = _episodes()
    q = quality_scores(episodes)
    emb = np.array([e.embodiment for e in episodes])
    assert (q == 0).sum() > 64 and set(emb[q == 0]) == set(TRAIN)  # bucket 0 is all ties at q = 0
    zero = {}
    for seed in (0, 1):
        bottom = quality_buckets(episodes, held_out="mediumstick", bucket_size=32, seed=seed)[0]
        assert (q[bottom] == 0).all() and set(emb[bottom]) == set(TRAIN)
        zero[seed] = set(bottom.tolist())
    assert zero[0] != zero[1]  # the seed picks which ties


def test_tied_triplet_members_of_different_embodiments_rank_in_either_order():
    episodes = _episodes()
    q = quality_scores(episodes)
    emb = np.array([e.embodiment for e in episodes])
    t = ranked_triplets(episodes, held_out="mediumstick", n_triplets=2000, seed=0)
    orders = set()
    for upper, lower in ((t.best, t.middle), (t.middle, t.worst)):
        tied = (q[upper] == q[lower]) & (emb[upper] != emb[lower])
        orders |= set(zip(emb[upper[tied]].tolist(), emb[lower[tied]].tolist(), strict=True))
    for a, b in itertools.combinations(TRAIN, 2):
        assert (a, b) in orders and (b, a) in orders


def test_leftover_episodes_are_dropped_from_the_bottom_never_the_top():
    episodes = _episodes()  # 600 = 18 x 32 + 24
    q = quality_scores(episodes)
    emb = np.array([e.embodiment for e in episodes])
    buckets = quality_buckets(episodes, held_out="mediumstick", bucket_size=32)
    kept = np.concatenate(buckets)
    assert len(kept) == 576 and len(np.unique(kept)) == 576
    dropped = np.setdiff1d(np.arange(len(episodes)), kept)
    assert (q[dropped] == q.min()).all() and len(set(emb[dropped])) > 1
    assert set(np.flatnonzero(q > q.min())) <= set(kept.tolist())  # every episode above the bottom level is kept
    assert all(q[a].max() <= q[b].min() for a, b in itertools.pairwise(buckets))
    assert all(b.dtype == np.int64 for b in buckets)
    odd = EpisodeSet(list(episodes)[:599])
    quantile = quality_buckets(odd, held_out="mediumstick", n_buckets=4)
    assert [len(b) for b in quantile] == [149] * 4
    assert np.argmax(q[:599]) in np.concatenate(quantile)


def test_every_teacher_with_the_same_seed_labels_the_same_pairs():
    episodes = _episodes()
    q = quality_scores(episodes)
    oracle = preference_pairs(episodes, held_out="mediumstick", n_pairs=3000, seed=5)
    assert (q[oracle.first] != q[oracle.second]).all()
    for teacher in (
        Teacher(beta=10.0),
        Teacher(mistake_rate=0.2),
        Teacher(gamma=0.9),
        Teacher(beta=5.0, mistake_rate=0.1, gamma=0.9),
        Teacher(tie_margin=0.05),
    ):
        noisy = preference_pairs(episodes, held_out="mediumstick", n_pairs=3000, seed=5, teacher=teacher)
        np.testing.assert_array_equal(noisy.first, oracle.first)
        np.testing.assert_array_equal(noisy.second, oracle.second)
        assert (noisy.p_first == 0.5).any() == (teacher.tie_margin > 0)
        assert set(np.unique(noisy.p_first)) <= {0.0, 0.5, 1.0}


def test_pairing_chooses_cross_same_or_any_embodiments():
    episodes = _episodes()
    emb = np.array([e.embodiment for e in episodes])
    same = {}
    for pairing in ("cross", "same", "combined"):
        labels = preference_pairs(episodes, held_out="mediumstick", n_pairs=2000, pairing=pairing)
        same[pairing] = (emb[labels.first] == emb[labels.second]).mean()
        assert labels.params["pairing"] == pairing
    assert same["cross"] == 0.0 and same["same"] == 1.0 and 0.2 < same["combined"] < 0.5
    with pytest.raises(ValueError, match="pairing"):
        preference_pairs(episodes, held_out="mediumstick", n_pairs=10, pairing="mixed")
    with pytest.raises(ValueError, match="cannot draw"):
        preference_pairs(episodes.where(["gripper"]), held_out="mediumstick", n_pairs=10, pairing="cross")


def test_repeated_episodes_are_refused():
    episodes = _episodes(10)
    with pytest.raises(ValueError, match="more than once"):
        quality_buckets(EpisodeSet([*episodes, episodes[0]]), held_out="mediumstick", n_buckets=2)

"""Reward metrics: Kendall's tau-b, pairwise accuracy, rank correlation with progress, score normalisation."""

from __future__ import annotations

import itertools
import math

import gymnasium as gym
import numpy as np
import pytest

import mqme_bench
from mqme_bench.data.dataset import Episode
from mqme_bench.envs.render import SceneStyle, get_renderer
from mqme_bench.metrics import (
    apply_reward,
    kendall_tau,
    normalized_score,
    pairwise_accuracy,
    predict_rewards,
    reward_metrics,
    spearman,
)

SIZE = 32


def brute_force_tau_b(x, y) -> float:
    """Kendall's tau-b straight from its definition, pair by pair."""
    conc = disc = tied_x = tied_y = 0
    for i, j in itertools.combinations(range(len(x)), 2):
        dx, dy = np.sign(x[j] - x[i]), np.sign(y[j] - y[i])
        tied_x += dx == 0
        tied_y += dy == 0
        conc += dx * dy > 0
        disc += dx * dy < 0
    n0 = len(x) * (len(x) - 1) / 2
    return (conc - disc) / math.sqrt((n0 - tied_x) * (n0 - tied_y))


def test_kendall_tau_is_one_for_the_same_order_and_minus_one_for_the_reverse():
    x = [0.0, 1.0, 2.5, 7.0, 9.0]
    assert kendall_tau(x, [10, 20, 30, 40, 50]) == pytest.approx(1.0)
    assert kendall_tau(x, [5, 4, 3, 2, 1]) == pytest.approx(-1.0)
    assert kendall_tau(x, np.exp(x)) == pytest.approx(1.0)  # only the order matters


def test_kendall_tau_b_discounts_ties_on_either_side():
    # Pairs: 5 concordant, 1 tied in x, none discordant: 5 / sqrt((6 - 1) * (6 - 0)) (scipy: 0.9128709).
    assert kendall_tau([1, 2, 2, 3], [1, 3, 2, 4]) == pytest.approx(5 / math.sqrt(30))
    # The same array, ties and all, agrees perfectly with itself.
    assert kendall_tau([0, 0, 1, 1, 2], [0, 0, 1, 1, 2]) == pytest.approx(1.0)


def test_kendall_tau_matches_its_definition_on_random_data_with_ties():
    rng = np.random.default_rng(0)
    x, y = rng.integers(0, 4, 40).astype(float), rng.integers(0, 6, 40).astype(float)
    assert kendall_tau(x, y) == pytest.approx(brute_force_tau_b(x, y))


def test_kendall_tau_is_undefined_when_either_side_is_constant_or_too_short():
    assert kendall_tau([1, 1, 1], [1, 2, 3]) is None
    assert kendall_tau([1, 2, 3], [4, 4, 4]) is None
    assert kendall_tau([1], [2]) is None


def test_pairwise_accuracy_is_one_for_the_same_order_and_zero_for_the_reverse():
    truth = [0.0, 1.0, 2.0, 3.0]
    assert pairwise_accuracy(truth, [0.1, 0.2, 0.3, 0.4]) == (pytest.approx(1.0), 6)
    assert pairwise_accuracy(truth, [4, 3, 2, 1]) == (pytest.approx(0.0), 6)


def test_pairwise_accuracy_skips_pairs_tied_in_truth_and_half_counts_predicted_ties():
    truth = [0.0, 0.0, 1.0]  # the first pair has no order: 2 pairs are scored
    assert pairwise_accuracy(truth, [5.0, -5.0, 9.0]) == (pytest.approx(1.0), 2)
    assert pairwise_accuracy(truth, [1.0, 1.0, 1.0]) == (pytest.approx(0.5), 2)  # a constant reward is chance
    assert pairwise_accuracy(truth, [0.0, 2.0, 1.0]) == (pytest.approx(0.5), 2)  # one right, one wrong
    assert pairwise_accuracy([3, 3, 3], [1, 2, 3]) == (None, 0)


def test_spearman_ranks_ties_by_their_average():
    assert spearman([1, 2, 3, 4], [10, 100, 1000, 10_000]) == pytest.approx(1.0)
    assert spearman([1, 2, 3, 4], [4, 3, 2, 1]) == pytest.approx(-1.0)
    # Ranks (1, 2.5, 2.5, 4) against (1, 2, 3, 4): Pearson = 4.5 / sqrt(4.5 * 5).
    assert spearman([0, 1, 1, 2], [1, 2, 3, 4]) == pytest.approx(4.5 / math.sqrt(4.5 * 5))
    assert spearman([1, 1, 1], [1, 2, 3]) is None


def test_metrics_reject_mismatched_or_non_finite_input():
    with pytest.raises(ValueError, match="same length"):
        kendall_tau([1, 2], [1, 2, 3])
    with pytest.raises(ValueError, match="finite"):
        pairwise_accuracy([1, np.nan], [1, 2])


def test_apply_reward_checks_the_callables_output():
    frames = np.zeros((3, 8, 8, 3), np.uint8)
    assert apply_reward(lambda f: np.ones(len(f), np.float32), frames).dtype == np.float64
    with pytest.raises(ValueError, match=r"shape \(3, 1\) for 3 frames"):
        apply_reward(lambda f: np.ones((len(f), 1)), frames)
    with pytest.raises(ValueError, match="NaN or inf"):
        apply_reward(lambda f: np.full(len(f), np.inf), frames)


def _episode(embodiment: str, seed: int, policy: str, k: int) -> Episode:
    """Play one episode, forward at full speed (pushes debris into the goal) or uniformly at random."""
    env = gym.make(mqme_bench.get_embodiment(embodiment).env_id)
    rng = np.random.default_rng(seed)
    _, info = env.reset(seed=seed)
    states, actions, rewards, done = [info["world_state"]], [], [], False
    while not done:
        a = rng.uniform(-1, 1, env.action_space.shape).astype(np.float32)
        if policy == "forward":
            a[:] = 0.0
            a[0] = 1.0
        _, r, terminated, truncated, info = env.step(a)
        states.append(info["world_state"])
        actions.append(a)
        rewards.append(r)
        done = terminated or truncated
    return Episode(
        dataset_id="test-v0",
        embodiment=embodiment,
        split="test",
        episode_id=k,
        states=np.array(states),
        actions=np.array(actions),
        rewards=np.array(rewards),
        final_blocks=int(info["blocks_in_goal"]),
        noise=0.0,
        seed=seed,
        policy=policy,
    )


@pytest.fixture(scope="module")
def episodes() -> list[Episode]:
    plan = [("longstick", s, p) for s in range(4) for p in ("forward", "random")] + [("shortstick", 0, "forward")]
    eps = [_episode(emb, seed, policy, k) for k, (emb, seed, policy) in enumerate(plan)]
    assert len({e.ground_truth_return for e in eps}) >= 3, "the fixture needs varied returns"
    return eps


def _oracle(episodes: list[Episode]):
    """A frames -> reward callable that looks each frame up: the ground truth, seen through pixels."""
    table = {}
    for e in episodes:
        frames = get_renderer(SceneStyle(embodiment=e.embodiment), SIZE).render_batch(e.states[1:])
        for f, r in zip(frames, e.rewards):
            table[f.tobytes()] = r
    return lambda frames: np.array([table[f.tobytes()] for f in frames])


def test_predicted_rewards_come_from_post_step_frames_in_batches(episodes):
    calls = []

    def reward(frames):
        calls.append(frames.copy())
        return frames.reshape(len(frames), -1).mean(axis=1)

    predicted = predict_rewards(reward, episodes, size=SIZE, batch=7)
    assert all(len(c) <= 7 for c in calls)
    assert sum(len(c) for c in calls) == sum(e.length for e in episodes)
    for e, p in zip(episodes, predicted):
        frames = e.frames(SIZE)[1:]  # frame 0 is the reset state: it earns no reward
        np.testing.assert_allclose(p, frames.reshape(len(frames), -1).mean(axis=1))


def test_the_ground_truth_seen_through_pixels_scores_perfectly(episodes):
    m = reward_metrics(_oracle(episodes), episodes, size=SIZE, batch=64)
    assert m.n_episodes == len(episodes)
    assert m.kendall_tau == pytest.approx(1.0)
    assert m.pairwise_accuracy == pytest.approx(1.0)
    assert m.progress_correlation == pytest.approx(1.0)
    assert m.n_progress_episodes == sum(np.ptp(e.rewards) > 0 for e in episodes)
    assert m.frame_size == SIZE


def test_a_reversed_reward_scores_minus_one_and_a_constant_one_scores_chance(episodes):
    oracle = _oracle(episodes)
    reversed_ = reward_metrics(lambda f: -oracle(f), episodes, size=SIZE)
    assert reversed_.kendall_tau == pytest.approx(-1.0)
    assert reversed_.pairwise_accuracy == pytest.approx(0.0)
    constant = reward_metrics(lambda f: np.zeros(len(f)), episodes, size=SIZE)
    assert constant.kendall_tau is None
    assert constant.pairwise_accuracy == pytest.approx(0.5)
    assert constant.progress_correlation is None


def test_reward_metrics_need_two_episodes(episodes):
    with pytest.raises(ValueError, match="at least 2 episodes"):
        reward_metrics(lambda f: np.zeros(len(f)), episodes[:1], size=SIZE)


def test_normalized_score_puts_random_at_0_and_the_oracle_at_100():
    assert normalized_score(0.1, random_score=0.1, oracle_score=0.9) == pytest.approx(0.0)
    assert normalized_score(0.9, random_score=0.1, oracle_score=0.9) == pytest.approx(100.0)
    assert normalized_score(0.5, random_score=0.1, oracle_score=0.9) == pytest.approx(50.0)
    with pytest.raises(ValueError, match="undefined"):
        normalized_score(0.5, random_score=0.3, oracle_score=0.3)


@pytest.mark.parametrize("seed", range(5))
def test_kendall_tau_b_and_spearman_agree_with_scipy_on_random_and_tied_input(seed):
    stats = pytest.importorskip("scipy.stats")
    rng = np.random.default_rng(seed)
    n = int(rng.integers(5, 300))
    x = rng.integers(0, 4, n).astype(float)  # heavy ties, like returns of 0-3 blocks
    y = x + rng.normal(0, 1.5, n) if seed % 2 else rng.integers(0, 6, n).astype(float)
    assert kendall_tau(x, y) == pytest.approx(stats.kendalltau(x, y).statistic, abs=1e-12)
    assert spearman(x, y) == pytest.approx(stats.spearmanr(x, y).statistic, abs=1e-12)


def test_pairwise_accuracy_agrees_with_a_count_over_scipys_pair_signs():
    stats = pytest.importorskip("scipy.stats")
    rng = np.random.default_rng(7)
    truth, pred = rng.integers(0, 4, 120).astype(float), rng.integers(0, 3, 120).astype(float)
    i, j = np.triu_indices(len(truth), k=1)
    scored = np.sign(truth[j] - truth[i]) != 0
    agree = np.sign(truth[j] - truth[i])[scored] * np.sign(pred[j] - pred[i])[scored]
    want = (np.sum(agree > 0) + 0.5 * np.sum(agree == 0)) / scored.sum()
    accuracy, n_pairs = pairwise_accuracy(truth, pred)
    assert accuracy == pytest.approx(want) and n_pairs == scored.sum()
    # With no ties in pred, accuracy is (1 + tau_a over the scored pairs) / 2: scipy's tau-c/a relation.
    untied = rng.permutation(120).astype(float)
    acc, _ = pairwise_accuracy(truth, untied)
    concordance = np.mean(np.sign(truth[j] - truth[i])[scored] * np.sign(untied[j] - untied[i])[scored])
    assert acc == pytest.approx((1 + concordance) / 2)
    assert stats.kendalltau(truth, untied).statistic == pytest.approx(kendall_tau(truth, untied))


def every_pair(x, y) -> tuple[float | None, tuple[float | None, int]]:
    """Kendall's tau-b and pairwise accuracy by listing every pair, as the metrics once did (O(N^2))."""
    i, j = np.triu_indices(len(x), k=1)
    sx, sy = np.sign(x[j] - x[i]), np.sign(y[j] - y[i])
    ux, uy = np.count_nonzero(sx), np.count_nonzero(sy)
    tau = None if ux == 0 or uy == 0 else float(np.dot(sx, sy) / math.sqrt(ux * uy))
    scored = sx != 0
    agree = sx[scored] * sy[scored]
    n = int(np.count_nonzero(scored))
    accuracy = None if n == 0 else float((np.count_nonzero(agree > 0) + 0.5 * np.count_nonzero(agree == 0)) / n)
    return tau, (accuracy, n)


def test_counting_pairs_gives_exactly_the_values_of_listing_them_on_data_with_ties():
    rng = np.random.default_rng(3)
    for k in range(400):
        n = int(rng.integers(0, 90))
        x = rng.integers(0, int(rng.integers(1, 8)), n) * (-0.5 if k % 5 == 0 else 0.5)  # -0.0 ties 0.0
        y = rng.normal(size=n) if k % 3 == 0 else rng.integers(0, int(rng.integers(1, 8)), n).astype(float)
        tau, accuracy = every_pair(x, y)
        assert kendall_tau(x, y) == tau and pairwise_accuracy(x, y) == accuracy  # bit for bit, not approximately


def test_kendall_tau_and_pairwise_accuracy_of_20000_episodes_agree_with_scipy():
    """At a size where listing the 2e8 pairs took 18 s and several GB (its speed: benchmarks/test_metrics_speed.py)."""
    rng = np.random.default_rng(0)
    truth = rng.integers(0, 301, 20_000) / 3.0  # returns of 0-100 steps in thirds: many ties
    pred = truth + rng.normal(0, 5, truth.size)
    tau, (accuracy, n) = kendall_tau(truth, pred), pairwise_accuracy(truth, pred)
    assert 0.5 < tau < 1 and 0.5 < accuracy < 1 and n < 20_000 * 19_999 // 2
    stats = pytest.importorskip("scipy.stats")
    assert tau == pytest.approx(stats.kendalltau(truth, pred).statistic, abs=1e-12)

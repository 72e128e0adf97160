"""What a reward's metrics can be at the float32 resolution of its outputs (``mqme_bench.metric_ranges``)."""

import dataclasses

import numpy as np
import pytest

from mqme_bench.data.dataset import Episode
from mqme_bench.metric_ranges import (
    CROSS_CPU_CHANGE,
    RESOLUTION,
    metric_ranges,
    resolution_of,
)
from mqme_bench.metrics import score_predictions

STEPS = 20


def _episodes(n: int, seed: int) -> list[Episode]:
    """``n`` episodes of ``STEPS`` steps whose ground-truth reward (fraction of blocks in) steps up at random times."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n):
        blocks = np.minimum(np.cumsum(rng.random(STEPS) < 0.1), 3)
        states, actions = np.zeros((STEPS + 1, 20)), np.zeros((STEPS, 2), np.float32)
        out.append(
            Episode("test-v0", "gripper", "test", k, states, actions, blocks / 3.0, int(blocks[-1]), 0.0, k, "-")
        )
    return out


def _separated(episodes: list[Episode], seed: int) -> list[np.ndarray]:
    """A reward close to the truth with a distinct value at every step: no two returns or steps within 1e-3."""
    rng = np.random.default_rng(seed)
    return [e.rewards + 0.3 * rng.random(STEPS) + 1e-3 * np.arange(STEPS) * (k + 1) for k, e in enumerate(episodes)]


def _saturated(episodes: list[Episode], seed: int) -> list[np.ndarray]:
    """A saturated goal classifier: 0.9 a step with 3 blocks in, else 0 or a few float32 ulps above it."""
    rng = np.random.default_rng(seed)
    return [np.where(e.rewards == 1.0, 0.9, 3e-8 * rng.integers(0, 3, STEPS)) for e in episodes]


def test_without_noise_and_with_returns_apart_each_range_is_the_metric_itself():
    episodes = _episodes(40, seed=0)
    predicted = _separated(episodes, seed=1)
    exact = score_predictions(episodes, predicted, 64)
    ranges = metric_ranges(episodes, predicted, resolution=0.0)
    for key in ("kendall_tau", "pairwise_accuracy", "progress_correlation"):
        r = getattr(ranges, key)
        assert r.lo == pytest.approx(getattr(exact, key), abs=1e-12) == r.hi and not r.undefined
    assert ranges.n_progress_episodes == (exact.n_progress_episodes,) * 2


def test_the_resolution_is_relative_to_the_larger_of_1_and_the_largest_reward():
    assert resolution_of([np.array([0.2, -0.5]), np.array([])]) == RESOLUTION
    assert resolution_of([np.array([3.0, -40.0])]) == 40 * RESOLUTION


@pytest.mark.parametrize("reward", [_separated, _saturated])
def test_every_perturbation_within_the_resolution_scores_inside_the_ranges(reward):
    episodes = _episodes(60, seed=2)
    predicted = reward(episodes, seed=3)
    delta = 1e-6
    ranges = metric_ranges(episodes, predicted, resolution=delta)
    rng = np.random.default_rng(4)
    for draw in range(30):
        # independent round-off, the same error at every step, or (draw 0) exact zeros kept: all within delta
        noise = [rng.uniform(-delta, delta, STEPS) * (draw > 0) for _ in episodes]
        if draw % 3 == 1:
            noise = [np.full(STEPS, delta * rng.choice([-1, 1])) for _ in episodes]
        m = score_predictions(episodes, [p + e for p, e in zip(predicted, noise)], 64)
        assert ranges.kendall_tau.admits(m.kendall_tau, 1e-12)
        assert ranges.pairwise_accuracy.admits(m.pairwise_accuracy, 1e-12)
        assert ranges.progress_correlation.admits(m.progress_correlation, 1e-12)
        lo, hi = ranges.n_progress_episodes
        assert lo <= m.n_progress_episodes <= hi


def test_a_reward_with_returns_apart_has_narrow_ranges_and_a_saturated_one_wide_ones():
    episodes = _episodes(60, seed=5)
    apart = metric_ranges(episodes, _separated(episodes, seed=6), resolution=1e-6)
    assert apart.kendall_tau.hi - apart.kendall_tau.lo < 1e-9
    saturated = metric_ranges(episodes, _saturated(episodes, seed=6), resolution=1e-6)
    assert saturated.kendall_tau.hi - saturated.kendall_tau.lo > 0.1  # its near-zero returns can go any order


def test_a_stored_metric_is_explained_only_inside_its_range_and_near_the_rescored_value():
    episodes = _episodes(60, seed=7)
    predicted = _saturated(episodes, seed=8)
    rescored = score_predictions(episodes, predicted, 64)
    ranges = metric_ranges(episodes, predicted, resolution=1e-6)
    assert rescored.kendall_tau is not None
    assert ranges.unexplained(rescored, rescored) == []
    step = min(CROSS_CPU_CHANGE / 2, ranges.kendall_tau.hi - rescored.kendall_tau)
    moved = dataclasses.replace(rescored, kendall_tau=rescored.kendall_tau + step)
    assert ranges.unexplained(moved, rescored) == []  # another CPU can order the near-zero returns otherwise
    far = dataclasses.replace(rescored, kendall_tau=rescored.kendall_tau + 2 * CROSS_CPU_CHANGE)
    [problem] = ranges.unexplained(far, rescored)
    assert problem.startswith("kendall_tau ") and "possible at float32 resolution" in problem
    recounted = dataclasses.replace(rescored, n_pairs=rescored.n_pairs + 1)  # the demos fix it: no CPU moves it
    assert ranges.unexplained(recounted, rescored) == [
        f"n_pairs {rescored.n_pairs + 1} (recomputed {rescored.n_pairs})"
    ]


def test_on_returns_apart_even_a_small_change_is_not_explained():
    episodes = _episodes(60, seed=9)
    predicted = _separated(episodes, seed=10)
    rescored = score_predictions(episodes, predicted, 64)
    ranges = metric_ranges(episodes, predicted)
    assert rescored.pairwise_accuracy is not None
    moved = dataclasses.replace(rescored, pairwise_accuracy=rescored.pairwise_accuracy - 0.002)
    [problem] = ranges.unexplained(moved, rescored, tolerance=1e-4)
    assert problem.startswith("pairwise_accuracy ")


def test_metric_ranges_refuse_too_few_episodes_or_a_negative_resolution():
    episodes = _episodes(3, seed=11)
    with pytest.raises(ValueError, match="at least 2 episodes"):
        metric_ranges(episodes[:1], _separated(episodes[:1], seed=0))
    with pytest.raises(ValueError, match="resolution must be >= 0"):
        metric_ranges(episodes, _separated(episodes, seed=0), resolution=-1.0)

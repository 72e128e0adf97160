"""The scripted oracles: they solve the task, act inside the action space, and are deterministic."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import mqme_bench
from mqme_bench.experts import make_expert, success_rate

EMBODIMENTS = tuple(mqme_bench.EMBODIMENTS)


def play(embodiment: str, seed: int) -> tuple[np.ndarray, list[dict]]:
    """One episode of the expert on the default env: its actions ``(T, action_dim)`` and the infos after each step."""
    env = gym.make(mqme_bench.get_embodiment(embodiment).env_id)
    expert = make_expert(embodiment)
    _, info = env.reset(seed=seed)
    expert.reset()
    actions, infos = [], []
    terminated = truncated = False
    while not (terminated or truncated):
        action = expert.act(info["world_state"])
        actions.append(action)
        _, _, terminated, truncated, info = env.step(action)
        infos.append(info)
    return np.array(actions), infos


@pytest.mark.parametrize("embodiment", EMBODIMENTS)
def test_expert_puts_all_three_blocks_in_the_goal_in_at_least_85_percent_of_episodes(embodiment):
    assert success_rate(embodiment, episodes=20, seed=0) >= 0.85
    assert success_rate(embodiment, episodes=20, seed=5000) >= 0.85  # seeds nobody tuned on


@pytest.mark.parametrize("embodiment", EMBODIMENTS)
def test_actions_are_finite_float32_and_inside_the_action_space(embodiment):
    space = gym.make(mqme_bench.get_embodiment(embodiment).env_id).action_space
    for seed in range(3):
        actions, _ = play(embodiment, seed)
        assert actions.dtype == np.float32 and actions.shape[1:] == space.shape
        assert np.isfinite(actions).all()
        assert all(space.contains(a) for a in actions)


@pytest.mark.parametrize("embodiment", EMBODIMENTS)
def test_same_seed_gives_the_same_actions(embodiment):
    first, _ = play(embodiment, seed=7)
    second, _ = play(embodiment, seed=7)
    np.testing.assert_array_equal(first, second)


@pytest.mark.parametrize("embodiment", EMBODIMENTS)
def test_reset_forgets_the_previous_episode(embodiment):
    env = gym.make(mqme_bench.get_embodiment(embodiment).env_id)
    used, fresh = make_expert(embodiment), make_expert(embodiment)
    for seed in (1, 2):  # ``used`` plays seed 1 to the end first; ``fresh`` only sees seed 2
        _, info = env.reset(seed=seed)
        used.reset()
        for _ in range(env.spec.max_episode_steps):
            action = used.act(info["world_state"])
            if seed == 2:
                np.testing.assert_array_equal(action, fresh.act(info["world_state"]))
            _, _, _, _, info = env.step(action)


@pytest.mark.parametrize("embodiment", EMBODIMENTS)
def test_act_leaves_the_world_state_untouched(embodiment):
    state = gym.make(mqme_bench.get_embodiment(embodiment).env_id).reset(seed=3)[1]["world_state"]
    before = state.copy()
    make_expert(embodiment).act(state)
    np.testing.assert_array_equal(state, before)


def test_success_rate_counts_episodes_whose_final_step_has_all_blocks_in():
    seeds = range(4)
    finals = [play("shortstick", seed)[1][-1]["blocks_in_goal"] for seed in seeds]
    assert success_rate("shortstick", episodes=len(seeds), seed=0) == np.mean([f == 3 for f in finals])
    assert success_rate("shortstick", episodes=len(seeds), seed=0, progress=True) == np.mean([f == 3 for f in finals])


def test_longstick_sweeps_all_blocks_within_its_50_steps():
    _, infos = play("longstick", seed=0)
    assert len(infos) == 50
    assert infos[-1]["success"]


def test_unknown_embodiment_is_rejected():
    with pytest.raises(ValueError, match="unknown embodiment"):
        make_expert("hexapod")

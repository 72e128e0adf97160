"""Shared fixtures: the registered env ids and short seeded rollouts."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import mqme_bench
from mqme_bench.data import Episode

DATA = Path(__file__).parent / "data"
TINY_ID = "mqme-tiny-v0"


@pytest.fixture(params=mqme_bench.ENV_IDS)
def env_id(request: pytest.FixtureRequest) -> str:
    return request.param


def rollout(env: gym.Env, actions: np.ndarray, seed: int) -> list[tuple]:
    """Reset with ``seed`` and play ``actions``; the (obs, reward, terminated, truncated, info) of every step."""
    obs, info = env.reset(seed=seed)
    steps = [(obs, None, False, False, info)]
    for a in actions:
        steps.append(env.step(a))
    return steps


def play_up(embodiment: str, seed: int, episode_id: int, split: str = "train") -> Episode:
    """One episode of driving up with a little random steering (rewards vary with the seed)."""
    emb = mqme_bench.get_embodiment(embodiment)
    env = gym.make(emb.env_id)
    rng = np.random.default_rng(seed)
    _, info = env.reset(seed=seed)
    states, actions, rewards = [info["world_state"]], [], []
    done = False
    while not done:
        a = np.zeros(emb.action_dim, np.float32)
        a[0], a[1] = 1.0, rng.uniform(-0.2, 0.2)
        _, r, terminated, truncated, info = env.step(a)
        states.append(info["world_state"])
        actions.append(a)
        rewards.append(r)
        done = terminated or truncated
    env.close()
    return Episode(
        dataset_id=TINY_ID,
        embodiment=emb.name,
        split=split,
        episode_id=episode_id,
        states=np.array(states),
        actions=np.array(actions, np.float32),
        rewards=np.array(rewards, np.float64),
        final_blocks=int(info["blocks_in_goal"]),
        noise=0.1 * seed,
        seed=seed,
        policy="drive-up",
    )

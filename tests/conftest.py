"""Shared fixtures: the registered env ids and short seeded rollouts."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import mqme_bench

DATA = Path(__file__).parent / "data"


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

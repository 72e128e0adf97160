"""Env steps/s per embodiment and observation type, and renderer frames/s (single and batched).

Run: ``pytest benchmarks/test_env_speed.py --benchmark-enable``. Each round times
``STEPS`` env steps (or one batch of frames); divide to get steps/s or frames/s.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import mqme_bench
from mqme_bench.envs.render import get_renderer

STEPS = 200
BATCH = 2048


def _stepper(env: gym.Env):
    env.reset(seed=0)
    actions = np.random.default_rng(0).uniform(-1, 1, (STEPS, env.action_space.shape[0])).astype(np.float32)

    def run() -> None:
        for a in actions:
            if env.step(a)[3]:
                env.reset()

    return run


@pytest.mark.parametrize("obs_type", ["state", "pixels"])
@pytest.mark.parametrize("env_id", mqme_bench.ENV_IDS)
def test_env_steps(benchmark, env_id, obs_type):
    env = gym.make(env_id, obs_type=obs_type, render_size=112)
    benchmark.extra_info["steps_per_round"] = STEPS
    benchmark(_stepper(env))


def _states(env_id: str, n: int) -> tuple[np.ndarray, mqme_bench.SceneStyle]:
    env = gym.make(env_id)
    env.reset(seed=0)
    env.action_space.seed(0)
    states = []
    while len(states) < n:
        _, _, _, truncated, info = env.step(env.action_space.sample())
        states.append(info["world_state"])
        if truncated:
            env.reset()
    return np.array(states), env.unwrapped.style


@pytest.mark.parametrize("size", [112, 384])
def test_render_single_frame(benchmark, size):
    states, style = _states("MQME-Sweep-MediumStick-v0", 1)
    renderer = get_renderer(style, size)
    benchmark(renderer.render, states[0])


@pytest.mark.parametrize("size", [112, 384])
def test_render_batch(benchmark, size):
    states, style = _states("MQME-Sweep-MediumStick-v0", BATCH)
    renderer = get_renderer(style, size)
    benchmark.extra_info["frames_per_round"] = BATCH
    benchmark(renderer.render_batch, states)

"""The environments as gymnasium sees them: registration, API conformance, determinism, episodes."""

from __future__ import annotations

import json
import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
from conftest import rollout
from gymnasium.utils.env_checker import check_env

import mqme_bench
from mqme_bench.envs.sweep import OBS_TYPES


def test_four_envs_are_registered_with_string_entry_points():
    assert mqme_bench.ENV_IDS == (
        "MQME-Sweep-Gripper-v0",
        "MQME-Sweep-ShortStick-v0",
        "MQME-Sweep-MediumStick-v0",
        "MQME-Sweep-LongStick-v0",
    )
    for env_id in mqme_bench.ENV_IDS:
        spec = gym.spec(env_id)
        assert spec.entry_point == "mqme_bench.envs.sweep:SweepEnv"
        assert gym.envs.registration.EnvSpec.from_json(spec.to_json()) == spec


def test_registration_is_idempotent():
    before = dict(gym.registry)
    mqme_bench.register_envs()
    mqme_bench.register_envs()
    assert dict(gym.registry) == before


def test_module_prefixed_id_imports_the_package_in_a_fresh_process():
    code = (
        "import gymnasium as gym, json;"
        "env = gym.make('mqme_bench:MQME-Sweep-MediumStick-v0');"
        "obs, _ = env.reset(seed=0);"
        "print(json.dumps(obs.shape))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert json.loads(out.stdout) == [16]


@pytest.mark.parametrize("obs_type", OBS_TYPES)
def test_check_env_passes_without_warnings(env_id, obs_type):
    env = gym.make(env_id, obs_type=obs_type).unwrapped
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env)
    assert [str(w.message) for w in caught] == []


@pytest.mark.parametrize("obs_type", OBS_TYPES)
def test_same_seed_and_actions_give_bit_identical_rollouts(env_id, obs_type):
    env = gym.make(env_id, obs_type=obs_type, random_shapes=True, random_colors=True, random_dynamics=True)
    actions = np.random.default_rng(0).uniform(-1, 1, (40, env.action_space.shape[0])).astype(np.float32)
    a, b = rollout(env, actions, seed=42), rollout(env, actions, seed=42)
    for step_a, step_b in zip(a, b):
        np.testing.assert_equal(step_a, step_b)


def test_different_seeds_give_different_layouts(env_id):
    env = gym.make(env_id)
    layouts = {tuple(env.reset(seed=s)[1]["world_state"][3:12].round(6)) for s in range(20)}
    assert len(layouts) > 10


def test_demo_layout_ignores_the_seed(env_id):
    env = gym.make(env_id, layout="demo")
    first = env.reset(seed=0)[0]
    np.testing.assert_array_equal(first, env.reset(seed=123)[0])


def test_episodes_end_by_truncation_after_100_steps_or_50_for_longstick(env_id):
    env = gym.make(env_id)
    expected = 50 if "LongStick" in env_id else 100
    env.action_space.seed(7)
    for episode in range(2):
        env.reset(seed=episode)
        length, terminated, truncated = 0, False, False
        while not (terminated or truncated):
            _, _, terminated, truncated, _ = env.step(env.action_space.sample())
            length += 1
        assert (length, terminated, truncated) == (expected, False, True)


def test_info_reports_blocks_success_and_world_state(env_id):
    env = gym.make(env_id)
    _, info = env.reset(seed=0)
    assert info["blocks_in_goal"] == 0 and info["success"] is False
    assert info["world_state"].shape == (mqme_bench.STATE_DIM,) and info["world_state"].dtype == np.float64
    _, reward, _, _, info = env.step(env.action_space.sample())
    assert reward == info["blocks_in_goal"] / 3 == info["eval_score"]


@pytest.mark.slow
def test_no_block_ever_leaves_the_arena_in_1000_random_episodes(env_id):
    env = gym.make(env_id)
    env.action_space.seed(0)
    worst = 0.0
    for episode in range(1000):
        obs, info = env.reset(seed=episode)
        truncated = False
        while not truncated:
            obs, _, _, truncated, info = env.step(env.action_space.sample())
            assert obs in env.observation_space
            debris = info["world_state"][3:12].reshape(3, 3)[:, :2]
            worst = max(worst, float(np.abs(debris).max()))
    # Centres stay inside the walls (a block pressed into a wall may sink in by the collision slop).
    assert worst < 1.1

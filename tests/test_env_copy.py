"""Copying an env (deepcopy, pickle) and starting it from a given world state."""

from __future__ import annotations

import copy
import pickle

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import data_equivalence

import mqme_bench  # noqa: F401 - registers the envs


def _actions(env: gym.Env, n: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-1, 1, (n, env.action_space.shape[0])).astype(np.float32)


@pytest.mark.parametrize("copier", [copy.deepcopy, lambda e: pickle.loads(pickle.dumps(e))])
def test_a_copy_taken_at_reset_steps_exactly_as_the_original(env_id, copier):
    env = gym.make(env_id)
    env.reset(seed=4)
    twin = copier(env)
    for a in _actions(env, 40):
        ours, theirs = env.step(a), twin.step(a)
        np.testing.assert_array_equal(ours[0], theirs[0])
        np.testing.assert_array_equal(ours[4]["world_state"], theirs[4]["world_state"])


COPIERS = {"deepcopy": copy.deepcopy, "pickle": lambda e: pickle.loads(pickle.dumps(e))}


@pytest.mark.parametrize("copier", COPIERS)
def test_a_copy_taken_at_any_step_steps_exactly_as_the_original(env_id, copier):
    """Bit for bit (``data_equivalence(exact=True)``) on every later step, over 20 seeds and three copy times.

    Copies of the bodies alone (pymunk's) drifted after contacts, by up to 0.47 world units.
    """
    env = gym.make(env_id)
    for seed in range(20):
        env.reset(seed=seed)
        actions = _actions(env, 45, seed=seed)
        actions[:, 0] = np.abs(actions[:, 0])  # mostly forward: into the blocks, so there are contacts to copy
        twins = {}
        for t, a in enumerate(actions):
            if t in (5, 20, 35):
                twins[t] = COPIERS[copier](env)
            ours = env.step(a)
            for copied_at, twin in twins.items():
                theirs = twin.step(a)
                assert data_equivalence(ours, theirs, exact=True), (seed, copied_at, t)
        assert all(twin.unwrapped.style == env.unwrapped.style for twin in twins.values())


def test_a_copy_of_a_copy_and_of_an_env_started_from_a_world_state_are_exact():
    env = gym.make("MQME-Sweep-Gripper-v0")
    _, info = env.reset(seed=3)
    actions = _actions(env, 30, seed=3)
    for a in actions[:10]:
        info = env.step(a)[4]
    env.reset(seed=4, options={"world_state": info["world_state"]})
    for a in actions[10:20]:
        env.step(a)
    twin = copy.deepcopy(copy.deepcopy(env))
    for a in actions[20:]:
        assert data_equivalence(env.step(a), twin.step(a), exact=True)
    fresh = copy.deepcopy(gym.make("MQME-Sweep-Gripper-v0"))  # never reset: no world to rebuild
    assert data_equivalence(fresh.reset(seed=5), env.reset(seed=5), exact=True)


def test_reset_from_a_world_state_starts_there(env_id):
    env = gym.make(env_id)
    _, info = env.reset(seed=2)
    for a in _actions(env, 30, seed=2):
        _, _, _, _, info = env.step(a)
    state = info["world_state"]
    _, started = env.reset(seed=2, options={"world_state": state})
    np.testing.assert_allclose(started["world_state"], state, atol=1e-12)
    assert started["blocks_in_goal"] == info["blocks_in_goal"]


@pytest.mark.parametrize(
    ("state", "message"),
    [
        (np.zeros(19), r"shape \(20,\)"),
        (np.full(20, np.nan), "finite"),
        ("abc", "20 real numbers"),
        (np.zeros(20, complex), "20 real numbers"),
        (np.r_[5.0, np.zeros(19)], "outside the arena"),
        (np.r_[np.zeros(14), np.ones(6)], "no fingers"),
    ],
)
def test_an_invalid_world_state_is_refused(state, message):
    env = gym.make("MQME-Sweep-MediumStick-v0")
    with pytest.raises(ValueError, match=message):
        env.reset(seed=0, options={"world_state": state})


def test_an_unknown_reset_option_is_refused():
    env = gym.make("MQME-Sweep-MediumStick-v0")
    with pytest.raises(ValueError, match=r"unknown reset option\(s\) \['layout'\]"):
        env.reset(seed=0, options={"layout": "demo"})


def test_gymnasiums_video_recorder_works_with_the_video_extra(tmp_path):
    pytest.importorskip("moviepy")
    from gymnasium.wrappers import RecordVideo

    env = RecordVideo(gym.make("MQME-Sweep-LongStick-v0"), str(tmp_path), episode_trigger=lambda k: True)
    env.reset(seed=0)
    done = False
    while not done:
        *_, terminated, truncated, _ = env.step(env.action_space.sample())
        done = terminated or truncated
    env.close()
    assert [p.name for p in tmp_path.glob("*.mp4")] == ["rl-video-episode-0.mp4"]

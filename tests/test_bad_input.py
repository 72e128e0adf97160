"""Bad input fails loudly with a message naming the valid choices, and never corrupts the simulation."""

from __future__ import annotations

import re

import gymnasium as gym
import numpy as np
import pytest

import mqme_bench


def test_unknown_env_id_is_rejected():
    with pytest.raises(gym.error.Error):
        gym.make("MQME-Sweep-Disk-v0")


@pytest.mark.parametrize(
    ("kwargs", "names"),
    [
        ({"obs_type": "rgb"}, "state"),
        ({"layout": "grid"}, "demo"),
        ({"view": "top"}, "ego"),
        ({"colour": "red"}, "obs_type"),
        ({"render_size": 0}, "size"),
        ({"render_mode": "ansi"}, "rgb_array"),
    ],
)
def test_bad_kwargs_raise_value_error_naming_the_choices(kwargs, names):
    with pytest.raises(ValueError, match=re.escape(names)):
        gym.make("MQME-Sweep-MediumStick-v0", **kwargs)


def test_an_id_keeps_its_embodiment():
    with pytest.raises(ValueError, match=r"MQME-Sweep-LongStick-v0 is the longstick environment.*Gripper-v0"):
        gym.make("MQME-Sweep-LongStick-v0", embodiment="gripper")
    env = gym.make("MQME-Sweep-LongStick-v0", embodiment="longstick")  # the same embodiment is no override
    assert env.unwrapped.embodiment.name == "longstick" and env.spec.max_episode_steps == 50


def test_unknown_embodiment_names_the_four():
    with pytest.raises(ValueError, match=r"gripper.*longstick.*mediumstick.*shortstick"):
        mqme_bench.get_embodiment("disk")


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_actions_raise_and_leave_the_episode_intact(bad):
    env = gym.make("MQME-Sweep-MediumStick-v0")
    env.reset(seed=0)
    before = env.unwrapped._world.state()
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([bad, 0.0]))
    np.testing.assert_array_equal(env.unwrapped._world.state(), before)
    env.step(np.zeros(2))  # the episode goes on


def test_wrong_action_shape_is_rejected():
    env = gym.make("MQME-Sweep-Gripper-v0")
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \(3,\)"):
        env.step(np.zeros(2))


def test_out_of_range_actions_are_clipped_like_the_original():
    env = gym.make("MQME-Sweep-Gripper-v0", layout="demo")
    env.reset(seed=0)
    big = env.step(np.array([5.0, 0.0, 9.0]))[4]["world_state"]
    env.reset(seed=0)
    saturated = env.step(np.array([0.8, 0.0, np.pi / 8]))[4]["world_state"]
    np.testing.assert_array_equal(big, saturated)


def test_step_before_reset_is_an_error():
    env = gym.make("MQME-Sweep-MediumStick-v0").unwrapped
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(2))


def test_render_rejects_malformed_world_states():
    with pytest.raises(ValueError, match="shape"):
        mqme_bench.render_states(np.zeros((4, 7)))
    with pytest.raises(ValueError, match="NaN"):
        mqme_bench.render_states(np.full((1, mqme_bench.STATE_DIM), np.nan))


@pytest.mark.parametrize("flag", ["dense_reward", "random_shapes", "random_colors", "random_dynamics"])
@pytest.mark.parametrize("value", ["false", "no", 0, None])
def test_flags_must_be_booleans_not_truthy_strings(flag, value):
    with pytest.raises(ValueError, match=f"{flag} must be True or False"):
        gym.make("MQME-Sweep-MediumStick-v0", **{flag: value})


@pytest.mark.parametrize("size", [112.0, None, "112", (64,), (64, 64, 3), True, 4, 100_000, (64, 10_000)])
def test_a_bad_render_size_is_refused_by_name(size):
    with pytest.raises(ValueError, match=r"frame size must be an int or \(height, width\) of ints in \[8, 2048\]"):
        gym.make("MQME-Sweep-MediumStick-v0", render_size=size)


@pytest.mark.parametrize("action", ["left", {"speed": 1}, [1 + 2j, 0.0], object()])
def test_actions_that_are_not_numbers_get_an_error_naming_the_action(action):
    env = gym.make("MQME-Sweep-MediumStick-v0")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action must be"):
        env.step(action)


# --- Actions: real numbers only (issue 18, point 19) ---------------------------------------------


@pytest.mark.parametrize(
    ("action", "named"),
    [
        (["0.5", "0.1"], "list of dtype <U3"),
        (np.array(["0.5", "0.1"]), "ndarray of dtype <U3"),
        (np.array([b"0.5", b"0.1"]), "ndarray of dtype |S3"),
        (np.array([0.5 + 1j, 0.1]), "ndarray of dtype complex128"),
        (np.array([True, False]), "ndarray of dtype bool"),
        (np.array([0.5, 0.1], dtype=object), "ndarray of dtype object"),
        (np.ma.masked_array([0.5, 0.1], mask=[True, False]), "a masked array"),
    ],
)
def test_an_action_that_is_not_real_numbers_is_refused_and_leaves_the_episode_intact(action, named):
    env = gym.make("MQME-Sweep-MediumStick-v0")
    env.reset(seed=0)
    before = env.unwrapped._world.state()
    with pytest.raises(ValueError, match=rf"action must be 2 real numbers \(ints or floats\), got {re.escape(named)}"):
        env.step(action)
    np.testing.assert_array_equal(env.unwrapped._world.state(), before)


@pytest.mark.parametrize("dtype", [np.float16, np.float32, np.float64, np.int8, np.int64, np.uint8])
def test_real_actions_of_any_int_or_float_dtype_step_like_their_float64_values(dtype):
    env = gym.make("MQME-Sweep-MediumStick-v0")
    env.reset(seed=0)
    got = env.step(np.array([1, 2], dtype=dtype))[4]["world_state"]
    env.reset(seed=0)
    np.testing.assert_array_equal(got, env.step(np.array([1.0, 2.0]))[4]["world_state"])
    env.step([0.5, 0])  # plain lists of numbers too

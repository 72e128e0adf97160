"""The task's facts: state layout, reward and goal containment, control saturations (the original's numbers)."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import mqme_bench
from mqme_bench.envs import geometry as g

DEMO_RESET_STATE = [0, -0.6, -0.5, 0, 0, 0, 0.5, 0, 1, 0, 0.2761, 0.2121, 0.2761, 0.3536, 0.3536, 0.3536]


def test_state_layout_at_the_demo_reset_matches_the_original(env_id):
    env = gym.make(env_id, layout="demo")
    obs, _ = env.reset(seed=0)
    expected = DEMO_RESET_STATE + ([1.0] if "Gripper" in env_id else [])
    assert obs.dtype == np.float32
    np.testing.assert_allclose(obs, expected, atol=1e-4)


def test_random_layout_puts_debris_on_three_of_four_slots_at_one_height(env_id):
    env = gym.make(env_id)
    for seed in range(30):
        state = env.reset(seed=seed)[1]["world_state"]
        xs, ys = state[3:12:3], state[4:12:3]
        assert len(set(np.round(xs, 6))) == 3 and set(np.round(xs, 6)) <= set(g.RANDOM_LAYOUT_X_SLOTS)
        assert np.ptp(ys) == 0 and -0.1 <= ys[0] <= 0.5
        np.testing.assert_array_equal(state[:3], g.DEMO_ROBOT_POSE)


def _state_with_debris(y: float, angle: float = 0.0) -> np.ndarray:
    state = np.zeros(g.STATE_DIM)
    state[3:12] = [-0.5, 0.0, 0.0, 0.0, y, angle, 0.5, 0.0, 0.0]
    return state


def test_a_block_counts_only_when_its_box_is_fully_inside_the_goal():
    half = g.SQUARE_SIDE / 2 + 0.01 * g.SQUARE_SIDE  # bevel included, as pymunk's box
    threshold = g.GOAL_BOTTOM + half
    squares = ("square",) * 3
    assert g.blocks_in_goal(_state_with_debris(threshold + 1e-9), squares)[0] == 1
    assert g.blocks_in_goal(_state_with_debris(threshold - 1e-6), squares)[0] == 0
    # A square turned 45 degrees has a wider box and must sit higher (0.9125 in the spec).
    assert g.blocks_in_goal(_state_with_debris(0.90, math.pi / 4), squares)[0] == 0
    assert g.blocks_in_goal(_state_with_debris(0.915, math.pi / 4), squares)[0] == 1
    # Above the goal's top edge it no longer counts either.
    assert g.blocks_in_goal(_state_with_debris(g.GOAL_TOP - half + 1e-3), squares)[0] == 0


def test_containment_uses_each_shapes_own_box():
    state = _state_with_debris(0.87)
    assert g.blocks_in_goal(state, ("square", "circle", "square"))[0] == 0  # circle radius 0.12 > 0.1085
    state = _state_with_debris(0.89)
    assert g.blocks_in_goal(state, ("square", "circle", "square"))[0] == 1


def test_driving_straight_ahead_sweeps_the_middle_block_into_the_goal():
    env = gym.make("MQME-Sweep-MediumStick-v0", layout="demo")
    env.reset(seed=0)
    rewards = [env.step(np.array([1.0, 0.0], np.float32))[1] for _ in range(100)]
    assert rewards[0] == 0.0
    assert rewards[-1] == pytest.approx(1 / 3)
    assert set(np.round(rewards, 6)) <= {0.0, round(1 / 3, 6)}


def test_speed_saturates_at_0_8_units_per_second(env_id):
    env = gym.make(env_id, layout="demo")
    ys = []
    for speed in (0.8, 1.0, 5.0):
        env.reset(seed=0)
        extra = [0.0] * (env.action_space.shape[0] - 1)
        for _ in range(4):
            _, _, _, _, info = env.step(np.array([speed, *extra]))
        ys.append(info["world_state"][1])
    assert ys[0] == ys[1] == ys[2]
    assert ys[0] - g.DEMO_ROBOT_POSE[1] == pytest.approx(0.4 * 0.8, abs=0.03)  # 0.5 s at 0.8 units/s


@pytest.mark.parametrize("env_id", ["MQME-Sweep-ShortStick-v0", "MQME-Sweep-MediumStick-v0", "MQME-Sweep-Gripper-v0"])
def test_turn_rate_saturates_at_2_5_rad_per_second(env_id):
    env = gym.make(env_id, layout="demo")
    env.reset(seed=0)
    extra = [0.0] * (env.action_space.shape[0] - 2)
    angles = [env.step(np.array([0.0, 1.0, *extra]))[4]["world_state"][2] for _ in range(4)]
    # After the first step's spin-up, 2.5 rad/s over 1/8 s per step.
    np.testing.assert_allclose(np.diff(angles), 2.5 / 8, atol=1e-3)


def test_gripper_closes_and_opens_its_fingers():
    env = gym.make("MQME-Sweep-Gripper-v0", layout="demo")
    obs, _ = env.reset(seed=0)
    assert obs[16] == pytest.approx(1.0)
    for _ in range(6):
        obs = env.step(np.array([0.0, 0.0, 1.0]))[0]
    assert obs[16] < 0.01
    for _ in range(6):
        obs = env.step(np.array([0.0, 0.0, -1.0]))[0]
    assert obs[16] > 0.95


def test_dense_reward_is_the_originals_negative_distance_to_the_top():
    env = gym.make("MQME-Sweep-MediumStick-v0", layout="demo", dense_reward=True)
    env.reset(seed=0)
    _, reward, _, _, _ = env.step(np.zeros(2))
    assert reward == pytest.approx(-1.0)


def test_random_dynamics_varies_only_the_five_force_limits():
    env = gym.make("MQME-Sweep-MediumStick-v0", random_dynamics=True)
    seen = set()
    for seed in range(5):
        env.reset(seed=seed)
        dyn = env.unwrapped._world.scene.dynamics
        seen.add(dyn)
        assert 3.2 <= dyn.robot_pos_joint_max_force <= 5.5 and 0.07 <= dyn.shape_rot_joint_max_force <= 0.15
    assert len(seen) == 5


def test_embodiment_facts():
    lengths = {e.name: e.max_episode_steps for e in mqme_bench.EMBODIMENTS.values()}
    assert lengths == {"gripper": 100, "shortstick": 100, "mediumstick": 100, "longstick": 50}
    widths = {e.name: round(e.stick_width, 6) for e in mqme_bench.EMBODIMENTS.values()}
    assert widths == {"gripper": 0.0, "shortstick": 0.3, "mediumstick": 0.6, "longstick": 1.6}


def test_first_turning_step_matches_the_original_to_round_off():
    # Measured on X-MAGICAL 0.0.4 (pymunk 5.6): its eye springs drag on the robot's turn.
    env = gym.make("MQME-Sweep-MediumStick-v0", layout="demo")
    env.reset(seed=0)
    state = env.step(np.array([0.0, 1.0]))[4]["world_state"]
    assert state[2] == pytest.approx(0.19917409170645486, abs=1e-12)
    assert state[g.PUPIL_ANGLES][0] == pytest.approx(0.025496289268167723, abs=1e-12)

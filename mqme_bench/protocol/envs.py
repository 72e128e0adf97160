"""The protocol's environments: the state-observation env, the training vector env, its seed schedule and reward.

``make_env`` stacks the last ``frame_stack`` state vectors; ``make_training_env`` steps
``n_envs`` of them together, resets training episode ``k`` of sub-env ``i`` with
``training_seed(seed, i, k, n_envs)`` and, for a learned reward, replaces the env reward by the
reward of the post-step frames of all sub-envs, in one call.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.wrappers import FrameStackObservation
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, VecEnvWrapper

from mqme_bench.envs.embodiments import get_embodiment
from mqme_bench.envs.render import get_renderer
from mqme_bench.metrics import RewardFn, apply_reward, reward_frame_size
from mqme_bench.protocol.config import SEED_BLOCK, ProtocolConfig


def training_seed(seed: int, env_index: int, episode: int, n_envs: int) -> int:
    """The ``reset`` seed of training episode ``episode`` of sub-env ``env_index`` in a run with ``seed``."""
    return seed * SEED_BLOCK + episode * n_envs + env_index


def make_env(embodiment: str = "mediumstick", frame_stack: int = 3, dense_reward: bool = False) -> gym.Env:
    """The protocol's env: state observations of ``embodiment``, stacked to ``(frame_stack, state_dim)`` float32.

    ``dense_reward`` gives the environment's dense shaping as its reward (training only: evaluation
    always scores the sparse ground truth).
    """
    env = gym.make(get_embodiment(embodiment).env_id, obs_type="state", dense_reward=dense_reward)
    return FrameStackObservation(env, frame_stack)


class _ScheduledSeeds(gym.Wrapper):
    """Resets episode ``k`` with seed ``first + stride * k``, ignoring the seed a caller passes."""

    def __init__(self, env: gym.Env, first: int, stride: int):
        super().__init__(env)
        self.first, self.stride, self.next_episode = first, stride, 0

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        seed = self.first + self.stride * self.next_episode
        self.next_episode += 1
        return self.env.reset(seed=seed, options=options)


class _FrameReward(VecEnvWrapper):
    """Replaces the env reward by ``reward_fn`` of the post-step frames of all sub-envs, in one call."""

    def __init__(self, venv: VecEnv, reward_fn: RewardFn, frame_size: int):
        super().__init__(venv)
        self.reward_fn, self.frame_size = reward_fn, frame_size
        self._styles: list[Any] = []

    def reset(self):
        return self.venv.reset()

    def step_async(self, actions: np.ndarray) -> None:
        # The style of the episode the post-step state belongs to: read before a done resets it.
        self._styles = self.venv.get_attr("style")
        self.venv.step_async(actions)

    def step_wait(self):
        obs, _, dones, infos = self.venv.step_wait()
        # Frame by frame, not render_batch: for a handful of frames numba's parallel kernel costs more
        # than it saves, and its spinning OpenMP threads slowed torch several-fold on a 2-core CPU.
        frames = np.stack(
            [get_renderer(s, self.frame_size).render(info["world_state"]) for s, info in zip(self._styles, infos)]
        )
        return obs, apply_reward(self.reward_fn, frames).astype(np.float32), dones, infos


def make_training_env(
    embodiment: str,
    config: ProtocolConfig,
    seed: int,
    reward: RewardFn | None = None,
    frame_size: int | None = None,
    dense_reward: bool = False,
) -> VecEnv:
    """The training vector env (SB3 ``DummyVecEnv`` of ``config.n_envs``), with the seed schedule and the reward.

    With ``reward=None`` the reward is the ground truth (fraction of blocks in the goal);
    otherwise it is ``reward`` of the post-step frames at the reward's ``frame_size`` pixels
    (``reward_frame_size``). ``dense_reward`` (ground truth only) trains on the environment's dense shaping.
    """
    if dense_reward and reward is not None:
        raise ValueError("dense_reward is the environment's own shaping: it takes no learned reward")
    n = config.n_envs

    def thunk(i: int) -> Callable[[], gym.Env]:
        env = lambda: make_env(embodiment, config.frame_stack, dense_reward)  # noqa: E731
        return lambda: _ScheduledSeeds(env(), training_seed(seed, i, 0, n), n)

    venv: VecEnv = DummyVecEnv([thunk(i) for i in range(n)])
    return venv if reward is None else _FrameReward(venv, reward, reward_frame_size(reward, frame_size))

"""Which expert drives which embodiment (``make_expert``), and what its rollouts score.

``success_rate``: the fraction of episodes ending with all blocks in the goal;
``reference_returns``: the mean ground-truth returns of the random policy and of the expert on
the same episodes (D4RL's and Minari's reference scores).
"""

from __future__ import annotations

from typing import Final, Protocol

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray
from tqdm import tqdm

from mqme_bench.envs import geometry as g
from mqme_bench.envs.embodiments import Embodiment, get_embodiment
from mqme_bench.experts.gripper import GRIPPER_PARAMS, GripperExpert
from mqme_bench.experts.push import STICK_PARAMS, PushExpert


class Expert(Protocol):
    """A scripted controller for one embodiment."""

    embodiment: Embodiment

    def reset(self) -> None:
        """Forget the episode; call at every env reset."""

    def act(self, world_state: NDArray[np.float64]) -> NDArray[np.float32]:
        """The action for ``world_state`` (``(20,)`` float64), in ``[-1, 1]^action_dim``."""


def make_expert(embodiment: str) -> Expert:
    """The oracle for ``embodiment`` (``gripper``, ``shortstick``, ``mediumstick`` or ``longstick``)."""
    spec = get_embodiment(embodiment)
    if spec.is_gripper:
        return GripperExpert(spec, GRIPPER_PARAMS)
    return PushExpert(spec, STICK_PARAMS[spec.name])


def success_rate(embodiment: str, episodes: int = 200, seed: int = 0, progress: bool = False) -> float:
    """Fraction of ``episodes`` (env default layouts, ``reset(seed=seed + i)``) whose final step has all 3 blocks in.

    Args:
        embodiment: lowercase embodiment name.
        episodes: number of episodes.
        seed: seed of the first episode.
        progress: show a tqdm progress bar.
    """
    spec = get_embodiment(embodiment)
    env = gym.make(spec.env_id)
    expert = make_expert(spec.name)
    successes = 0
    for i in tqdm(range(episodes), desc=f"{spec.name} expert", unit="episode", disable=not progress):
        _, info = env.reset(seed=seed + i)
        expert.reset()
        truncated = terminated = False
        while not (terminated or truncated):
            _, _, terminated, truncated, info = env.step(expert.act(info["world_state"]))
        successes += info["blocks_in_goal"] == g.NUM_DEBRIS
    env.close()
    return successes / episodes


REFERENCE_SEED: Final = 2_000_000_000
"""First ``reset`` seed of ``reference_returns``'s episodes (apart from datasets' and the protocol's seeds)."""


def reference_returns(embodiment: str, episodes: int = 50, seed: int = REFERENCE_SEED) -> tuple[float, float]:
    """Mean ground-truth return of the uniform-random policy and of the scripted expert, same episodes.

    Episodes reset with ``seed + i`` (env default layouts); random actions come from
    ``numpy.random.default_rng(seed)``. These are D4RL's / Minari's ``ref_min_score`` and
    ``ref_max_score`` of the embodiment.
    """
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    spec = get_embodiment(embodiment)
    env = gym.make(spec.env_id)
    rng = np.random.default_rng(seed)
    expert = make_expert(spec.name)
    means = []
    for policy in ("random", "expert"):
        total = 0.0
        for i in range(episodes):
            _, info = env.reset(seed=seed + i)
            expert.reset()
            done = False
            while not done:
                if policy == "random":
                    action = rng.uniform(-1.0, 1.0, spec.action_dim).astype(np.float32)
                else:
                    action = expert.act(info["world_state"])
                _, reward, terminated, truncated, info = env.step(action)
                total += float(reward)
                done = terminated or truncated
        means.append(total / episodes)
    env.close()
    return means[0], means[1]

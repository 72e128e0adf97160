"""mqme-bench: cross-embodiment reward learning from mixed-quality, mixed-embodiment demonstrations.

Importing the package registers ``MQME-Sweep-{Gripper,ShortStick,MediumStick,LongStick}-v0``.
"""

from __future__ import annotations

import gymnasium

from mqme_bench.envs.embodiments import EMBODIMENTS, Embodiment, get_embodiment
from mqme_bench.envs.geometry import STATE_DIM, blocks_in_goal
from mqme_bench.envs.render import RENDERER_VERSION, Renderer, SceneStyle, render_states

__version__ = "0.1.0"
PROJECT_URL = "https://github.com/mqme-bench/mqme-bench"
"""The project's home: its code, issues and leaderboard."""

__all__ = [
    "EMBODIMENTS",
    "ENV_IDS",
    "PROJECT_URL",
    "RENDERER_VERSION",
    "STATE_DIM",
    "Embodiment",
    "Renderer",
    "SceneStyle",
    "blocks_in_goal",
    "get_embodiment",
    "load_reward",
    "register_envs",
    "render_states",
]

ENV_IDS: tuple[str, ...] = tuple(e.env_id for e in EMBODIMENTS.values())


def __getattr__(name: str):
    """``load_reward`` on first use (it imports onnxruntime, which ``import mqme_bench`` need not)."""
    if name == "load_reward":
        from mqme_bench.rewards import load_reward

        return load_reward
    raise AttributeError(f"module 'mqme_bench' has no attribute {name!r}")


def register_envs() -> None:
    """Register the four environments with gymnasium; safe to call any number of times."""
    for emb in EMBODIMENTS.values():
        if emb.env_id in gymnasium.registry:
            continue
        gymnasium.register(
            id=emb.env_id,
            entry_point="mqme_bench.envs.sweep:SweepEnv",
            max_episode_steps=emb.max_episode_steps,
            kwargs={"embodiment": emb.name},
        )


register_envs()

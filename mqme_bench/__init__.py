"""mqme-bench: cross-embodiment reward learning from mixed-quality, mixed-embodiment demonstrations.

Importing the package registers ``MQME-Sweep-{Gripper,ShortStick,MediumStick,LongStick}-v0``.
"""

from __future__ import annotations

import gymnasium

from mqme_bench.envs.embodiments import EMBODIMENTS, Embodiment, get_embodiment
from mqme_bench.envs.geometry import STATE_DIM, blocks_in_goal
from mqme_bench.envs.render import RENDERER_VERSION, Renderer, SceneStyle, render_states

__version__ = "0.1.0"

__all__ = [
    "EMBODIMENTS",
    "ENV_IDS",
    "RENDERER_VERSION",
    "STATE_DIM",
    "Embodiment",
    "Renderer",
    "SceneStyle",
    "blocks_in_goal",
    "get_embodiment",
    "register_envs",
    "render_states",
]

ENV_IDS: tuple[str, ...] = tuple(e.env_id for e in EMBODIMENTS.values())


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

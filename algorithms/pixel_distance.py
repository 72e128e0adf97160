"""Raw-pixel distance to the goal set: ``-kappa * ||o - g||`` with ``g`` the mean goal-set frame. No network.

A null baseline (and the walk-through of ``docs/adding-a-method.md``): what a distance-to-goal
reward gets from the pixels alone. ``g`` is the mean of the goal set G* (final frames of
successful expert demos of the training embodiments); ``kappa = 1 / mean ||o_0 - g||`` over
the first frames of the training embodiments' mixed-quality demos, as XIRL scales its reward.

    python algorithms/pixel_distance.py --stage reward
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch
from torch import nn

from mqme_bench import data, method, protocol
from mqme_bench.protocol import ProtocolConfig
from mqme_bench.results import DatasetUsed, LabelsUsed


@dataclass
class Args:
    run: method.Run = field(default_factory=method.RunArgs)
    """the run: seed, held-out embodiment, config preset, device, output folder"""
    protocol: ProtocolConfig = protocol.QUICK
    """SAC and evaluation settings of the RL stage"""
    stage: method.Stage = "all"
    """`reward`: build and score the reward; `rl`: SAC with it; `all`: both"""
    frame_size: int = 64
    """frame size in pixels the reward reads"""


class PixelDistance(nn.Module):
    """``-kappa * ||o / 255 - g||``: uint8 frames ``(N, S, S, 3)`` -> rewards ``(N,)``."""

    def __init__(self, goal: np.ndarray, kappa: float):
        super().__init__()
        self.register_buffer("goal", torch.from_numpy(goal).float().reshape(1, -1))
        self.register_buffer("kappa", torch.tensor(kappa))

    def forward(self, frames: torch.Tensor) -> torch.Tensor:
        pixels = frames.reshape(frames.shape[0], -1).float() / 255.0
        return -self.kappa * torch.linalg.vector_norm(pixels - self.goal, dim=1)


def learn_reward(args: Args, device: str) -> method.LearnedReward:
    embodiments = data.training_embodiments(args.run.embodiment)
    experts = data.load_or_build(data.EXPERT_DATASET, split="train", embodiments=embodiments)
    goals = data.goal_set(experts, held_out=args.run.embodiment)
    goal = goals.frames(args.frame_size).reshape(len(goals), -1).mean(axis=0) / 255.0
    demos = data.load_or_build(data.MQME_DATASET, split="train", embodiments=embodiments)
    firsts = np.stack([d.frames(args.frame_size)[0] for d in demos]).reshape(len(demos), -1) / 255.0
    kappa = float(1.0 / np.linalg.norm(firsts - goal, axis=1).mean())
    return method.LearnedReward(
        module=PixelDistance(goal, kappa),
        frame_size=args.frame_size,
        kind="reference",
        datasets=[DatasetUsed(data.MQME_DATASET, "train"), DatasetUsed(data.EXPERT_DATASET, "goal_set")],
        labels=[LabelsUsed.of("goal_set", goals)],
        images=len(goals) + len(demos),
        params={"kappa": kappa, "goal": "mean goal-set frame"},
    )


if __name__ == "__main__":
    method.main(Args, learn_reward, file=__file__)

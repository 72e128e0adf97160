"""Null rewards: what a reward gets without learning, to read every learned reward's table row against.

On this task the ground truth (blocks in the pink band at the top) is visible in raw pixels, so
a reward can rank demos well without having learned anything. These references take the
training embodiments' data exactly as the methods do, and learn nothing from it:

* ``nearest_goal``: ``-kappa * min_g ||o - g||`` over frames ``g`` of the goal set G* in pixel
  space (a subset of ``--goals-per-embodiment`` per training embodiment keeps the artefact small);
* ``untrained_distance``: the quick encoder (random init, BatchNorm statistics of the
  training demos' frames) with XIRL's reward: ``-kappa * ||phi(o) - g||``, ``g`` the mean
  embedding of G*, ``kappa = 1 / mean ||phi(o_0) - g||``;
* ``untrained_scalar``: the quick encoder with a random scalar head: a chance-level check
  (Kendall's tau near 0).

``algorithms/pixel_distance.py`` is the fourth: the distance to the mean goal-set frame.
``kappa`` is ``1 / mean`` first-frame distance over the training demos in every case.

    python algorithms/null_rewards.py --kind untrained_distance --seed 0 --stage reward
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import torch
from torch import nn

from mqme_bench import data, method, protocol
from mqme_bench.data.torch_data import render_frames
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
    kind: Literal["nearest_goal", "untrained_distance", "untrained_scalar"] = "untrained_distance"
    """which null reward (see the module docstring)"""
    frame_size: int = 64
    """frame size in pixels the reward reads"""
    embedding_dim: int = 32
    """D of the untrained encoder"""
    goals_per_embodiment: int = 100
    """goal frames per training embodiment kept by `nearest_goal`"""


class Pixels(nn.Module):
    """uint8 frames ``(N, S, S, 3)`` -> float ``(N, 3, S, S)`` in [0, 1] (no mean/std, as the original)."""

    def forward(self, frames: torch.Tensor) -> torch.Tensor:
        return frames.permute(0, 3, 1, 2).float() / 255.0


class SmallCNN(nn.Module):
    """4 conv layers (3x3, stride 2, BatchNorm, ReLU): S -> S/16, the last map flattened (it keeps where blocks are)."""

    def __init__(self, out_dim: int, frame_size: int, widths: tuple[int, ...] = (16, 32, 32, 32)):
        super().__init__()
        layers: list[nn.Module] = []
        c = 3
        for w in widths:
            layers += [nn.Conv2d(c, w, 3, stride=2, padding=1), nn.BatchNorm2d(w), nn.ReLU()]
            c = w
        side = frame_size // 2 ** len(widths)
        self.net = nn.Sequential(*layers, nn.Flatten(), nn.Linear(c * side * side, out_dim))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)


class NearestGoal(nn.Module):
    """``-kappa * min_g ||o - g||`` in pixel space (values in [0, 1]): uint8 ``(N, S, S, 3)`` -> ``(N,)``."""

    def __init__(self, goals: np.ndarray, kappa: float):
        super().__init__()
        self.register_buffer("goals", torch.from_numpy(goals.reshape(len(goals), -1)))  # uint8, (G, S*S*3)
        self.register_buffer("kappa", torch.tensor(kappa))

    def forward(self, frames: torch.Tensor) -> torch.Tensor:
        pixels = frames.reshape(frames.shape[0], -1).float() / 255.0
        goals = self.goals.float() / 255.0
        squared = (pixels * pixels).sum(1, keepdim=True) - 2 * pixels @ goals.T + (goals * goals).sum(1)
        return -self.kappa * squared.clamp(min=0).min(dim=1).values.sqrt()


class DistanceToGoalReward(nn.Module):
    """``-kappa * ||phi(o) - g||``: uint8 frames ``(N, S, S, 3)`` -> rewards ``(N,)``."""

    def __init__(self, encoder: nn.Module, goal: torch.Tensor, kappa: float):
        super().__init__()
        self.encoder = encoder
        self.register_buffer("goal", goal.reshape(1, -1).float())
        self.register_buffer("kappa", torch.tensor(float(kappa)))

    def forward(self, frames: torch.Tensor) -> torch.Tensor:
        return -self.kappa * torch.linalg.vector_norm(self.encoder(frames) - self.goal, dim=1)


class ScalarReward(nn.Module):
    """``f(o)``: uint8 frames ``(N, S, S, 3)`` -> rewards ``(N,)``."""

    def __init__(self, head: nn.Module):
        super().__init__()
        self.head = head

    def forward(self, frames: torch.Tensor) -> torch.Tensor:
        return self.head(frames).squeeze(1)


@torch.no_grad()
def batchnorm_statistics(encoder: nn.Module, frames: np.ndarray) -> None:
    """Set the BatchNorm running statistics from ``frames`` (train-mode passes, no gradient, no weights change)."""
    for module in encoder.modules():
        if isinstance(module, nn.BatchNorm2d):
            module.reset_running_stats()
            module.momentum = None  # a cumulative average over the passes
    encoder.train()
    for i in range(0, len(frames), 256):
        encoder(torch.from_numpy(frames[i : i + 256]))
    encoder.eval()


@torch.no_grad()
def embed(encoder: nn.Module, frames: np.ndarray) -> torch.Tensor:
    return torch.cat([encoder(torch.from_numpy(frames[i : i + 256])) for i in range(0, len(frames), 256)])


def learn_reward(args: Args, device: str) -> method.LearnedReward:
    held_out, size = args.run.embodiment, args.frame_size
    embodiments = data.training_embodiments(held_out)
    demos = data.load_or_build(data.MQME_DATASET, split="train", embodiments=embodiments)
    firsts = np.stack([render_frames(d, np.array([0]), size)[0] for d in demos])
    datasets = [DatasetUsed(data.MQME_DATASET, "train")]
    if args.kind == "untrained_scalar":
        encoder = nn.Sequential(Pixels(), SmallCNN(1, size))
        rng = np.random.default_rng([args.run.seed, 0])
        sample = np.stack([render_frames(d, rng.integers(len(d.states), size=4), size) for d in demos])
        batchnorm_statistics(encoder, sample.reshape(-1, size, size, 3))
        labels = [LabelsUsed("none", 0, {"note": "no labels: a random network"})]
        return method.LearnedReward(
            ScalarReward(encoder), size, "reference", datasets, labels, images=sample.size // (size * size * 3)
        )
    experts = data.load_or_build(data.EXPERT_DATASET, split="train", embodiments=embodiments)
    goals = data.goal_set(experts, held_out=held_out)
    goal_frames = goals.frames(size)
    datasets.append(DatasetUsed(data.EXPERT_DATASET, "goal_set"))
    if args.kind == "nearest_goal":
        keep = np.concatenate(
            [np.flatnonzero(goals.embodiments == e)[: args.goals_per_embodiment] for e in embodiments]
        )
        reference = NearestGoal(goal_frames[keep], 1.0)
        kappa = 1.0 / float(-reference(torch.from_numpy(firsts)).mean())
        labels = [LabelsUsed("goal_set", len(keep), {**goals.params, "per_embodiment": args.goals_per_embodiment})]
        return method.LearnedReward(NearestGoal(goal_frames[keep], kappa), size, "reference", datasets, labels,
                                    images=len(keep) + len(firsts), params={"kappa": kappa})  # fmt: skip
    encoder = nn.Sequential(Pixels(), SmallCNN(args.embedding_dim, size))
    batchnorm_statistics(encoder, firsts)
    goal = embed(encoder, goal_frames).mean(dim=0)
    kappa = 1.0 / float(torch.linalg.vector_norm(embed(encoder, firsts) - goal, dim=1).mean())
    labels = [LabelsUsed.of("goal_set", goals)]
    return method.LearnedReward(DistanceToGoalReward(encoder, goal, kappa), size, "reference", datasets, labels,
                                images=len(goal_frames) + 2 * len(firsts), params={"kappa": kappa})  # fmt: skip


if __name__ == "__main__":
    method.main(Args, learn_reward, file=__file__, name=lambda a: a.kind)

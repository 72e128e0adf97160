"""XPrefs: a representation trained from pairwise preferences through a distance-to-goal reward.

The MQME paper's XPrefs. The same Bradley-Terry loss as X-RLHF, but a frame's reward is
``-||phi(o) - g||`` of a D-dim embedding ``phi`` and a *static* goal ``g``, so preferences shape
the representation directly. ``--goal origin`` (the original's final config) fixes ``g = 0``;
``--goal goalset`` fixes ``g`` to the mean embedding of the goal set G* under the encoder at
initialisation (static, so the goal cannot chase the representation: the paper found a goal
recomputed during training unstable). A trajectory's score is the mean reward of its frames.
After training, ``kappa`` is the original's: the *maximum* over the first frames of up to 100
preference-referenced demos per training embodiment of ``||phi(o_0) - g||``, and the reward is
``-||phi(o) - g|| / kappa``.

    python algorithms/xprefs.py --seed 0
    python algorithms/xprefs.py --goal goalset --seed 0
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
import torch
import torch.nn.functional as F
import torchvision
from torch import nn
from tqdm import tqdm

from mqme_bench import data, method, protocol
from mqme_bench.data.torch_data import render_frames, sample_frame_indices
from mqme_bench.protocol import ProtocolConfig
from mqme_bench.results import DatasetUsed, LabelsUsed


@dataclass
class Args:
    run: method.Run = field(default_factory=method.RunArgs)
    """the run: seed, held-out embodiment, config preset, device, output folder"""
    protocol: ProtocolConfig = protocol.QUICK
    """SAC and evaluation settings of the RL stage"""
    stage: method.Stage = "all"
    """`reward`: learn and score the reward; `rl`: SAC with the reward saved in the run folder; `all`: both"""
    goal: Literal["origin", "goalset"] = "origin"
    """the static goal: the origin of the embedding space, or the mean embedding of G* at initialisation"""
    encoder: Literal["cnn", "resnet18"] = "cnn"
    """`cnn`: 4 stride-2 conv layers with BatchNorm, last map flattened; `resnet18`: torchvision ResNet18"""
    pretrained_weights: Path | None = None
    """a local ResNet18 state dict (ImageNet) to start from; nothing is ever downloaded"""
    frame_size: int = 64
    """frame size in pixels the reward reads"""
    embedding_dim: int = 32
    """D, the embedding size"""
    n_pairs: int = 5000
    """preference labels (pairs of demos of two different training embodiments)"""
    iterations: int = 800
    """gradient steps (800 x 10 pairs passes the 5,000 labels 1.6 times)"""
    pairs_per_batch: int = 10
    """preference pairs per step, taken in the labeler's (random) order, cycling"""
    frames_per_video: int | None = 16
    """sorted uniformly sampled frames that score a demo (None: every frame, as the original)"""
    lr: float = 1e-3
    """Adam learning rate (the original's 1e-3)"""
    augment: bool = False
    """random resized crop, colour jitter, grayscale and blur, the same for every frame of a video"""
    goal_set_size: int = 800
    """goal frames per training embodiment in G* (used by `--goal goalset`)"""


PAPER = {"encoder": "resnet18", "frame_size": 112, "iterations": 4000, "frames_per_video": None}
"""The original's run: ResNet18 + 32-d head at 112 px, every frame, 4,000 steps of 10 pairs, Adam 1e-3."""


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


def make_encoder(args: Args, out_dim: int) -> nn.Module:
    """uint8 frames -> ``(N, out_dim)``: the quick CNN or ResNet18 (optionally from local weights) + linear head."""
    if args.encoder == "cnn":
        if args.frame_size % 16:
            raise ValueError(f"--frame-size must be a multiple of 16 for the cnn encoder, got {args.frame_size}")
        return nn.Sequential(Pixels(), SmallCNN(out_dim, args.frame_size))
    net = torchvision.models.resnet18(weights=None)
    if args.pretrained_weights is not None:
        net.load_state_dict(torch.load(args.pretrained_weights, map_location="cpu", weights_only=True))
    net.fc = nn.Linear(512, out_dim)
    return nn.Sequential(Pixels(), net)


def augmenter(args: Args) -> nn.Module | None:
    """The original's train augmentations (torchvision v2: one draw of parameters per video)."""
    if not args.augment:
        return None
    from torchvision.transforms import v2

    size = (args.frame_size, args.frame_size)
    return v2.Compose(
        [
            v2.RandomResizedCrop(size, scale=(0.8, 1.0), ratio=(0.75, 4 / 3), antialias=True),
            v2.RandomApply([v2.ColorJitter(0.4, 0.4, 0.1, 0.1)], p=0.8),
            v2.RandomGrayscale(p=0.2),
            v2.RandomApply([v2.GaussianBlur(13, sigma=(1.0, 2.0))], p=0.2),
        ]
    )


@torch.no_grad()
def embed(encoder: nn.Module, frames: np.ndarray, device: str, batch: int = 256) -> torch.Tensor:
    """``(N, D)`` embeddings of uint8 frames ``(N, S, S, 3)``, in eval mode."""
    encoder.eval()
    out = [encoder(torch.from_numpy(frames[i : i + batch]).to(device)).cpu() for i in range(0, len(frames), batch)]
    return torch.cat(out)


class DistanceToGoalReward(nn.Module):
    """``-kappa * ||phi(o) - g||``: uint8 frames ``(N, S, S, 3)`` -> rewards ``(N,)``."""

    def __init__(self, encoder: nn.Module, goal: torch.Tensor, kappa: float):
        super().__init__()
        self.encoder = encoder
        self.register_buffer("goal", goal.reshape(1, -1).float())
        self.register_buffer("kappa", torch.tensor(float(kappa)))

    def forward(self, frames: torch.Tensor) -> torch.Tensor:
        return -self.kappa * torch.linalg.vector_norm(self.encoder(frames) - self.goal, dim=1)


def bradley_terry_loss(score_first: torch.Tensor, score_second: torch.Tensor, p_first: torch.Tensor) -> torch.Tensor:
    """``BCE(sigmoid(R1 - R2), p)`` over ``(P,)`` trajectory scores; ``p`` = 1, 0 or 0.5 (a tie)."""
    return F.binary_cross_entropy_with_logits(score_first - score_second, p_first)


def clip(video: data.Episode, args: Args, rng: np.random.Generator, augment: nn.Module | None) -> torch.Tensor:
    """The frames that score ``video``: ``(K, S, S, 3)`` uint8, sorted sampled steps (or all)."""
    n = len(video.states)
    idx = np.arange(n) if args.frames_per_video is None else sample_frame_indices(n, args.frames_per_video, rng)
    frames = torch.from_numpy(render_frames(video, idx, args.frame_size))
    if augment is not None:
        frames = augment(frames.permute(0, 3, 1, 2)).permute(0, 2, 3, 1).contiguous()
    return frames


def learn_reward(args: Args, device: str) -> method.LearnedReward:
    held_out = args.run.embodiment
    train_embs = data.training_embodiments(held_out)
    videos = data.load_or_build(data.MQME_DATASET, split="train", embodiments=train_embs, progress=args.run.progress)
    prefs = data.preference_pairs(videos, held_out=held_out, n_pairs=args.n_pairs, seed=args.run.seed, pairing="cross")
    rng = np.random.default_rng([args.run.seed, 0])
    size = args.frame_size

    encoder = make_encoder(args, args.embedding_dim).to(device)
    labels = [LabelsUsed.of("preferences", prefs)]
    datasets = [DatasetUsed(data.MQME_DATASET, "train")]
    images = 0
    if args.goal == "origin":
        goal = torch.zeros(args.embedding_dim)
    else:
        experts = data.load_or_build(data.EXPERT_DATASET, split="train", embodiments=train_embs)
        goals = data.goal_set(experts, held_out=held_out, per_embodiment=args.goal_set_size)
        goal_frames = goals.frames(size)
        goal = embed(encoder, goal_frames, device).mean(dim=0)
        images += len(goal_frames)
        labels.append(LabelsUsed.of("goal_set", goals))
        datasets.append(DatasetUsed(data.EXPERT_DATASET, "goal_set"))
    goal_on_device = goal.to(device)
    augment = augmenter(args)
    optimizer = torch.optim.Adam(encoder.parameters(), lr=args.lr)
    bar = tqdm(range(args.iterations), desc="Bradley-Terry via distance", unit="step", disable=not args.run.progress)
    encoder.train()
    for step in bar:
        rows = (step * args.pairs_per_batch + np.arange(args.pairs_per_batch)) % len(prefs)
        clips = [clip(videos[i], args, rng, augment) for r in rows for i in (prefs.first[r], prefs.second[r])]
        lengths = [len(c) for c in clips]
        frame_rewards = -torch.linalg.vector_norm(encoder(torch.cat(clips).to(device)) - goal_on_device, dim=1)
        scores = torch.stack([chunk.mean() for chunk in frame_rewards.split(lengths)])
        p_first = torch.from_numpy(prefs.p_first[rows]).float().to(device)
        loss = bradley_terry_loss(scores[0::2], scores[1::2], p_first)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        images += sum(lengths)
        bar.set_postfix(loss=f"{loss.item():.4f}")

    # kappa: the largest first-frame distance over up to 100 preference-referenced demos per embodiment.
    referenced = np.unique(np.concatenate([prefs.first, prefs.second]))
    firsts = []
    for emb in train_embs:
        mine = [i for i in referenced if videos[i].embodiment == emb][:100]
        firsts += [render_frames(videos[i], np.array([0]), size)[0] for i in mine]
    distances = torch.linalg.vector_norm(embed(encoder, np.stack(firsts), device) - goal, dim=1)
    kappa = 1.0 / float(distances.max())
    images += len(firsts)
    return method.LearnedReward(
        module=DistanceToGoalReward(encoder.cpu(), goal, kappa),
        frame_size=size,
        kind="distance_to_goal",
        datasets=datasets,
        labels=labels,
        images=images,
        params={"kappa": kappa, "goal": args.goal, "final_bt_loss": float(loss.item())},
    )


if __name__ == "__main__":
    method.main(Args, learn_reward, file=__file__, paper=PAPER)

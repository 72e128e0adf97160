"""XTriplets: a representation trained from ranked triplets, rewarded by distance to the goal set.

The MQME paper's XTriplets. Each label ranks three mixed-quality demos of the training
embodiments, ``A > B > C`` by mean ground-truth reward per step (``mqme_bench.data.ranked_triplets``).
With ``d(X, Y) = sum_t ||phi(X_t) - phi(Y_t)||`` over the t-th of K sorted sampled frames of each
video, the loss is the cross-entropy of ``softmax([-d(A, B), -d(A, C)])`` against the first:
the anchor A should be nearer the next best B than the worst C. The representation is then used
as XIRL's: ``-kappa * ||phi(o) - g||`` with ``g`` the mean embedding of the goal set G* and
``kappa = 1 / mean ||phi(first frame) - g||`` over the training demos.

    python algorithms/xtriplets.py --seed 0
    python algorithms/xtriplets.py --config paper --pretrained-weights resnet18.pth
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
    encoder: Literal["cnn", "resnet18"] = "cnn"
    """`cnn`: 4 stride-2 conv layers with BatchNorm, last map flattened; `resnet18`: torchvision ResNet18"""
    pretrained_weights: Path | None = None
    """a local ResNet18 state dict (ImageNet) to start from; nothing is ever downloaded"""
    frame_size: int = 64
    """frame size in pixels the reward reads"""
    embedding_dim: int = 32
    """D, the embedding size"""
    iterations: int = 1500
    """gradient steps; every step consumes `triplets_per_batch` new triplet labels"""
    triplets_per_batch: int = 8
    """ranked triplets per step (the paper: 32)"""
    frames_per_video: int = 8
    """sorted uniformly sampled frames per video, matched by position (the original: 15)"""
    lr: float = 1e-3
    """Adam learning rate"""
    weight_decay: float = 1e-4
    """Adam's L2 penalty"""
    augment: bool = False
    """random resized crop, colour jitter, grayscale and blur, the same for every frame of a video"""
    goal_set_size: int = 800
    """goal frames per training embodiment in G*"""


PAPER = {"encoder": "resnet18", "frame_size": 112, "iterations": 4000, "triplets_per_batch": 32,
         "frames_per_video": 15, "lr": 1e-5, "augment": True}  # fmt: skip
"""The original's run: ResNet18 + 32-d head at 112 px, 4,000 steps of 32 triplets x 15 frames, Adam 1e-5."""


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


def triplet_loss(a: torch.Tensor, b: torch.Tensor, c: torch.Tensor) -> torch.Tensor:
    """Cross-entropy of ``[-d(A, B), -d(A, C)]`` with target 0; each input ``(T, K, D)`` (T triplets, K frames)."""
    d_ab = torch.linalg.vector_norm(a - b, dim=-1).sum(dim=1)
    d_ac = torch.linalg.vector_norm(a - c, dim=-1).sum(dim=1)
    logits = torch.stack([-d_ab, -d_ac], dim=1)
    return F.cross_entropy(logits, torch.zeros(len(a), dtype=torch.long, device=a.device))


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


def learn_reward(args: Args, device: str) -> method.LearnedReward:
    held_out = args.run.embodiment
    train_embs = data.training_embodiments(held_out)
    videos = data.load_or_build(data.MQME_DATASET, split="train", embodiments=train_embs, progress=args.run.progress)
    n_triplets = args.iterations * args.triplets_per_batch
    triplets = data.ranked_triplets(videos, held_out=held_out, n_triplets=n_triplets, seed=args.run.seed)
    rng = np.random.default_rng([args.run.seed, 0])
    size, k = args.frame_size, args.frames_per_video

    encoder = make_encoder(args, args.embedding_dim).to(device)
    augment = augmenter(args)
    optimizer = torch.optim.Adam(encoder.parameters(), lr=args.lr, weight_decay=args.weight_decay)
    bar = tqdm(range(args.iterations), desc="ranked triplets", unit="step", disable=not args.run.progress)
    encoder.train()
    for step in bar:
        rows = step * args.triplets_per_batch + np.arange(args.triplets_per_batch)
        clips = []
        for members in (triplets.best[rows], triplets.middle[rows], triplets.worst[rows]):
            for i in members:
                frames = torch.from_numpy(
                    render_frames(videos[i], sample_frame_indices(len(videos[i].states), k, rng), size)
                )
                if augment is not None:
                    frames = augment(frames.permute(0, 3, 1, 2)).permute(0, 2, 3, 1).contiguous()
                clips.append(frames)
        emb = encoder(torch.cat(clips).to(device)).reshape(3, args.triplets_per_batch, k, -1)
        loss = triplet_loss(emb[0], emb[1], emb[2])
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        bar.set_postfix(loss=f"{loss.item():.4f}")
    images = n_triplets * 3 * k

    experts = data.load_or_build(data.EXPERT_DATASET, split="train", embodiments=train_embs)
    goals = data.goal_set(experts, held_out=held_out, per_embodiment=args.goal_set_size)
    goal_frames = goals.frames(size)
    firsts = np.stack([render_frames(v, np.array([0]), size)[0] for v in videos])
    goal = embed(encoder, goal_frames, device).mean(dim=0)
    kappa = 1.0 / float(torch.linalg.vector_norm(embed(encoder, firsts, device) - goal, dim=1).mean())
    images += len(goal_frames) + len(firsts)
    return method.LearnedReward(
        module=DistanceToGoalReward(encoder.cpu(), goal, kappa),
        frame_size=size,
        kind="distance_to_goal",
        datasets=[DatasetUsed(data.MQME_DATASET, "train"), DatasetUsed(data.EXPERT_DATASET, "goal_set")],
        labels=[LabelsUsed.of("triplets", triplets), LabelsUsed.of("goal_set", goals)],
        images=images,
        params={"kappa": kappa, "goal": "mean embedding of the goal set G*", "final_triplet_loss": float(loss.item())},
    )


if __name__ == "__main__":
    method.main(Args, learn_reward, file=__file__, paper=PAPER)

"""Goal classifier: frames of the goal set G* are positives, frames of the mixed-quality demos negatives.

The baseline of Vecerik et al. (2019) as XIRL and the MQME paper run it. A network with a scalar
head is trained with BCE-with-logits to tell goal frames (G*: final frames of successful expert
demos of the three training embodiments) from frames of the training embodiments' MQME demos
(the original's ``last_and_randoms`` idea: goals against frames from anywhere in a video). The
reward of a frame is the classifier's probability ``sigmoid(f(o))`` in (0, 1), unscaled.

    python algorithms/goal_classifier.py --seed 0
    python algorithms/goal_classifier.py --config paper --pretrained-weights resnet18.pth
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
    """`reward`: learn and score the reward; `rl`: SAC with the reward saved in the run folder; `all`: both"""
    encoder: Literal["cnn", "resnet18"] = "cnn"
    """`cnn`: 4 stride-2 conv layers with BatchNorm, last map flattened; `resnet18`: torchvision ResNet18"""
    pretrained_weights: Path | None = None
    """a local ResNet18 state dict (ImageNet) to start from; nothing is ever downloaded"""
    frame_size: int = 64
    """frame size in pixels the reward reads"""
    iterations: int = 2000
    """gradient steps"""
    positives: int = 32
    """goal frames per batch"""
    negatives: int = 96
    """MQME frames per batch, each from a random video at a random step"""
    lr: float = 1e-3
    """Adam learning rate"""
    weight_decay: float = 1e-4
    """Adam's L2 penalty"""
    augment: bool = False
    """random resized crop, colour jitter, grayscale and blur"""
    goal_set_size: int = 800
    """goal frames per training embodiment in G*"""


PAPER = {"encoder": "resnet18", "frame_size": 112, "iterations": 6000, "positives": 32, "negatives": 448, "lr": 1e-5,
         "augment": True}  # fmt: skip
"""The paper's classifier run: ResNet18 at 112 px, 6,000 steps of 32 videos x (1 goal + 14 random frames).

XIRL's own config has 4 videos per batch; the MQME paper's fork sets 32 for every network."""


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


class GoalProbability(nn.Module):
    """``sigmoid(f(o))``: uint8 frames ``(N, S, S, 3)`` -> rewards ``(N,)`` in (0, 1)."""

    def __init__(self, classifier: nn.Module):
        super().__init__()
        self.classifier = classifier

    def forward(self, frames: torch.Tensor) -> torch.Tensor:
        return torch.sigmoid(self.classifier(frames).squeeze(1))


def learn_reward(args: Args, device: str) -> method.LearnedReward:
    held_out = args.run.embodiment
    train_embs = data.training_embodiments(held_out)
    videos = data.load_or_build(data.MQME_DATASET, split="train", embodiments=train_embs, progress=args.run.progress)
    experts = data.load_or_build(data.EXPERT_DATASET, split="train", embodiments=train_embs)
    goals = data.goal_set(experts, held_out=held_out, per_embodiment=args.goal_set_size)
    size = args.frame_size
    goal_frames = torch.from_numpy(goals.frames(size))  # (G, S, S, 3)
    rng = np.random.default_rng([args.run.seed, 0])

    classifier = make_encoder(args, 1).to(device)
    augment = augmenter(args)
    optimizer = torch.optim.Adam(classifier.parameters(), lr=args.lr, weight_decay=args.weight_decay)
    target = torch.cat([torch.ones(args.positives), torch.zeros(args.negatives)]).to(device)
    bar = tqdm(range(args.iterations), desc="goal classifier", unit="step", disable=not args.run.progress)
    classifier.train()
    for _ in bar:
        positives = goal_frames[rng.choice(len(goal_frames), size=args.positives)]
        negatives = []
        for i in rng.choice(len(videos), size=args.negatives):
            step = rng.integers(len(videos[i].states), size=1)
            negatives.append(torch.from_numpy(render_frames(videos[i], step, size)))
        frames = torch.cat([positives, *negatives])
        if augment is not None:
            frames = torch.stack([augment(f.permute(2, 0, 1)).permute(1, 2, 0) for f in frames])
        logits = classifier(frames.contiguous().to(device)).squeeze(1)
        loss = F.binary_cross_entropy_with_logits(logits, target)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        bar.set_postfix(loss=f"{loss.item():.4f}")
    images = args.iterations * (args.positives + args.negatives)
    return method.LearnedReward(
        module=GoalProbability(classifier.cpu()),
        frame_size=size,
        kind="probability",
        datasets=[DatasetUsed(data.MQME_DATASET, "train"), DatasetUsed(data.EXPERT_DATASET, "goal_set")],
        labels=[LabelsUsed.of("goal_set", goals)],
        images=images,
        params={"final_bce_loss": float(loss.item())},
    )


if __name__ == "__main__":
    method.main(Args, learn_reward, file=__file__, paper=PAPER)

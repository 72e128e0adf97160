"""X-RLHF: a scalar reward trained end to end from pairwise preferences (Bradley-Terry), across embodiments.

The MQME paper's X-RLHF. A network with a scalar head scores each frame, ``f(o)``; a
trajectory's score is the mean over its frames, ``R(tau) = mean_t f(o_t)`` (the mean also keeps
the 50-step LongStick comparable with the 100-step embodiments). The labels are the 5,000
cross-embodiment preference pairs of the training embodiments' mixed-quality demos
(``mqme_bench.data.preference_pairs``: the preferred demo has the higher mean ground-truth reward
per step); the loss is Bradley-Terry, ``BCE(sigmoid(R1 - R2), p_first)``, which takes soft 0.5
targets for ties if the teacher gives them. The reward of a frame is ``f(o)``, raw.

    python algorithms/xrlhf.py --seed 0
    python algorithms/xrlhf.py --n-pairs 1000 --seed 0      # a smaller label budget
    python algorithms/xrlhf.py --config paper --pretrained-weights resnet18.pth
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


PAPER = {"encoder": "resnet18", "frame_size": 112, "iterations": 4000, "frames_per_video": None}
"""The original's run: ResNet18 + scalar head at 112 px, every frame, 4,000 steps of 10 pairs, Adam 1e-3."""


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


class ScalarReward(nn.Module):
    """``f(o)``: uint8 frames ``(N, S, S, 3)`` -> rewards ``(N,)``."""

    def __init__(self, head: nn.Module):
        super().__init__()
        self.head = head

    def forward(self, frames: torch.Tensor) -> torch.Tensor:
        return self.head(frames).squeeze(1)


def learn_reward(args: Args, device: str) -> method.LearnedReward:
    held_out = args.run.embodiment
    train_embs = data.training_embodiments(held_out)
    videos = data.load_or_build(data.MQME_DATASET, split="train", embodiments=train_embs, progress=args.run.progress)
    prefs = data.preference_pairs(videos, held_out=held_out, n_pairs=args.n_pairs, seed=args.run.seed, pairing="cross")
    rng = np.random.default_rng([args.run.seed, 0])

    reward = make_encoder(args, 1).to(device)
    augment = augmenter(args)
    optimizer = torch.optim.Adam(reward.parameters(), lr=args.lr)
    images = 0
    bar = tqdm(range(args.iterations), desc="Bradley-Terry", unit="step", disable=not args.run.progress)
    reward.train()
    for step in bar:
        rows = (step * args.pairs_per_batch + np.arange(args.pairs_per_batch)) % len(prefs)
        clips = [clip(videos[i], args, rng, augment) for r in rows for i in (prefs.first[r], prefs.second[r])]
        lengths = [len(c) for c in clips]
        frame_rewards = reward(torch.cat(clips).to(device)).squeeze(1)
        scores = torch.stack([chunk.mean() for chunk in frame_rewards.split(lengths)])  # R(tau) per clip
        p_first = torch.from_numpy(prefs.p_first[rows]).float().to(device)
        loss = bradley_terry_loss(scores[0::2], scores[1::2], p_first)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        images += sum(lengths)
        bar.set_postfix(loss=f"{loss.item():.4f}")
    return method.LearnedReward(
        module=ScalarReward(reward.cpu()),
        frame_size=args.frame_size,
        kind="scalar",
        datasets=[DatasetUsed(data.MQME_DATASET, "train")],
        labels=[LabelsUsed.of("preferences", prefs)],
        images=images,
        params={"final_bt_loss": float(loss.item())},
    )


if __name__ == "__main__":
    method.main(Args, learn_reward, file=__file__, paper=PAPER)

"""XIRL: a temporal cycle-consistency (TCC) representation of demo videos, rewarded by distance to the goal.

Zakka et al. (2021), as the MQME paper runs it. An encoder phi maps a frame to a D-dim embedding
and is trained with TCC on videos of the three training embodiments (no actions, no rewards);
the reward of a frame is ``-kappa * ||phi(o) - g||`` with ``g`` a goal embedding and ``kappa``
``1 / mean ||phi(first frame) - g||`` over the training demos, so a typical start scores
about -1 and the goal 0.

* ``--data expert`` (method ``xirl``, the oracle of representation learning): near-optimal demos
  of ``mqme-sweep-expert-v0``; ``g`` = mean embedding of their last frames.
* ``--data mqme`` (method ``xirl_mixed``): the mixed-quality ``mqme-sweep-v0``; ``g`` = mean
  embedding of the goal set G* (final frames of successful expert demos of the training
  embodiments), since the last frames of mixed demos are not goals.

TCC (the original's final config): every ordered pair (i, j) of the batch's videos; the soft
nearest neighbour in j of each frame of i under similarity ``-||u - v||^2 / D / temperature``,
cycled back to i; the loss is the MSE between the frame's normalised time and the expected time
of the cycled-back distribution (``regression_mse``). Frames are sorted uniform samples.

    python algorithms/xirl.py --seed 0                       # quick: small CNN, 64 px, CPU minutes
    python algorithms/xirl.py --data mqme --seed 0           # XIRL-Mixed
    python algorithms/xirl.py --config paper --pretrained-weights resnet18.pth   # ResNet18, 112 px, GPU
    python algorithms/xirl.py --stage reward                 # learn and score the reward only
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
    data: Literal["expert", "mqme"] = "expert"
    """`expert`: near-optimal demos (method xirl); `mqme`: mixed-quality demos, goal from G* (method xirl_mixed)"""
    encoder: Literal["cnn", "resnet18"] = "cnn"
    """`cnn`: 4 stride-2 conv layers with BatchNorm, last map flattened; `resnet18`: torchvision ResNet18"""
    pretrained_weights: Path | None = None
    """a local ResNet18 state dict (ImageNet) to start from; nothing is ever downloaded"""
    frame_size: int = 64
    """frame size in pixels the reward reads"""
    embedding_dim: int = 32
    """D, the embedding size"""
    iterations: int = 2000
    """TCC gradient steps"""
    batch_videos: int = 4
    """videos per batch: every ordered pair is a TCC cycle"""
    frames_per_video: int = 32
    """sorted uniformly sampled frames per video"""
    lr: float = 1e-3
    """Adam learning rate"""
    weight_decay: float = 1e-4
    """Adam's L2 penalty"""
    temperature: float = 1.0
    """softmax temperature of the TCC similarities"""
    augment: bool = False
    """random resized crop, colour jitter, grayscale and blur, the same for every frame of a video"""
    goal_set_size: int = 800
    """goal frames per training embodiment in G* (used by `--data mqme`)"""


PAPER = {
    "encoder": "resnet18",
    "frame_size": 112,
    "iterations": 4000,
    "batch_videos": 32,
    "frames_per_video": 40,
    "lr": 1e-5,
    "augment": True,
}
"""The paper's TCC run: ResNet18 + linear head at 112 px, 4,000 steps of 32 videos x 40 frames, Adam 1e-5.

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


def tcc_loss(emb: torch.Tensor, times: torch.Tensor, temperature: float) -> torch.Tensor:
    """Deterministic TCC with the regression-MSE cycle-back loss.

    Args:
        emb: ``(B, K, D)`` embeddings of K sorted frames of each of B videos.
        times: ``(B, K)`` each frame's index divided by its video's length.
        temperature: softmax temperature.

    Returns the mean over the ``B (B - 1)`` ordered pairs and their K frames of
    ``(t_k - sum_n beta_kn t_n)^2``, where ``beta`` is the cycle-back distribution.
    """
    b, _, d = emb.shape
    u = emb[:, None].expand(b, b, *emb.shape[1:])  # u[i, j] = video i
    v = emb[None].expand(b, b, *emb.shape[1:])  # v[i, j] = video j
    alpha = (-torch.cdist(u, v).pow(2) / d / temperature).softmax(dim=-1)  # (B, B, K, K): i's frames over j's
    nearest = alpha @ v  # soft nearest neighbours in j, (B, B, K, D)
    beta = (-torch.cdist(nearest, u).pow(2) / d / temperature).softmax(dim=-1)  # back over i's frames
    t = times[:, None].expand(b, b, -1)
    t_pred = (beta @ t.unsqueeze(-1)).squeeze(-1)
    off_diagonal = ~torch.eye(b, dtype=torch.bool, device=emb.device)
    return F.mse_loss(t_pred[off_diagonal], t[off_diagonal])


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
    source = data.EXPERT_DATASET if args.data == "expert" else data.MQME_DATASET
    videos = data.load_or_build(source, split="train", embodiments=train_embs, progress=args.run.progress)
    rng = np.random.default_rng([args.run.seed, 0])
    size = args.frame_size

    encoder = make_encoder(args, args.embedding_dim).to(device)
    augment = augmenter(args)
    optimizer = torch.optim.Adam(encoder.parameters(), lr=args.lr, weight_decay=args.weight_decay)
    k = args.frames_per_video
    bar = tqdm(range(args.iterations), desc=f"TCC on {source}", unit="step", disable=not args.run.progress)
    encoder.train()
    for _ in bar:
        batch = rng.choice(len(videos), size=args.batch_videos, replace=False)
        frames, times = [], []
        for i in batch:
            idx = sample_frame_indices(len(videos[i].states), k, rng)
            clip = torch.from_numpy(render_frames(videos[i], idx, size))  # (K, S, S, 3) uint8
            if augment is not None:
                clip = augment(clip.permute(0, 3, 1, 2)).permute(0, 2, 3, 1).contiguous()
            frames.append(clip)
            times.append(torch.from_numpy(idx / len(videos[i].states)).float())
        emb = encoder(torch.cat(frames).to(device)).reshape(args.batch_videos, k, -1)
        loss = tcc_loss(emb, torch.stack(times).to(device), args.temperature)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        bar.set_postfix(loss=f"{loss.item():.4f}")
    images = args.iterations * args.batch_videos * k

    # The goal embedding and kappa, in eval mode.
    firsts = np.stack([render_frames(v, np.array([0]), size)[0] for v in videos])
    if args.data == "expert":
        goal_frames = np.stack([render_frames(v, np.array([len(v.states) - 1]), size)[0] for v in videos])
        goal_source = "mean embedding of the last frames of the training demos"
        labels = [LabelsUsed("expert_demos", len(videos), {"dataset": source, "embodiments": list(train_embs)})]
        datasets = [DatasetUsed(source, "train")]
    else:
        experts = data.load_or_build(data.EXPERT_DATASET, split="train", embodiments=train_embs)
        goals = data.goal_set(experts, held_out=held_out, per_embodiment=args.goal_set_size)
        goal_frames = goals.frames(size)
        goal_source = "mean embedding of the goal set G*"
        labels = [LabelsUsed.of("goal_set", goals)]
        datasets = [DatasetUsed(source, "train"), DatasetUsed(data.EXPERT_DATASET, "goal_set")]
    goal = embed(encoder, goal_frames, device).mean(dim=0)
    kappa = 1.0 / float(torch.linalg.vector_norm(embed(encoder, firsts, device) - goal, dim=1).mean())
    images += len(firsts) + len(goal_frames)
    return method.LearnedReward(
        module=DistanceToGoalReward(encoder.cpu(), goal, kappa),
        frame_size=size,
        kind="distance_to_goal",
        datasets=datasets,
        labels=labels,
        images=images,
        params={"kappa": kappa, "goal": goal_source, "final_tcc_loss": float(loss.item())},
    )


if __name__ == "__main__":
    method.main(
        Args, learn_reward, file=__file__, paper=PAPER, name=lambda a: "xirl" if a.data == "expert" else "xirl_mixed"
    )

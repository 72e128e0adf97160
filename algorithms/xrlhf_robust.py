"""X-RLHF-Robust: Bradley-Terry from preferences on frames redrawn in colours of its own, scaled for SAC.

X-RLHF (``algorithms/xrlhf.py``) with appearance randomisation and a reward scale for SAC, and
three more ingredients behind flags for ablation (off by default: they did not help):

* **Appearance randomisation** (``--restyle``, default 0.2): the renderer redraws any world
  state in any style, so each training clip is drawn, with probability ``restyle``, with random
  debris and goal colours of the method's *own* palette (``own_palette_colour``: RGB at least
  ``PALETTE_MARGIN`` from every colour of X-MAGICAL's palette, ``COLOR_NAMES``, and from the
  scene's neutral colours). The benchmark's recoloured stress set draws X-MAGICAL's named
  colours, which training never shows, so it stays a test of generalisation. No label is added.
* **Scaling for SAC** (``--scale``): after training, the reward is mapped affinely so that the
  5th and 95th percentiles of its values on the training demos' frames fall on 0 and 1 (the
  range of the ground-truth reward); the two constants are recorded in the artefact.
* ``--random-shapes``: random styles also draw random debris shapes.
* **Consistency** (``--consistency``): ``consistency_frames`` frames of every clip are also drawn
  in a second random style; the squared difference of the two drawings' rewards, over the
  batch's reward variance (detached), is added to the loss: ``lambda_c * mean((f(o) - f(o'))^2) / Var f``.
* **Within-demo ranking** (``--temporal``): later frames of demos that win most of their
  preferences should score higher than earlier ones (``softplus(f(o_i) - f(o_j))`` for sampled
  ``i < j``, weighted by the demo's win rate above one half); no label beyond the preferences.
* ``--grey``: the reward reads frames in grey (luminance), so colour is no input at all.

The labels are X-RLHF's: 5,000 cross-embodiment preference pairs over the training embodiments'
mixed-quality demos; a trajectory's score is the mean of its frames' ``f(o)`` and the loss is
``BCE(sigmoid(R1 - R2), p_first)``. Seed 0 on held-out MediumStick (clean / recoloured /
near-miss Kendall's tau; X-RLHF's seed 0: 0.921 / 0.518 / 0.804): these defaults 0.871 / 0.802
/ 0.769; ``--restyle 0.5`` with shapes and consistency 1: 0.714 / 0.714 / 0.127; consistency 1
on clean frames alone: 0.755 / 0.749 / 0.469; ``--temporal 0.5``: 0.871 / 0.808 / 0.731;
``--grey``: 0.862 / 0.798 / 0.755. Randomisation buys the recoloured tau at a cost in clean tau.

    python algorithms/xrlhf_robust.py --seed 0
    python algorithms/xrlhf_robust.py --restyle 0 --seed 0   # X-RLHF with the scaled reward only
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Final, Literal

import numpy as np
import torch
import torch.nn.functional as F
import torchvision
from torch import nn
from tqdm import tqdm

from mqme_bench import data, method, protocol
from mqme_bench.data.torch_data import sample_frame_indices
from mqme_bench.envs.geometry import COLOR_NAMES, DEBRIS_SHAPES, NUM_DEBRIS
from mqme_bench.envs.render import BACKGROUND, GREY, WHITE, SceneStyle, base_color, get_renderer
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
    iterations: int = 1200
    """gradient steps (1,200 x 10 pairs passes the 5,000 labels 2.4 times: randomised styles need more than 800)"""
    pairs_per_batch: int = 10
    """preference pairs per step, taken in the labeler's (random) order, cycling"""
    frames_per_video: int = 16
    """sorted uniformly sampled frames that score a demo"""
    lr: float = 1e-3
    """Adam learning rate (X-RLHF's 1e-3)"""
    restyle: float = 0.2
    """probability that a training clip is drawn in a random style of the method's own palette"""
    random_shapes: bool = False
    """random styles also draw random debris shapes (square, pentagon, star, circle)"""
    consistency: float = 0.0
    """weight of the consistency term (some frames of each clip also drawn in a second random style); 0: off"""
    consistency_frames: int = 4
    """frames of each clip, evenly spread, that the consistency term draws in a second style"""
    temporal: float = 0.0
    """weight of the within-demo ranking term for demos that win most of their preferences; 0: off"""
    scale: bool = True
    """map the reward so its 5th/95th percentiles on training frames are 0 and 1"""
    grey: bool = False
    """the reward reads frames in grey (luminance in all three channels): colour is no longer an input"""


PAPER = {"encoder": "resnet18", "frame_size": 112, "iterations": 4000}
"""The paper-sized run: ResNet18 + scalar head at 112 px, 4,000 steps of 10 pairs, Adam 1e-3."""

PALETTE_MARGIN: Final = 0.25
"""Least RGB distance (channels in [0, 1]) of an own-palette colour from every named colour."""
NEUTRAL_MARGIN: Final = 0.15
"""Least RGB distance from the scene's neutral colours (arena, background, robot grey), so objects stay visible."""
_NAMED: Final = np.array([base_color(c) for c in COLOR_NAMES])
_NEUTRAL: Final = np.array([WHITE, BACKGROUND, GREY])


def own_palette_colour(rng: np.random.Generator) -> str:
    """A ``"#rrggbb"`` colour of this method's palette: uniform RGB away from ``COLOR_NAMES`` and the neutrals."""
    while True:
        rgb = rng.integers(0, 256, 3)
        c = rgb / 255.0
        if (np.linalg.norm(_NAMED - c, axis=1).min() >= PALETTE_MARGIN
                and np.linalg.norm(_NEUTRAL - c, axis=1).min() >= NEUTRAL_MARGIN):  # fmt: skip
            return "#{:02x}{:02x}{:02x}".format(*rgb)


def random_style(embodiment: str, rng: np.random.Generator, shapes: bool) -> SceneStyle:
    """Own-palette debris and goal colours (each drawn on its own) and, with ``shapes``, random debris shapes."""
    debris = tuple(DEBRIS_SHAPES[int(i)] for i in rng.integers(len(DEBRIS_SHAPES), size=NUM_DEBRIS))
    return SceneStyle(
        embodiment=embodiment,
        debris_shapes=debris if shapes else ("square",) * NUM_DEBRIS,
        debris_colors=tuple(own_palette_colour(rng) for _ in range(NUM_DEBRIS)),
        goal_color=own_palette_colour(rng),
    )


class Grey(nn.Module):
    """uint8 frames ``(N, S, S, 3)`` -> their luminance (ITU-R 601) in all three channels, float ``(N, S, S, 3)``."""

    def __init__(self) -> None:
        super().__init__()
        self.register_buffer("weights", torch.tensor([0.299, 0.587, 0.114]))

    def forward(self, frames: torch.Tensor) -> torch.Tensor:
        return (frames.float() * self.weights).sum(-1, keepdim=True).expand(*frames.shape)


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


def bradley_terry_loss(score_first: torch.Tensor, score_second: torch.Tensor, p_first: torch.Tensor) -> torch.Tensor:
    """``BCE(sigmoid(R1 - R2), p)`` over ``(P,)`` trajectory scores; ``p`` = 1, 0 or 0.5 (a tie)."""
    return F.binary_cross_entropy_with_logits(score_first - score_second, p_first)


def consistency_loss(view: torch.Tensor, other: torch.Tensor) -> torch.Tensor:
    """``mean((f - f')^2) / Var f`` over ``(N,)`` frame rewards of the same states in two styles (variance detached)."""
    return (view - other).pow(2).mean() / (view.detach().var() + 1e-6)


def ranking_loss(frame_rewards: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
    """Later frames above earlier ones: mean ``softplus(f_i - f_j)`` over ``i < j`` per ``(C, K)`` clip, weighted."""
    diff = frame_rewards[:, :, None] - frame_rewards[:, None, :]  # [c, i, j] = f_i - f_j
    later = torch.triu(torch.ones_like(diff[0]), diagonal=1)
    per_clip = (F.softplus(diff) * later).sum((1, 2)) / later.sum()
    return (per_clip * weight).sum() / weight.sum().clamp(min=1e-6)


def win_rates(prefs: data.PreferenceLabels, n_videos: int) -> np.ndarray:
    """Each demo's share of the preferences it takes part in that it wins (ties count half); 0.5 if in none."""
    wins, seen = np.zeros(n_videos), np.zeros(n_videos)
    np.add.at(wins, prefs.first, prefs.p_first)
    np.add.at(wins, prefs.second, 1.0 - prefs.p_first)
    np.add.at(seen, prefs.first, 1.0)
    np.add.at(seen, prefs.second, 1.0)
    return np.where(seen > 0, wins / np.maximum(seen, 1.0), 0.5)


def consistency_steps(frames_per_video: int, n: int) -> np.ndarray:
    """The ``n`` positions, evenly spread, among a clip's ``frames_per_video`` frames that get a second style."""
    return np.unique(np.linspace(0, frames_per_video - 1, n).round().astype(np.int64))


def clip_views(video: data.Episode, args: Args, rng: np.random.Generator) -> tuple[torch.Tensor, torch.Tensor | None]:
    """The frames that score ``video`` ``(K, S, S, 3)``, and the consistency term's second drawing of some of them.

    The first is the dataset's scene, or with probability ``restyle`` a random style; the second
    (``None`` when the term is off) draws the steps at ``consistency_steps`` in another random style.
    """
    idx = sample_frame_indices(len(video.states), args.frames_per_video, rng)
    style = SceneStyle(embodiment=video.embodiment)
    if rng.random() < args.restyle:
        style = random_style(video.embodiment, rng, args.random_shapes)
    view = torch.from_numpy(get_renderer(style, args.frame_size).render_batch(video.states[idx]))
    if args.consistency == 0:
        return view, None
    other = random_style(video.embodiment, rng, args.random_shapes)
    steps = idx[consistency_steps(args.frames_per_video, args.consistency_frames)]
    return view, torch.from_numpy(get_renderer(other, args.frame_size).render_batch(video.states[steps]))


class ScaledReward(nn.Module):
    """``(f(o) - offset) / width``: uint8 frames ``(N, S, S, 3)`` -> rewards ``(N,)``."""

    def __init__(self, head: nn.Module, offset: float = 0.0, width: float = 1.0):
        super().__init__()
        self.head = head
        self.register_buffer("offset", torch.tensor(offset))
        self.register_buffer("width", torch.tensor(width))

    def forward(self, frames: torch.Tensor) -> torch.Tensor:
        return (self.head(frames).squeeze(1) - self.offset) / self.width


def scale_constants(reward: nn.Module, videos: data.EpisodeSet, args: Args, device: str) -> tuple[float, float]:
    """The 5th percentile and the 95th-minus-5th width of ``f`` on 16 frames of each of 300 training demos."""
    rng = np.random.default_rng([args.run.seed, 1])
    chosen = rng.choice(len(videos), size=min(300, len(videos)), replace=False)
    values = []
    with torch.no_grad():
        for i in chosen:
            video = videos[int(i)]
            idx = sample_frame_indices(len(video.states), 16, rng)
            frames = get_renderer(SceneStyle(embodiment=video.embodiment), args.frame_size).render_batch(
                video.states[idx]
            )
            values.append(reward(torch.from_numpy(frames).to(device)).squeeze(1).cpu().numpy())
    lo, hi = np.percentile(np.concatenate(values), [5, 95])
    return float(lo), float(max(hi - lo, 1e-6))


def learn_reward(args: Args, device: str) -> method.LearnedReward:
    held_out = args.run.embodiment
    train_embs = data.training_embodiments(held_out)
    videos = data.load_or_build(data.MQME_DATASET, split="train", embodiments=train_embs, progress=args.run.progress)
    prefs = data.preference_pairs(videos, held_out=held_out, n_pairs=args.n_pairs, seed=args.run.seed, pairing="cross")
    rng = np.random.default_rng([args.run.seed, 0])
    winning = torch.from_numpy(np.clip(2.0 * win_rates(prefs, len(videos)) - 1.0, 0.0, None)).float()
    steps = consistency_steps(args.frames_per_video, args.consistency_frames)

    reward = (nn.Sequential(Grey(), make_encoder(args, 1)) if args.grey else make_encoder(args, 1)).to(device)
    optimizer = torch.optim.Adam(reward.parameters(), lr=args.lr)
    images = 0
    bar = tqdm(range(args.iterations), desc="Bradley-Terry (restyled)", unit="step", disable=not args.run.progress)
    reward.train()
    for step in bar:
        rows = (step * args.pairs_per_batch + np.arange(args.pairs_per_batch)) % len(prefs)
        order = [int(i) for r in rows for i in (prefs.first[r], prefs.second[r])]
        clips = [clip_views(videos[i], args, rng) for i in order]
        frames = torch.cat([c[0] for c in clips] + [c[1] for c in clips if c[1] is not None]).to(device)
        out = reward(frames).squeeze(1)
        n, k = len(order), args.frames_per_video
        frame_rewards = out[: n * k].view(n, k)
        scores = frame_rewards.mean(1)  # R(tau) per clip
        p_first = torch.from_numpy(prefs.p_first[rows]).float().to(device)
        loss = bradley_terry_loss(scores[0::2], scores[1::2], p_first)
        if args.consistency > 0:
            other = out[n * k :].view(n, len(steps))
            loss = loss + args.consistency * consistency_loss(frame_rewards[:, steps].reshape(-1), other.reshape(-1))
        if args.temporal > 0:
            loss = loss + args.temporal * ranking_loss(frame_rewards, winning[order].to(device))
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        images += int(frames.shape[0])
        bar.set_postfix(loss=f"{loss.item():.4f}")
    reward.eval()
    offset, width = scale_constants(reward, videos, args, device) if args.scale else (0.0, 1.0)
    return method.LearnedReward(
        module=ScaledReward(reward.cpu(), offset, width),
        frame_size=args.frame_size,
        kind="scalar",
        datasets=[DatasetUsed(data.MQME_DATASET, "train")],
        labels=[LabelsUsed.of("preferences", prefs)],
        images=images,
        params={"final_loss": float(loss.item()), "offset": offset, "width": width},
    )


if __name__ == "__main__":
    method.main(Args, learn_reward, file=__file__, paper=PAPER)

"""My method: a scalar reward trained from pairwise preferences with the Bradley-Terry loss (replace this paragraph).

The template of a method file (``docs/adding-a-method.md``): copy it to ``algorithms/<name>.py``
and make it yours. As it stands it is a small X-RLHF: a CNN scores each frame, ``f(o)``; a
demo's score is the mean over a clip of its frames, ``R(tau) = mean_t f(o_t)``; the labels are
preference pairs of the training embodiments' mixed-quality demos
(``mqme_bench.data.preference_pairs``) and the loss is Bradley-Terry,
``BCE(sigmoid(R(tau_1) - R(tau_2)), p_first)``. The reward of a frame is ``f(o)``. The first
paragraph above describes the method on the leaderboard (the sweep copies it into the
submission's manifest).

    python algorithms/<name>.py --config smoke              # does it run end to end? about a minute
    python algorithms/<name>.py --seed 0                    # one seed of the quick config
    python algorithms/<name>.py --config paper --seed 0     # the paper's budget (PAPER below), a GPU job
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch
import torch.nn.functional as F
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
    frame_size: int = 64
    """frame size in pixels the reward reads (a multiple of 16)"""
    n_pairs: int = 5000
    """preference labels (pairs of demos of two different training embodiments); --config smoke: 50"""
    iterations: int = 800
    """gradient steps; --config smoke: 3"""
    pairs_per_batch: int = 10
    """preference pairs per step, taken in the labeler's (random) order, cycling"""
    frames_per_video: int = 16
    """sorted uniformly sampled frames that score a demo"""
    lr: float = 1e-3
    """Adam learning rate"""


PAPER = {"frame_size": 112, "iterations": 4000}
"""What ``--config paper`` changes in the defaults above (a flag still beats it)."""


class FrameReward(nn.Module):
    """``f(o)``: uint8 frames ``(N, S, S, 3)`` -> rewards ``(N,)``; 4 stride-2 conv layers, then a linear head.

    Everything the reward needs is inside, pixel scaling included: the artefact is this module exported to ONNX.
    """

    def __init__(self, frame_size: int, widths: tuple[int, ...] = (16, 32, 32, 32)):
        super().__init__()
        if frame_size % 16:
            raise ValueError(f"--frame-size must be a multiple of 16, got {frame_size}")
        layers: list[nn.Module] = []
        c = 3
        for w in widths:
            layers += [nn.Conv2d(c, w, 3, stride=2, padding=1), nn.ReLU()]
            c = w
        side = frame_size // 2 ** len(widths)
        self.net = nn.Sequential(*layers, nn.Flatten(), nn.Linear(c * side * side, 1))

    def forward(self, frames: torch.Tensor) -> torch.Tensor:
        return self.net(frames.permute(0, 3, 1, 2).float() / 255.0).squeeze(1)


def bradley_terry_loss(score_first: torch.Tensor, score_second: torch.Tensor, p_first: torch.Tensor) -> torch.Tensor:
    """``BCE(sigmoid(R1 - R2), p)`` over ``(P,)`` demo scores; ``p`` = 1 (the first preferred), 0 or 0.5 (a tie)."""
    return F.binary_cross_entropy_with_logits(score_first - score_second, p_first)


def clip(demo: data.Episode, args: Args, rng: np.random.Generator) -> torch.Tensor:
    """The frames that score ``demo``: ``(K, S, S, 3)`` uint8 at sorted, uniformly sampled steps."""
    idx = sample_frame_indices(len(demo.states), args.frames_per_video, rng)
    return torch.from_numpy(render_frames(demo, idx, args.frame_size))


def learn_reward(args: Args, device: str) -> method.LearnedReward:
    held_out = args.run.embodiment
    embodiments = data.training_embodiments(held_out)  # never the held-out one
    demos = data.load_or_build(data.MQME_DATASET, split="train", embodiments=embodiments, progress=args.run.progress)
    prefs = data.preference_pairs(demos, held_out=held_out, n_pairs=args.n_pairs, seed=args.run.seed)
    rng = np.random.default_rng([args.run.seed, 0])

    reward = FrameReward(args.frame_size).to(device)
    optimizer = torch.optim.Adam(reward.parameters(), lr=args.lr)
    images = 0
    bar = tqdm(range(args.iterations), desc="Bradley-Terry", unit="step", disable=not args.run.progress)
    for step in bar:
        rows = (step * args.pairs_per_batch + np.arange(args.pairs_per_batch)) % len(prefs)
        clips = [clip(demos[i], args, rng) for r in rows for i in (prefs.first[r], prefs.second[r])]
        scores = torch.stack([reward(c.to(device)).mean() for c in clips])  # R(tau) of each clip
        p_first = torch.from_numpy(prefs.p_first[rows]).float().to(device)
        loss = bradley_terry_loss(scores[0::2], scores[1::2], p_first)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        images += sum(len(c) for c in clips)
        bar.set_postfix(loss=f"{loss.item():.4f}")
    return method.LearnedReward(
        module=reward.cpu(),
        frame_size=args.frame_size,
        kind="scalar",
        datasets=[DatasetUsed(data.MQME_DATASET, "train")],
        labels=[LabelsUsed.of("preferences", prefs)],
        images=images,
        params={"final_bt_loss": float(loss.item())},
    )


if __name__ == "__main__":
    method.main(Args, learn_reward, file=__file__, paper=PAPER)

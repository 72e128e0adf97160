"""What each reward sees: per-step predicted rewards on a successful and a failed held-out test demo.

One panel per demo: the ground truth (fraction of blocks in the goal) and every method's and
null row's reward of seed 0, each min-max scaled over the two demos together so that shapes
compare (a reward's scale is its own). Under each panel, the demo's frames at the steps where
the learned rewards disagree most (largest spread of their scaled values; null rows excluded).
Rewards are computed by the artefacts only (``load_reward``).

    python scripts/reward_curves.py --out docs/reward_curves.png
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from mqme_bench.data.splits import test_demos
from mqme_bench.metrics import predict_rewards
from mqme_bench.rewards import load_reward

sys.path.insert(0, str(Path(__file__).resolve().parent))
from reward_grid import LEARNED, METHODS, ROOT


def pick_demos(demos):
    """The first demo that ends with 3 blocks in and the first that ends with 0 (in the test split's order)."""
    success = next(e for e in demos if e.final_blocks == 3)
    failure = next(e for e in demos if e.final_blocks == 0 and e.noise > 0)
    return success, failure


def main() -> int:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", type=Path, default=ROOT / "leaderboard" / "results")
    parser.add_argument("--embodiment", default="mediumstick")
    parser.add_argument("--config", default="quick")
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "reward_curves.png")
    parser.add_argument("--strip", type=int, default=5, help="frames in each strip")
    args = parser.parse_args()

    demos = pick_demos(test_demos(args.embodiment, progress=False))
    curves: dict[str, list[np.ndarray]] = {}
    for name in METHODS:
        artefact = args.root / name / args.embodiment / args.config / "seed0" / "reward.onnx"
        if artefact.is_file():
            raw = predict_rewards(load_reward(artefact), demos)
            lo, hi = min(r.min() for r in raw), max(r.max() for r in raw)
            curves[name] = [(r - lo) / (hi - lo) if hi > lo else np.zeros_like(r) for r in raw]
    fig = plt.figure(figsize=(14, 9.5))
    grid = fig.add_gridspec(2, 2, height_ratios=[3, 1], hspace=0.25, wspace=0.12)
    cmap = plt.get_cmap("tab20")
    for col, (episode, title) in enumerate(zip(demos, ("a successful demo (3 blocks in)", "a failed demo (0 in)"))):
        ax = fig.add_subplot(grid[0, col])
        steps = np.arange(1, episode.length + 1)
        ax.plot(steps, episode.rewards, color="black", lw=3, label="ground truth")
        for k, (name, scaled) in enumerate(curves.items()):
            null = name not in LEARNED
            ax.plot(steps, scaled[col], color=cmap(k), lw=0.9 if null else 1.5, ls="--" if null else "-",
                    alpha=0.6 if null else 1.0, label=f"{name} (null)" if null else name)  # fmt: skip
        ax.set_title(f"MediumStick test episode {episode.episode_id}: {title}")
        ax.set_xlabel("step")
        ax.set_ylabel("reward, min-max scaled per method")
        ax.set_ylim(-0.05, 1.05)
        if col == 1:
            ax.legend(loc="center left", bbox_to_anchor=(1.01, 0.5), fontsize=8)
        learned = [c[col] for name, c in curves.items() if name in LEARNED]
        spread = np.std(learned, axis=0) if learned else np.zeros(episode.length)
        picks = np.sort(np.argsort(spread)[-args.strip :])
        frames = episode.frames(96)[picks + 1]  # the post-step frame of each step
        strip = fig.add_subplot(grid[1, col])
        strip.imshow(np.concatenate(list(frames), axis=1))
        strip.set_xticks([96 * i + 48 for i in range(len(picks))], [f"step {p + 1}" for p in picks])
        strip.set_yticks([])
        strip.set_title("where the learned rewards disagree most", fontsize=9)
        for p in picks:
            ax.axvline(p + 1, color="grey", lw=0.5, alpha=0.6)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=110, bbox_inches="tight")
    print(f"wrote {args.out} ({len(curves)} rewards)")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Draw the datasheet figure: sample frames per embodiment and final quality level.

Run: ``python datasets/sample_frames.py mqme-sweep-v0 --out docs/mqme-sweep-v0-samples.png``
(the dataset must be built: ``mqme-bench dataset build mqme-sweep-v0``). Each row is an
embodiment, each column group a final blocks-in-goal level; within a group, the first, middle
and last frame of the first test episode of that level.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from mqme_bench.data import get_card, load


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("dataset_id")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--size", type=int, default=112)
    args = parser.parse_args()
    card = get_card(args.dataset_id)
    episodes = load(card.id, split="test")
    levels = sorted({lv for split in card.per_level.values() for lv in split})
    fig, axes = plt.subplots(len(card.embodiments), 3 * len(levels), figsize=(2.0 * 3 * len(levels), 2.1 * 4))
    for r, emb in enumerate(card.embodiments):
        for c, level in enumerate(levels):
            episode = next(e for e in episodes.where([emb]) if e.final_blocks == level)
            frames = episode.frames(args.size)
            for k, t in enumerate((0, episode.length // 2, episode.length)):
                ax = axes[r, 3 * c + k]
                ax.imshow(frames[t])
                ax.set_xticks([])
                ax.set_yticks([])
                if r == 0:
                    ax.set_title(f"{level} blocks: " * (k == 0) + ("start", "middle", "end")[k], fontsize=9)
                if c == 0 and k == 0:
                    ax.set_ylabel(emb, fontsize=11)
    fig.suptitle(f"{card.id}: first, middle and last frame of one test episode per final quality level")
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=80)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()

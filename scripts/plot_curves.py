"""Plot evaluation curves from results files (validated JSON, never pickles).

Run: ``python scripts/plot_curves.py runs/*/result.json --out docs/curves.png``. One line per
results file: the mean final fraction of blocks in the goal (``eval_score``) against env steps,
labelled ``method (config, seed)``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from mqme_bench.results import read_result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("results", nargs="+", type=Path)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--title", default=None)
    args = parser.parse_args()
    fig, ax = plt.subplots(figsize=(6, 3.6))
    for path in args.results:
        result = read_result(path)
        steps = [p.step for p in result.curve]
        scores = [p.eval_score for p in result.curve]
        ax.plot(steps, scores, marker="o", ms=3, label=f"{result.method} ({result.config['name']}, seed {result.seed})")
    ax.set_xlabel("env steps")
    ax.set_ylabel("eval_score (fraction of blocks in goal)")
    ax.set_ylim(0, 1)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(args.title or f"held-out {result.embodiment}")
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=100)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()

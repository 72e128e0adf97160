"""The uniform-random policy on the protocol's evaluation episodes: the zero of normalised scores.

Writes a results file (method ``random``, one evaluation at step 0) so that scores can be
normalised as ``100 (R - R_random) / (R_gt - R_random)`` (``mqme_bench.metrics.normalized_score``)
from results files alone.

    python algorithms/random_policy.py --embodiment mediumstick --seed 0
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import tyro

from mqme_bench import protocol


@dataclass
class Args:
    seed: int = 0
    """seed of the action generator"""
    config: Literal["paper", "quick"] = "quick"
    """protocol config whose evaluation episodes are played"""
    embodiment: Literal["gripper", "shortstick", "mediumstick", "longstick"] = "mediumstick"
    """the held-out embodiment"""
    out_dir: Path | None = None
    """run folder (default `runs/random__<embodiment>__<config>__seed<seed>`)"""
    overwrite: bool = False
    """replace a finished result in `out_dir`"""


if __name__ == "__main__":
    args = tyro.cli(Args)
    config = protocol.config_for(args.config, args.embodiment)
    out_dir = args.out_dir or Path("runs") / f"random__{args.embodiment}__{config.name}__seed{args.seed}"
    result = protocol.run_random_policy(config, out_dir, args.embodiment, args.seed, overwrite=args.overwrite)
    print(
        f"random policy on {result.embodiment}, {config.eval_episodes} episodes: "
        f"eval_score {result.final.eval_score:.3f}, eval_return {result.final.eval_return:.2f}"
    )

"""Ground-truth-reward SAC on the held-out embodiment: the oracle every learned reward is measured against.

CleanRL-style, one file: ``Args`` (tyro turns each field's docstring into ``--help``), the
seeding block, then one call into the shared protocol (``mqme_bench.protocol.run``), which
trains SAC with the environment's own sparse reward (the fraction of blocks in the goal),
evaluates it every ``eval_every`` steps and writes the results JSON. A learned-reward method
differs only in handing ``run`` a batched ``frames -> rewards`` callable instead of ``None``.

    python algorithms/gt_sac.py --config quick --seed 0
    python algorithms/gt_sac.py --config paper --embodiment longstick --seed 1

Rerun the same command after a crash and it resumes from the last checkpoint.
"""

from __future__ import annotations

import os
import random
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import torch
import tyro

from mqme_bench import protocol
from mqme_bench.results import Result


@dataclass
class Args:
    exp_name: str = os.path.basename(__file__)[: -len(".py")]
    """the method's name, recorded in the results file"""
    seed: int = 0
    """run seed in [0, 1000): network init, exploration, replay sampling and the training layouts"""
    torch_deterministic: bool = True
    """set `torch.backends.cudnn.deterministic`"""
    cuda: bool = True
    """train on CUDA when it is available"""
    torch_threads: int = 1
    """CPU threads for torch: 1 ran the quick config faster than 2 on a 2-core CPU (54 vs 45 steps/s)"""
    config: Literal["paper", "quick"] = "quick"
    """protocol config: `paper` (XIRL's SAC, per-embodiment budget) or `quick` (CPU-sized)"""
    embodiment: Literal["gripper", "shortstick", "mediumstick", "longstick"] = "mediumstick"
    """the held-out embodiment the policy is trained on"""
    out_dir: Path | None = None
    """run folder (default `runs/<exp_name>__<embodiment>__<config>__seed<seed>`): no timestamp, so a rerun resumes"""
    overwrite: bool = False
    """replace a finished result in `out_dir` (and discard its checkpoints)"""
    progress: bool = True
    """show a progress bar with the latest evaluation"""
    capture_video: bool = False
    """write the first evaluation episode of every evaluation to `<out_dir>/videos/*.mp4`"""

    # Overrides of the config's fields (the config is then recorded as `<config>-custom`).
    total_steps: int | None = None
    """training env steps"""
    learning_starts: int | None = None
    """random-action steps before the first update"""
    batch_size: int | None = None
    """transitions per SAC update"""
    hidden_sizes: tuple[int, ...] | None = None
    """hidden layers of the actor and critic MLPs"""
    n_envs: int | None = None
    """training sub-envs stepped together"""
    gradient_steps: int | None = None
    """SAC updates per vector step"""
    eval_every: int | None = None
    """env steps between evaluations"""
    eval_episodes: int | None = None
    """deterministic evaluation episodes"""
    checkpoint_every: int | None = None
    """env steps between checkpoints"""


def main(args: Args) -> Result:
    config = protocol.config_for(
        args.config,
        args.embodiment,
        total_steps=args.total_steps,
        learning_starts=args.learning_starts,
        batch_size=args.batch_size,
        hidden_sizes=args.hidden_sizes,
        n_envs=args.n_envs,
        gradient_steps=args.gradient_steps,
        eval_every=args.eval_every,
        eval_episodes=args.eval_episodes,
        checkpoint_every=args.checkpoint_every,
    )
    run_name = f"{args.exp_name}__{args.embodiment}__{config.name}__seed{args.seed}"
    out_dir = args.out_dir or Path("runs") / run_name

    # TRY NOT TO MODIFY: seeding
    random.seed(args.seed)
    np.random.seed(args.seed)  # noqa: NPY002 - SB3 samples replay minibatches from NumPy's global generator
    torch.manual_seed(args.seed)
    torch.backends.cudnn.deterministic = args.torch_deterministic
    torch.set_num_threads(args.torch_threads)
    device = "cuda" if torch.cuda.is_available() and args.cuda else "cpu"

    return protocol.run(
        args.exp_name,
        None,  # the ground-truth reward
        config=config,
        out_dir=out_dir,
        embodiment=args.embodiment,
        seed=args.seed,
        device=device,
        overwrite=args.overwrite,
        progress=args.progress,
        capture_video=args.capture_video,
    )


if __name__ == "__main__":
    args = tyro.cli(Args)
    result = main(args)
    final = result.final
    print(
        f"{result.method} on {result.embodiment}, config {result.config['name']}, seed {result.seed}: "
        f"eval_score {final.eval_score:.3f}, eval_return {final.eval_return:.1f} after {final.step} steps "
        f"in {result.wall_time_s / 60:.1f} min"
    )

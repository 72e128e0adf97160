"""The uniform-random policy on the protocol's evaluation episodes: the zero of normalised scores.

Writes a results file (method ``random``, one evaluation at step 0) so that scores can be
normalised as ``100 (R - R_random) / (R_gt - R_random)`` (``mqme_bench.metrics.normalized_score``)
from results files alone. It plays the config's evaluation episodes (``--protocol.eval-episodes``,
``--protocol.frame-stack``); the training flags are accepted, so that every method file takes
the same command line, and have no effect.

    python algorithms/random_policy.py --embodiment mediumstick --seed 0
"""

from __future__ import annotations

from dataclasses import dataclass, field

from mqme_bench import method, protocol
from mqme_bench.protocol import ProtocolConfig


@dataclass
class Args:
    run: method.Run = field(default_factory=method.RunArgs)
    """the run: seed (of the action generator), held-out embodiment, config preset, output folder"""
    protocol: ProtocolConfig = protocol.QUICK
    """the config whose evaluation episodes are played (defaults: the `--config` preset for the `--embodiment`)"""


if __name__ == "__main__":
    args = method.parse_args(Args)
    out_dir = method.run_dir(args.run, args.run.exp_name or "random", args.protocol)
    result = protocol.run_random_policy(
        args.protocol, out_dir, args.run.embodiment, args.run.seed, overwrite=args.run.overwrite
    )
    print(
        f"random policy on {result.embodiment}, {args.protocol.eval_episodes} episodes: "
        f"eval_score {result.final.eval_score:.3f}, eval_return {result.final.eval_return:.2f}"
    )

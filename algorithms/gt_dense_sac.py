"""SAC on the environment's dense shaping: the shaped oracle beside the sparse one (``gt_sac``).

X-MAGICAL's SweepToTop defines a dense shaping reward that its environments never use by
default (``MQME-Sweep-<Embodiment>-v0`` with ``dense_reward=True``; the env docstring gives the
formula). This file trains SAC on it, everything else as ``algorithms/gt_sac.py``: the same
protocol, seeds and evaluation, which scores the *sparse* ground truth (``eval_score``, the
fraction of blocks in the goal) as for every method. The row says how much a well-shaped reward
can gain over the sparse one in the protocol's budget: a learned reward that beats ``gt_sac``
shapes; one that beats ``gt_dense_sac`` shapes better than the task's own designer did.

    python algorithms/gt_dense_sac.py --config quick --seed 0
    mqme-bench sweep --methods gt_dense_sac --seeds 0-4 --holdout mediumstick
"""

from __future__ import annotations

from dataclasses import dataclass, field

from mqme_bench import method, protocol
from mqme_bench.protocol import ProtocolConfig


@dataclass
class Args:
    run: method.Run = field(default_factory=method.RunArgs)
    """the run: seed, held-out embodiment, config preset, device, output folder"""
    protocol: ProtocolConfig = protocol.QUICK
    """SAC and evaluation settings (defaults: the `--config` preset for the `--embodiment`)"""


if __name__ == "__main__":
    method.main(Args, None, file=__file__, ground_truth="dense")

"""Ground-truth-reward SAC on the held-out embodiment: the oracle every learned reward is measured against.

CleanRL-style, one file: ``Args`` (tyro turns each field's docstring into ``--help``), then one
call into the shared protocol (``mqme_bench.protocol.run`` through ``mqme_bench.method``), which
trains SAC with the environment's own sparse reward (the fraction of blocks in the goal),
evaluates it every ``eval_every`` steps and writes the results JSON. A learned-reward method
differs only in handing the protocol a reward learned from the training embodiments.

    python algorithms/gt_sac.py --config quick --seed 0
    python algorithms/gt_sac.py --config paper --embodiment longstick --seed 1
    python algorithms/gt_sac.py --protocol.learning-rate 1e-4 --protocol.total-steps 20000

Every field of the protocol config is a `--protocol.*` flag; a run that overrides any records
its config as `<config>-custom`. Rerun the same command after a crash and it resumes from the
last checkpoint.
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
    method.main(Args, None, file=__file__)

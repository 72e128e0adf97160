"""The key of one run, ``(method, held-out embodiment, config, seed)``, and the three folders it names.

A run of the benchmark is one method trained with one held-out embodiment at one config and one
seed. The same key names its folder in three trees, each laid out for the program that reads it:

===============  ==================================================  ======================================
tree             folder of one run                                   read by
===============  ==================================================  ======================================
run folders      ``runs/<method>__<embodiment>__<config>__seed<k>/``  the method file (both stages, resume)
submissions      ``<submissions>/<method>__<embodiment>__<config>/``  ``mqme-bench leaderboard validate``:
                 ``seed<k>/``                                        one folder (one manifest) per method
reward grid      ``<results>/<method>/<embodiment>/<config>/``        the reward tables (Table 1, stress
                 ``seed<k>/``                                        columns, the per-held-out table)
===============  ==================================================  ======================================

``config`` is the name the results carry: a preset (``quick``), or ``<preset>-custom`` for a run
whose ``--protocol.*`` flags changed SAC. Every module that makes or reads these folders asks this
one for their names.

    >>> key = RunKey("xrlhf", "mediumstick", "quick", 0)
    >>> key.run_dir()
    PosixPath('runs/xrlhf__mediumstick__quick__seed0')
    >>> key.submission_dir("leaderboard/submissions")
    PosixPath('leaderboard/submissions/xrlhf__mediumstick__quick/seed0')
    >>> key.results_dir("leaderboard/results")
    PosixPath('leaderboard/results/xrlhf/mediumstick/quick/seed0')
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Final

RUNS_DIR: Final = Path("runs")
"""Where a method file keeps its run folders, relative to where it runs."""


@dataclass(frozen=True)
class RunKey:
    """One run: ``method`` (the name its results carry), held-out ``embodiment``, ``config`` name, ``seed``."""

    method: str
    embodiment: str
    config: str
    seed: int

    @property
    def name(self) -> str:
        """``<method>__<embodiment>__<config>__seed<k>``: the run folder's name, and the run's name in W&B."""
        return f"{self.submission_name}__seed{self.seed}"

    @property
    def submission_name(self) -> str:
        """``<method>__<embodiment>__<config>``: the folder of the submission that holds this run's seed."""
        return f"{self.method}__{self.embodiment}__{self.config}"

    def run_dir(self, runs: str | os.PathLike = RUNS_DIR) -> Path:
        """The run folder under ``runs``: both stages' files (reward, checkpoints, ``result.json``)."""
        return Path(runs) / self.name

    def submission_dir(self, submissions: str | os.PathLike) -> Path:
        """This seed's folder in its submission under ``submissions`` (``result.json``, ``reward.onnx``)."""
        return Path(submissions) / self.submission_name / f"seed{self.seed}"

    def results_dir(self, results: str | os.PathLike) -> Path:
        """This seed's folder in the reward grid under ``results`` (``reward.json``, ``reward.onnx``, stress)."""
        return Path(results) / self.method / self.embodiment / self.config / f"seed{self.seed}"

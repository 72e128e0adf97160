"""The leaderboard's rows: each submission aggregated over its seeds (``Row``), grouped and ranked (``Group``).

``load_rows`` validates every folder under the submissions root: a folder with fewer than
``SEEDS`` seeds is work in progress (validated as far as it goes, listed, never ranked); any
other problem raises the validation's ``SubmissionError``. ``group_rows`` groups the rows by
protocol config and held-out embodiment (``FIRST_HELD_OUT`` leads each config), ranks each group
by mean final score and takes its reference scores, the complete ``random`` and ``gt_sac`` rows'
mean final scores: the 0 and 100 of the normalised score (``Group.normalized``).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Final

import numpy as np

from mqme_bench.envs.embodiments import EMBODIMENTS
from mqme_bench.leaderboard.submission import (
    REFERENCE_METHOD_FILES,
    SEED_DIR,
    SEEDS,
    SUBMISSIONS_DIR,
    Submission,
    discover,
    validate,
)
from mqme_bench.metrics import normalized_score
from mqme_bench.results import Result

REFERENCE_METHODS: Final = tuple(sorted(REFERENCE_METHOD_FILES))
FIRST_HELD_OUT: Final = "mediumstick"
"""The paper's held-out embodiment (the method files' default ``--embodiment``): its group leads each config."""


@dataclass(frozen=True)
class Row:
    """One submission aggregated over its seeds."""

    submission: Submission
    complete: bool

    @property
    def method(self) -> str:
        return self.submission.method

    @property
    def results(self) -> list[Result]:
        return [self.submission.results[s] for s in sorted(self.submission.results)]

    @property
    def seeds(self) -> list[int]:
        return sorted(self.submission.results)

    @property
    def config(self) -> str:
        return str(self.submission.first.config["name"])

    @property
    def embodiment(self) -> str:
        return self.submission.first.embodiment

    @property
    def finals(self) -> np.ndarray:
        return np.array([r.final.eval_score for r in self.results if r.final is not None])

    def metric(self, name: str) -> np.ndarray | None:
        values = [getattr(r.reward_metrics, name) for r in self.results if r.reward_metrics is not None]
        values = [v for v in values if v is not None]
        return np.array(values) if values else None

    @property
    def labels(self) -> str:
        first = self.submission.first
        kinds = [f"{lab.count:,} {lab.type.replace('_', ' ')}" for lab in first.labels if lab.count > 0]
        return " + ".join(kinds) if kinds else "none"

    @property
    def reward_minutes(self) -> float | None:
        values = [r.reward.learning_wall_time_s for r in self.results if r.reward.learning_wall_time_s is not None]
        return float(np.mean(values)) / 60 if values else None

    @property
    def rl_minutes(self) -> float:
        return float(np.mean([r.wall_time_s for r in self.results])) / 60


@dataclass(frozen=True)
class Group:
    """The rows of one protocol config and held-out embodiment, ranked, with their reference scores."""

    config: str
    embodiment: str
    rows: list[Row]
    random: float | None
    oracle: float | None

    @property
    def key(self) -> str:
        return f"{self.config}__{self.embodiment}"

    @property
    def ranked(self) -> list[Row]:
        return [r for r in self.rows if r.complete]

    @property
    def in_progress(self) -> list[Row]:
        return [r for r in self.rows if not r.complete]

    def normalized(self, row: Row) -> float | None:
        """The row's mean final score on the normalised scale; None without both (distinct) references."""
        return self.normalized_value(float(np.mean(row.finals)))

    def normalized_value(self, final: float) -> float | None:
        """A final ``eval_score`` on the normalised scale; None without both (distinct) references."""
        if self.random is None or self.oracle is None or self.random == self.oracle:
            return None
        return normalized_score(final, self.random, self.oracle)


def load_rows(root: str | os.PathLike = SUBMISSIONS_DIR, rescore: bool = False) -> list[Row]:
    """Every submission under ``root`` as a row; ``SubmissionError`` for any invalid one (incomplete ones pass)."""
    rows = []
    for folder in discover(root):
        n = sum(1 for p in folder.iterdir() if p.is_dir() and SEED_DIR.match(p.name))
        complete = not 0 < n < SEEDS  # 1 to 4 seed folders: work in progress, validated as far as it goes
        rows.append(Row(validate(folder, rescore=rescore, seeds=SEEDS if complete else n), complete=complete))
    return rows


def group_rows(rows: Sequence[Row]) -> list[Group]:
    """Rows by (config, held-out embodiment), each group ranked by mean final score (best first).

    Groups are in config order, ``FIRST_HELD_OUT`` first within a config, then the others in ``EMBODIMENTS``
    order (Gripper, ShortStick, LongStick: the columns of the aggregate's tables).
    """
    order = list(EMBODIMENTS)
    keys = sorted({(r.config, r.embodiment) for r in rows},
                  key=lambda k: (k[0], k[1] != FIRST_HELD_OUT, order.index(k[1])))  # fmt: skip
    groups = []
    for config, emb in keys:
        members = [r for r in rows if (r.config, r.embodiment) == (config, emb)]
        members.sort(key=lambda r: (-float(np.mean(r.finals)), r.method))
        ref = {r.method: float(np.mean(r.finals)) for r in members if r.complete and r.method in REFERENCE_METHODS}
        groups.append(Group(config, emb, members, ref.get("random"), ref.get("gt_sac")))
    return groups

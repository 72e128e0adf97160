"""What the committed runs cost and what the all-embodiment grid still needs, as one Markdown paragraph.

Sums the wall times the results files record, one thread per run:

* SAC: ``rl_wall_time_s`` of every run in ``leaderboard/scores.csv`` (the submissions);
* reward learning: ``reward.learning_wall_time_s`` of every reward stage committed under
  ``leaderboard/results/`` (the reward-quality grid), ``leaderboard/ablation/`` and
  ``leaderboard/label-study/``.

The grid runs two cells at a time on the two cores, so its wall time is about half the sum.
What is still missing is counted against the grid ``scripts/all_embodiments.sh`` runs (``GRID``)
and costed at the mean time per run so far. ``scripts/reward_table.py --readme README.md``
writes the paragraph between ``<!-- grid-cost:start -->`` and ``<!-- grid-cost:end -->``.

    python scripts/grid_cost.py
"""

from __future__ import annotations

import csv
import statistics
import sys
from pathlib import Path
from typing import Final

from mqme_bench.envs.embodiments import EMBODIMENTS
from mqme_bench.results import read_result

ROOT: Final = Path(__file__).resolve().parent.parent
SEEDS: Final = 5
ALL_HELD_OUT: Final = ("xirl", "xirl_mixed", "goal_classifier", "xrlhf", "xprefs", "xtriplets", "xirl_buckets",
                       "xrlhf_robust", "gt_sac", "random")  # fmt: skip
"""The RL rows of every held-out embodiment (the aggregate's)."""
MEDIUMSTICK_ONLY: Final = ("gt_dense_sac", "xrlhf_1k", "xrlhf_robust_no_restyle")
"""The RL rows of held-out MediumStick alone."""
REWARD_STAGES: Final = {"results": 12 * len(EMBODIMENTS) * SEEDS - 2 * (SEEDS - 1), "ablation": 5 * SEEDS,
                        "label-study": 13 * SEEDS}  # fmt: skip
"""Reward stages per folder: 8 learned rewards and 4 null rows on every held-out embodiment, 5 seeds each,
but the two seedless null rows (``pixel_distance``, ``nearest_goal``) once on held-out MediumStick, as
its grid ran them; 5 ablation variants; 8 label budgets and 5 teachers (the 5,000-pair oracle cells
are the reward grid's)."""
GRID: Final = {"rl": (len(ALL_HELD_OUT) * len(EMBODIMENTS) + len(MEDIUMSTICK_ONLY)) * SEEDS,
               "reward": sum(REWARD_STAGES.values())}  # fmt: skip
"""Runs of the whole grid: SAC runs, reward stages."""


def _rl_seconds(scores_csv: Path) -> tuple[list[float], list[float]]:
    """The wall times of the SAC runs, and of the random policy's runs (seconds each: no training)."""
    with scores_csv.open(newline="") as f:
        rows = [r for r in csv.DictReader(f) if r["config"] == "quick"]
    sac = [float(r["rl_wall_time_s"]) for r in rows if r["method"] != "random"]
    return sac, [float(r["rl_wall_time_s"]) for r in rows if r["method"] == "random"]


def _reward_seconds(leaderboard: Path) -> list[float]:
    out = []
    for folder in REWARD_STAGES:
        for path in sorted((leaderboard / folder).glob("**/seed*/reward.json")):
            result = read_result(path)
            quick = result.config.get("name") == "quick"  # label-study folders do not name their config
            if quick and result.status == "finished" and result.reward.learning_wall_time_s is not None:
                out.append(result.reward.learning_wall_time_s)
    return out


def _mean_minutes(seconds: list[float]) -> float:
    return statistics.mean(seconds) / 60 if seconds else 0.0


def paragraph(leaderboard: Path) -> str:
    """The cost so far and the estimate of what is left, from the files under ``leaderboard``."""
    (rl, random), reward = _rl_seconds(leaderboard / "scores.csv"), _reward_seconds(leaderboard)
    hours = (sum(rl) + sum(random) + sum(reward)) / 3600
    text = (
        f"The committed runs took {sum(rl) / 3600:.1f} core-hours of SAC ({len(rl)} runs, "
        f"{_mean_minutes(rl):.1f} min each on average) and {sum(reward) / 3600:.1f} core-hours of reward "
        f"learning ({len(reward)} reward stages, {_mean_minutes(reward):.1f} min each), one thread a run: "
        f"about {hours / 2:.1f} hours of wall time at two runs at a time on the 2-core CPU."
    )
    left_rl, left_reward = max(GRID["rl"] - len(rl) - len(random), 0), max(GRID["reward"] - len(reward), 0)
    if left_rl or left_reward:
        estimate = (left_rl * _mean_minutes(rl) + left_reward * _mean_minutes(reward)) / 60 / 2
        text += (
            f" The all-embodiment grid still needs {_count(left_rl, 'SAC run')} and "
            f"{_count(left_reward, 'reward stage')}: about {estimate:.1f} more hours at the same rates."
        )
    else:
        text += (
            f" The all-embodiment grid is complete: its {GRID['rl']} runs (the random policy's among them) and "
            f"{GRID['reward']} reward stages are committed."
        )
    return text + "\n"


def _count(n: int, noun: str) -> str:
    return f"{n} {noun}" + ("" if n == 1 else "s")


def main() -> int:
    print(paragraph(ROOT / "leaderboard"), end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())

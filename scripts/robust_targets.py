"""The targets ``algorithms/xrlhf_robust.py`` was built to meet, each beside what it measures, as Markdown.

Held-out MediumStick, quick config, seeds 0-4, scored by the benchmark's own files:

* the reward (``leaderboard/results/xrlhf_robust/mediumstick/quick/seed<k>/``): Kendall's tau
  on the clean, recoloured and near-miss test demos (``reward.json``, ``stress.json``) and the
  reward-learning wall time per seed, judged on the fastest seed: other processes on a shared
  machine only add time, so the minimum is the measure of the method (as benchmarks take it); beside
  it, the range over the same file's cells holding out the other three embodiments (the grid ran
  those two at a time, one per core);
* the policy (``leaderboard/scores.csv``, built from the submissions): the normalised final
  score, with a 95 % bootstrap interval of its mean over seeds (``stats.bootstrap_ci``), and
  the normalised sample efficiency (the mean of a run's evaluation curve);
* the aggregate: whether the method ranks first by IQM over all four held-out embodiments.

Beside the file's defaults, the same targets for its strongest ablation, ``--restyle 0`` (no appearance
randomisation): its reward cells are the ablation's (``leaderboard/ablation/no-restyle/...``), its RL row
``xrlhf_robust_no_restyle``; it is a MediumStick row only, so it has no aggregate.

A target whose seeds are not all in says "not yet". ``scripts/reward_table.py --readme README.md``
writes the table between ``<!-- robust-targets:start -->`` and ``<!-- robust-targets:end -->``.

    python scripts/robust_targets.py
"""

from __future__ import annotations

import csv
import json
import statistics
import sys
from collections import defaultdict
from pathlib import Path
from typing import Final

import numpy as np

from mqme_bench.leaderboard import stats
from mqme_bench.results import read_result
from mqme_bench.run_key import RunKey

ROOT: Final = Path(__file__).resolve().parent.parent
METHOD: Final = "xrlhf_robust"
ABLATION: Final = ("no-restyle", "xrlhf_robust_no_restyle")  # (the ablation's variant, its RL row)
HELD_OUT: Final = "mediumstick"
OTHER_HELD_OUT: Final = ("gripper", "shortstick", "longstick")
CONFIG: Final = "quick"
SEEDS: Final = range(5)
RUNS_IN_AGGREGATE: Final = 20  # 4 held-out embodiments x 5 seeds


def _reward_numbers(results: Path, method: str, held_out: str = HELD_OUT) -> dict[str, list[float]]:
    """Each reward number of ``method``'s cells holding out ``held_out`` under ``results``, over the seeds
    whose reward and stress metrics are both in."""
    out: dict[str, list[float]] = defaultdict(list)
    for seed in SEEDS:
        cell = RunKey(method, held_out, CONFIG, seed).results_dir(results)
        if not ((cell / "reward.json").is_file() and (cell / "stress.json").is_file()):
            continue
        result = read_result(cell / "reward.json")
        if result.status != "finished" or result.reward_metrics is None:
            continue
        stress = json.loads((cell / "stress.json").read_text())["metrics"]
        out["clean"].append(result.reward_metrics.kendall_tau)
        out["recoloured"].append(stress["recoloured_test"]["kendall_tau"])
        out["near-miss"].append(stress["nearmiss_test"]["kendall_tau"])
        out["minutes"].append((result.reward.learning_wall_time_s or float("nan")) / 60)
    return out


def _scores(scores_csv: Path) -> list[dict[str, str]]:
    with scores_csv.open(newline="") as f:
        return [row for row in csv.DictReader(f) if row["config"] == CONFIG]


def _mean_sd(xs: list[float], digits: int = 3) -> str:
    if len(xs) > 1:
        return f"{statistics.mean(xs):.{digits}f} ± {statistics.stdev(xs):.{digits}f}"
    return f"{xs[0]:.{digits}f}"


def _verdict(values: list[float], met: bool) -> str:
    if len(values) < len(SEEDS):
        return f"not yet ({len(values)} of {len(SEEDS)} seeds)"
    return "yes" if met else "no"


def table(results: Path, scores_csv: Path, ablation: Path) -> str:
    """The Markdown table: one row per target, what the file's defaults and its ``--restyle 0`` ablation
    measured and whether each meets it; ``ablation`` holds the ablation's reward cells."""
    rows = _scores(scores_csv)
    variant, variant_row = ABLATION
    columns = [_measured(_reward_numbers(results, METHOD), rows, METHOD),
               _measured(_reward_numbers(ablation, variant), rows, variant_row)]  # fmt: skip
    columns[0][MINUTES_ROW] = _with_other_embodiments(columns[0][MINUTES_ROW], results)
    columns[0].append(_aggregate(rows))
    columns[1].append(("MediumStick only", "–"))
    lines = [f"| target | defaults (`{METHOD}`) | met | `--restyle 0` (`{variant_row}`) | met |",
             "|---|---|---|---|---|"]  # fmt: skip
    for target, *cells in zip(TARGETS, *columns, strict=True):
        lines.append(f"| {target} | " + " | ".join(" | ".join(cell) for cell in cells) + " |")
    return "\n".join(lines) + "\n"


TARGETS: Final = (
    "Kendall's tau on the clean test demos >= 0.93",
    "recoloured tau >= 0.85",
    "near-miss tau >= 0.88",
    "reward learning <= 5 min per seed (the fastest seed)",
    "RL: normalised final score >= 130, the 95 % interval's lower end above 100",
    "RL: normalised sample efficiency >= 200",
    "ranks first by IQM over all four held-out embodiments",
)


MINUTES_ROW: Final = TARGETS.index("reward learning <= 5 min per seed (the fastest seed)")


def _with_other_embodiments(cell: tuple[str, str], results: Path) -> tuple[str, str]:
    """The reward-time cell with the range of the method's cells on the other held-out embodiments beside it."""
    minutes = [m for emb in OTHER_HELD_OUT for m in _reward_numbers(results, METHOD, emb)["minutes"]]
    if not minutes:
        return cell
    measured, met = cell
    others = f"holding out the other embodiments {min(minutes):.1f}-{max(minutes):.1f} min ({len(minutes)} seeds)"
    return f"{measured}; {others}", met


def _measured(reward: dict[str, list[float]], rows: list[dict[str, str]], rl_method: str) -> list[tuple[str, str]]:
    """(measured, met) for every target of ``TARGETS`` but the aggregate: the reward numbers, then the RL row
    ``rl_method``'s on ``HELD_OUT``."""
    out = []
    for key, bound in (("clean", 0.93), ("recoloured", 0.85), ("near-miss", 0.88)):
        xs = reward[key]
        measured = f"{_mean_sd(xs)} ({len(xs)} seeds)" if xs else "–"
        out.append((measured, _verdict(xs, bool(xs) and statistics.mean(xs) >= bound)))
    minutes = reward["minutes"]
    if minutes:
        measured = (f"fastest {min(minutes):.1f} min, median {statistics.median(minutes):.1f}, slowest "
                    f"{max(minutes):.1f} ({len(minutes)} seeds)")  # fmt: skip
        out.append((measured, _verdict(minutes, min(minutes) <= 5.0)))
    else:
        out.append(("–", "not yet"))
    mine = [r for r in rows if r["method"] == rl_method and r["embodiment"] == HELD_OUT and r["normalised_final"]]
    final = [float(r["normalised_final"]) for r in mine]
    efficiency = [float(r["normalised_efficiency"]) for r in mine]
    if final:
        lo, hi = stats.bootstrap_ci(np.array(final), stats.mean)
        measured = f"{statistics.mean(final):.1f} [{lo:.1f}, {hi:.1f}] ({len(final)} seeds)"
        out.append((measured, _verdict(final, statistics.mean(final) >= 130 and lo > 100)))
    else:
        out.append(("–", "not yet"))
    measured = f"{_mean_sd(efficiency, 1)} ({len(efficiency)} seeds)" if efficiency else "–"
    out.append((measured, _verdict(efficiency, bool(efficiency) and statistics.mean(efficiency) >= 200)))
    return out


def _aggregate(rows: list[dict[str, str]]) -> tuple[str, str]:
    """The measured and met cells of the aggregate: the method's rank by IQM among methods with every run in."""
    runs: dict[str, list[float]] = defaultdict(list)
    for r in rows:
        if r["normalised_final"]:
            runs[r["method"]].append(float(r["normalised_final"]))
    have = len(runs.get(METHOD, []))
    if have < RUNS_IN_AGGREGATE:
        return f"{have} of {RUNS_IN_AGGREGATE} runs in", f"not yet ({have} of {RUNS_IN_AGGREGATE} runs)"
    iqms = {m: stats.iqm(np.array(xs)) for m, xs in runs.items() if len(xs) == RUNS_IN_AGGREGATE}
    order = sorted(iqms, key=lambda m: -iqms[m])
    rank = order.index(METHOD) + 1
    return f"rank {rank} of {len(order)}, IQM {iqms[METHOD]:.1f}", "yes" if rank == 1 else "no"


def main() -> int:
    leaderboard = ROOT / "leaderboard"
    print(table(leaderboard / "results", leaderboard / "scores.csv", leaderboard / "ablation"), end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())

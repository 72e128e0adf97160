"""The ablation of ``algorithms/xrlhf_robust.py``: each ingredient on and off, scored like Table 1.

Every variant is the method file with one flag changed from its defaults, trained on held-out
MediumStick (quick config), seeds 0-4, and scored on the 400 held-out test demos (``reward.json``)
and on the stress sets (``stress.json``: recoloured, near-miss, the training embodiments' test
demos; ``scripts/stress_metrics.py``). Cells are written to
``<root>/<variant>/mediumstick/quick/seed<k>/`` and committed one by one with ``--commit``.
The ``defaults`` variant is the reward-quality grid's own cell
(``leaderboard/results/xrlhf_robust/mediumstick/quick/``), not rerun. The final file and the
strongest ablation (``no-restyle``: the best clean tau) also have RL rows on the leaderboard
(``RL_ROWS``), whose normalised scores the table shows beside the taus.

    python scripts/ablation.py --jobs 2 --commit
    python scripts/ablation.py --table        # the Markdown table (docs/methods.md) from the cells there are
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Final

import numpy as np

from mqme_bench.run_key import RunKey

sys.path.insert(0, str(Path(__file__).resolve().parent))
from reward_grid import ROOT, command, commit, finished, repository
from stress_metrics import stress, write_json

METHOD: Final = "xrlhf_robust"
HELD_OUT: Final = "mediumstick"
VARIANTS: Final[dict[str, tuple[str, ...]]] = {  # variant -> the flags that differ from the file's defaults
    "defaults": (),
    "no-restyle": ("--restyle", "0"),  # X-RLHF with the longer schedule and the scaled reward
    "restyle-0.5": ("--restyle", "0.5"),
    "random-shapes": ("--random-shapes",),
    "consistency-0.1": ("--consistency", "0.1"),
    "temporal-0.5": ("--temporal", "0.5"),
    "grey": ("--grey",),
}
"""Each ingredient on or off, one at a time (``--scale`` changes no tau: it is an RL-only choice)."""
RL_ROWS: Final = {"defaults": METHOD, "no-restyle": "xrlhf_robust_no_restyle"}
"""The variants with an RL row on the leaderboard (``mqme_bench.method_specs.METHODS``), by its name there."""
GRID: Final = ROOT / "leaderboard" / "results"
COLUMNS: Final = ("clean", "recoloured_test", "nearmiss_test")


def cell(root: Path, variant: str, seed: int) -> Path:
    if variant == "defaults":
        return RunKey(METHOD, HELD_OUT, "quick", seed).results_dir(GRID)
    return RunKey(variant, HELD_OUT, "quick", seed).results_dir(root)  # the variant in the method's place


def run(root: Path, jobs: int, do_commit: bool, variants: list[str]) -> None:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "NUMBA_NUM_THREADS": "1"}
    repo = repository(root) if do_commit else None

    def one(job: tuple[str, int]) -> str:
        variant, seed = job
        out = cell(root, variant, seed)
        started = time.perf_counter()
        if not finished(out):
            argv = [sys.executable, *command(METHOD, seed, HELD_OUT, "quick", out)[1:], *VARIANTS[variant],
                    "--torch-threads", "1"]  # fmt: skip
            done = subprocess.run(argv, cwd=ROOT, env=env, capture_output=True, text=True)
            if done.returncode != 0:
                return f"{variant} seed {seed}: FAILED\n{done.stderr[-2000:]}"
            if repo is not None:
                message = f"Ablation of {METHOD}: {variant} seed {seed} (quick, held-out {HELD_OUT})"
                commit(repo, [out / "reward.json", out / "reward.onnx"], message)
        if not (out / "stress.json").is_file():
            write_json(out / "stress.json", stress(out / "reward.onnx", HELD_OUT))
            if repo is not None:
                commit(repo, [out / "stress.json"], f"Stress metrics: {METHOD} {variant} seed {seed} (quick)")
        return f"{variant} seed {seed}: {time.perf_counter() - started:.0f} s"

    with ThreadPoolExecutor(jobs) as pool:
        for line in pool.map(one, [(v, s) for s in range(5) for v in variants]):
            print(line, flush=True)


def scores(root: Path, variant: str) -> dict[str, list[float]]:
    """Each column's tau over the variant's finished seeds (a seed counts once both files are there)."""
    from mqme_bench.results import read_result

    out: dict[str, list[float]] = {c: [] for c in COLUMNS}
    for seed in range(5):
        path = cell(root, variant, seed)
        if not (finished(path) and (path / "stress.json").is_file()):
            continue
        metrics = json.loads((path / "stress.json").read_text())["metrics"]
        out["clean"].append(read_result(path / "reward.json").reward_metrics.kendall_tau)
        for column in COLUMNS[1:]:
            out[column].append(metrics[column]["kendall_tau"])
    return out


def rl_scores(scores_csv: Path, method: str) -> tuple[list[float], list[float]]:
    """The normalised final scores and sample efficiencies of ``method``'s held-out MediumStick runs (quick config)."""
    if not scores_csv.is_file():
        return [], []
    with scores_csv.open(newline="") as f:
        mine = (method, HELD_OUT, "quick")
        rows = [r for r in csv.DictReader(f) if (r["method"], r["embodiment"], r["config"]) == mine]
    rows = [r for r in rows if r["normalised_final"]]
    return [float(r["normalised_final"]) for r in rows], [float(r["normalised_efficiency"]) for r in rows]


def table(root: Path) -> str:
    """Markdown: one row per variant, mean ± sd of each tau column and the seeds counted; for the variants with an
    RL row (``RL_ROWS``), its normalised final score and sample efficiency (``scores.csv`` beside ``root``)."""
    lines = ["| variant | flags | clean tau | recoloured tau | near-miss tau | seeds | RL final (normalised) "
             "| RL sample efficiency | RL seeds |", "|---|---|---|---|---|---|---|---|---|"]  # fmt: skip

    def fmt(xs: list[float], digits: int = 3) -> str:
        if not xs:
            return "–"
        return f"{np.mean(xs):.{digits}f} ± {np.std(xs, ddof=1):.{digits}f}" if len(xs) > 1 else f"{xs[0]:.{digits}f}"

    for variant, flags in VARIANTS.items():
        values = scores(root, variant)
        n = len(values["clean"])
        if n == 0:
            continue
        final, efficiency = rl_scores(root.parent / "scores.csv", RL_ROWS[variant]) if variant in RL_ROWS else ([], [])
        shown = " ".join(flags) or "(the file's defaults)"
        taus = " | ".join(fmt(values[c]) for c in COLUMNS)
        lines.append(
            f"| {variant} | `{shown}` | {taus} | {n} | {fmt(final, 1)} | {fmt(efficiency, 1)} | {len(final)} |"
        )
    return "\n".join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", type=Path, default=ROOT / "leaderboard" / "ablation")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--variants", default=",".join(VARIANTS), help="comma-separated, from " + ", ".join(VARIANTS))
    parser.add_argument("--commit", action="store_true", help="commit each finished cell in the root's repository")
    parser.add_argument("--table", action="store_true", help="print the Markdown table of the cells there are")
    args = parser.parse_args()
    if args.table:
        print(table(args.root))
        return 0
    variants = args.variants.split(",")
    unknown = sorted(set(variants) - set(VARIANTS))
    if unknown:
        parser.error(f"unknown variants {unknown}; choose from {', '.join(VARIANTS)}")
    run(args.root, args.jobs, args.commit, variants)
    return 0


if __name__ == "__main__":
    sys.exit(main())

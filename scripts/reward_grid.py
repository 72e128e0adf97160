"""Run the reward stage of methods over seeds (the reward-quality table), resuming from what is on disk.

Each (method, seed) writes ``<root>/<method>/<embodiment>/<config>/seed<k>/{reward.json,reward.onnx}``;
a cell whose ``reward.json`` is finished is skipped, so a rerun continues the grid. ``--jobs``
runs go at once, each with one thread. With ``--commit`` every finished cell is committed on its
own (``git commit --only`` its two files), so an interrupted grid loses at most the running cells.

    python scripts/reward_grid.py --seeds 0-4 --jobs 2 --commit
    python scripts/reward_grid.py --methods xrlhf,xirl_buckets --seeds 0
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from mqme_bench import grid
from mqme_bench.results import ResultsError, read_result
from mqme_bench.run_key import RunKey

ROOT = Path(__file__).resolve().parent.parent
LEARNED = tuple(grid.learned_methods(ROOT))
"""The learned rewards: the shipped methods and every method file of one's own in ``algorithms/``."""
METHODS = {m: (grid.method_spec(m).file, list(grid.method_spec(m).args)) for m in (*LEARNED, *grid.NULL_ROWS)}
"""Each row's method file and arguments, from the sweep's registry (``mqme_bench.grid.METHODS``)."""


def seeds(text: str) -> list[int]:
    """``"0-4"`` -> [0, 1, 2, 3, 4]; ``"0,3"`` -> [0, 3]."""
    out: list[int] = []
    for part in text.split(","):
        lo, _, hi = part.partition("-")
        out += list(range(int(lo), int(hi or lo) + 1))
    return out


def command(method: str, seed: int, embodiment: str, config: str, out: Path) -> list[str]:
    """The command line that produces one cell (what the README's table shows)."""
    script, extra = METHODS[method]
    return [
        "python", f"algorithms/{script}", *extra, "--stage", "reward", "--config", config,
        "--embodiment", embodiment, "--seed", str(seed), "--out-dir", str(out), "--no-progress",
    ]  # fmt: skip


def finished(out: Path) -> bool:
    try:
        return read_result(out / "reward.json").status == "finished" and (out / "reward.onnx").is_file()
    except (OSError, ResultsError):
        return False


def repository(root: Path) -> Path:
    """The top of the git repository that holds the results folder ``root`` (created if missing)."""
    root.mkdir(parents=True, exist_ok=True)
    top = subprocess.run(["git", "-C", str(root), "rev-parse", "--show-toplevel"], capture_output=True, text=True)
    if top.returncode != 0:
        raise SystemExit(f"{root} is not inside a git repository: --commit needs one")
    return Path(top.stdout.strip())


commit = grid.commit_paths
"""Commit only the given paths in a checkout (``mqme_bench.grid.commit_paths``): each finished cell on its own."""


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--methods", default=",".join(METHODS), help="comma-separated method and null-row names")
    parser.add_argument("--seeds", default="0-4", help="e.g. 0-4 or 0,2")
    parser.add_argument("--embodiment", default="mediumstick")
    parser.add_argument("--config", default="quick")
    parser.add_argument("--root", type=Path, default=ROOT / "leaderboard" / "results")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--commit", action="store_true", help="commit each finished cell in the root's repository")
    args = parser.parse_args()
    cells = [(m, s) for s in seeds(args.seeds) for m in args.methods.split(",")]
    unknown = sorted({m for m, _ in cells} - set(METHODS))
    if unknown:
        parser.error(f"unknown methods {unknown}; choose from {sorted(METHODS)}")
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "NUMBA_NUM_THREADS": "1"}
    repo = repository(args.root) if args.commit else None

    def one(cell: tuple[str, int]) -> str:
        method, seed = cell
        out = RunKey(method, args.embodiment, args.config, seed).results_dir(args.root)
        if finished(out):
            return f"{method} seed {seed}: already done"
        started = time.perf_counter()
        argv = [sys.executable, *command(method, seed, args.embodiment, args.config, out)[1:]]  # this interpreter
        done = subprocess.run(argv, cwd=ROOT, env=env, capture_output=True, text=True)
        if done.returncode != 0:
            return f"{method} seed {seed}: FAILED\n{done.stderr[-2000:]}"
        if args.commit:
            message = f"Reward-quality grid: {method} seed {seed} ({args.config}, held-out {args.embodiment})"
            commit(repo, [out / "reward.json", out / "reward.onnx"], message)
        return f"{method} seed {seed}: {time.perf_counter() - started:.0f} s: {done.stdout.strip().splitlines()[0]}"

    with ThreadPoolExecutor(args.jobs) as pool:
        for line in pool.map(one, cells):
            print(line, flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Label budget and teacher noise: how a preference reward's quality depends on how many labels, and whose.

Two reward-only studies on held-out MediumStick (quick config), each cell a reward stage scored
on the 400 held-out test demos, written to ``<root>/<study>/<method>/<setting>/seed<k>/``
(``reward.json``, ``reward.onnx``) and committed on its own with ``--commit``:

* ``budget``: ``xrlhf`` and ``xprefs`` at 250, 500, 1,000, 2,500 and 5,000 preference pairs
  (``--n-pairs``), seeds 0-4. The 5,000-pair cells are the reward-quality grid's own
  (``leaderboard/results/<method>/mediumstick/quick/``: the same command), not rerun.
* ``teacher``: ``xrlhf`` at 5,000 pairs labelled by B-Pref's synthetic teachers
  (``mqme_bench.data.Teacher``): the oracle (the grid's cells), stochastic (Boltzmann, ``beta``
  1 and 10), a 10 % mistake rate, myopic (``gamma`` 0.9) and equal-margin ties (0.05), seeds
  0-4. The teacher scores a demo by its mean ground-truth reward per step, so ``beta`` acts on
  that mean (in [0, 1]): ``beta = 1`` agrees with the oracle on 57 % of the seed-0 pairs,
  ``beta = 10`` on 86 %. The method file is ``algorithms/xrlhf.py`` unchanged; only its
  labeler is given the teacher (recorded in the result's labels).

``--plot`` draws ``<root>/budget.png`` and ``<root>/teacher.png`` from the cells there are;
``table`` is their numbers as Markdown (``scripts/reward_table.py --readme README.md`` writes it
between ``<!-- label-study:start -->`` and ``<!-- label-study:end -->``). A test holds both to the
committed cells.

    python scripts/label_study.py --study budget --jobs 2 --commit
    python scripts/label_study.py --study teacher --jobs 2 --commit
    python scripts/label_study.py --plot
"""

from __future__ import annotations

import argparse
import functools
import importlib.util
import math
import os
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any, Final

import numpy as np

from mqme_bench.run_key import RunKey

sys.path.insert(0, str(Path(__file__).resolve().parent))
from reward_grid import ROOT, commit, finished, repository

BUDGETS: Final = (250, 500, 1000, 2500, 5000)
BUDGET_METHODS: Final = ("xrlhf", "xprefs")
TEACHERS: Final = {  # setting name -> mqme_bench.data.Teacher fields
    "oracle": {},
    "stochastic-beta1": {"beta": 1.0},
    "stochastic-beta10": {"beta": 10.0},
    "mistake-0.1": {"mistake_rate": 0.1},
    "myopic-0.9": {"gamma": 0.9},
    "equal-0.05": {"tie_margin": 0.05},
}
HELD_OUT: Final = "mediumstick"
GRID: Final = ROOT / "leaderboard" / "results"


def cells(study: str) -> list[tuple[str, str, int]]:
    """``(method, setting, seed)`` of a study, seed-major so every setting's seed 0 lands first."""
    if study == "budget":
        return [(m, f"n{n}", s) for s in range(5) for n in BUDGETS for m in BUDGET_METHODS]
    return [("xrlhf", t, s) for s in range(5) for t in TEACHERS]


def grid_cell(method: str, setting: str, seed: int) -> Path | None:
    """The reward-quality grid's cell that is this one (5,000 oracle pairs), or None."""
    if setting in ("n5000", "oracle"):
        return RunKey(method, HELD_OUT, "quick", seed).results_dir(GRID)
    return None


def argv(method: str, setting: str, seed: int, out: Path) -> list[str]:
    """The process that runs one cell (a budget is a flag of the method file; a teacher goes through ``teach``)."""
    common = ["--stage", "reward", "--config", "quick", "--embodiment", HELD_OUT, "--seed", str(seed),
              "--out-dir", str(out), "--no-progress", "--torch-threads", "1"]  # fmt: skip
    if setting.startswith("n"):
        return [sys.executable, str(ROOT / "algorithms" / f"{method}.py"), "--n-pairs", setting[1:], *common]
    return [sys.executable, __file__, "--teach", setting, "--", *common]


def teach(setting: str, method_argv: list[str]) -> None:
    """Run ``algorithms/xrlhf.py`` with ``method_argv``, its preference labeler given the teacher ``setting``."""
    from mqme_bench import data, method
    from mqme_bench.data import Teacher

    path = ROOT / "algorithms" / "xrlhf.py"
    spec = importlib.util.spec_from_file_location("xrlhf", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)

    class LabelledBy:
        """``mqme_bench.data`` as the method file sees it, with the teacher bound into ``preference_pairs``."""

        preference_pairs = staticmethod(functools.partial(data.preference_pairs, teacher=Teacher(**TEACHERS[setting])))

        def __getattr__(self, name: str) -> Any:
            return getattr(data, name)

    module.data = LabelledBy()
    method.main(module.Args, module.learn_reward, file=path, paper=module.PAPER, argv=method_argv)


def run(root: Path, study: str, jobs: int, do_commit: bool) -> None:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "NUMBA_NUM_THREADS": "1"}
    repo = repository(root) if do_commit else None

    def one(cell: tuple[str, str, int]) -> str:
        method, setting, seed = cell
        if grid_cell(method, setting, seed) is not None:
            return f"{method} {setting} seed {seed}: the reward-quality grid's cell"
        out = root / study / method / setting / f"seed{seed}"
        if finished(out):
            return f"{method} {setting} seed {seed}: already done"
        started = time.perf_counter()
        done = subprocess.run(argv(method, setting, seed, out), cwd=ROOT, env=env, capture_output=True, text=True)
        if done.returncode != 0:
            return f"{method} {setting} seed {seed}: FAILED\n{done.stderr[-2000:]}"
        if repo is not None:
            message = f"Label study ({study}): {method} {setting} seed {seed} (quick, held-out {HELD_OUT})"
            commit(repo, [out / "reward.json", out / "reward.onnx"], message)
        return f"{method} {setting} seed {seed}: {time.perf_counter() - started:.0f} s"

    with ThreadPoolExecutor(jobs) as pool:
        for line in pool.map(one, cells(study)):
            print(line, flush=True)


def taus(root: Path, study: str, method: str, setting: str) -> list[float]:
    """Kendall's tau of every finished seed of one setting."""
    from mqme_bench.results import read_result

    out = []
    for seed in range(5):
        cell = grid_cell(method, setting, seed) or root / study / method / setting / f"seed{seed}"
        if finished(cell):
            value = read_result(cell / "reward.json").reward_metrics.kendall_tau
            out.append(math.nan if value is None else value)
    return out


def settings() -> list[tuple[str, str, str]]:
    """``(study, method, setting)`` of every row of the studies, in the order the table lists them."""
    budget = [("budget", m, f"n{n}") for m in BUDGET_METHODS for n in BUDGETS]
    return budget + [("teacher", "xrlhf", t) for t in TEACHERS]


def table(root: Path) -> str:
    """Markdown: Kendall's tau on held-out MediumStick's test demos per study setting, mean ± sd over the seeds in."""
    lines = ["| study | method | setting | Kendall's tau | seeds |", "|---|---|---|---:|---:|"]
    for study, method, setting in settings():
        values = taus(root, study, method, setting)
        if not values:
            text = "–"
        elif len(values) == 1:
            text = f"{values[0]:.3f}"
        else:
            text = f"{np.mean(values):.3f} ± {np.std(values, ddof=1):.3f}"
        shown = f"{int(setting[1:]):,} pairs" if study == "budget" else setting
        lines.append(f"| {study} | {method} | {shown} | {text} | {len(values)} |")
    return "\n".join(lines) + "\n"


def plot(root: Path, out: Path | None = None) -> list[Path]:
    """The two figures (mean and each seed of Kendall's tau per setting) from the cells under ``root``, drawn
    into ``out`` (default ``root``) as ``budget.png`` and ``teacher.png``."""
    out = root if out is None else out
    out.mkdir(parents=True, exist_ok=True)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written = []
    fig, ax = plt.subplots(figsize=(5.5, 3.6))
    for method, marker, colour in zip(BUDGET_METHODS, ("o", "s"), ("#0072B2", "#E69F00")):
        xs, means = [], []
        for n in BUDGETS:
            values = taus(root, "budget", method, f"n{n}")
            ax.scatter([n] * len(values), values, s=12, alpha=0.4, marker=marker, color=colour)
            if values:
                xs.append(n)
                means.append(float(np.mean(values)))
        ax.plot(xs, means, marker=marker, color=colour, label=f"{method} (mean; seeds as dots)")
    ax.set(xscale="log", xlabel="preference pairs", ylabel="Kendall's tau (held-out MediumStick)",
           title="Label budget (quick config, 5 seeds)")  # fmt: skip
    ax.set_xticks(BUDGETS, [f"{n:,}" for n in BUDGETS])
    ax.set_xlim(BUDGETS[0] / 1.3, BUDGETS[-1] * 1.3)
    ax.minorticks_off()
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    written.append(out / "budget.png")
    fig.savefig(written[-1], dpi=110, metadata={"Software": None})
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(6.5, 3.6))
    names = list(TEACHERS)
    for i, name in enumerate(names):
        values = taus(root, "teacher", "xrlhf", name)
        ax.scatter([i] * len(values), values, s=14, alpha=0.5, color="#0072B2")
        if values:
            ax.errorbar(i, np.mean(values), yerr=np.std(values, ddof=1) if len(values) > 1 else 0, fmt="D",
                        color="#D55E00", capsize=3)  # fmt: skip
    ax.set_xticks(range(len(names)), names, rotation=20, ha="right")
    ax.set_xlim(-0.5, len(names) - 0.5)
    title = "X-RLHF under B-Pref's teachers (5,000 pairs; mean ± sd, seeds as dots)"
    ax.set_ylabel("Kendall's tau (held-out MediumStick)")
    ax.set_title(title, fontsize=10.5)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    written.append(out / "teacher.png")
    fig.savefig(written[-1], dpi=110, metadata={"Software": None})
    plt.close(fig)
    return written


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--study", choices=("budget", "teacher"))
    parser.add_argument("--root", type=Path, default=ROOT / "leaderboard" / "label-study")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--commit", action="store_true", help="commit each finished cell in the root's repository")
    parser.add_argument("--plot", action="store_true", help="draw budget.png and teacher.png from the cells there are")
    parser.add_argument("--teach", choices=tuple(TEACHERS), help=argparse.SUPPRESS)
    args, rest = parser.parse_known_args()
    if args.teach is not None:
        teach(args.teach, [a for a in rest if a != "--"])
        return 0
    if args.study is None and not args.plot:
        parser.error("give --study budget|teacher, or --plot")
    if args.study is not None:
        run(args.root, args.study, args.jobs, args.commit)
    if args.plot:
        for path in plot(args.root):
            print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

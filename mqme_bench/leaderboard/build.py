"""The published leaderboard: every valid submission aggregated over seeds into a README, a web page, a CSV and plots.

``build(submissions, out)`` validates every folder under ``submissions`` (a folder with fewer
than ``SEEDS`` seeds is work in progress: listed with its seeds so far, never ranked; any other
problem stops the build with the validation's message), groups the submissions by protocol
config and held-out embodiment, and writes into ``out``:

* ``README.md``: how to submit, then per group a table (final ``eval_score`` mean +- standard
  error over seeds, IQM with its 95 % stratified-bootstrap interval, the normalised score
  ``100 (R - R_random) / (R_gt - R_random)`` against the group's own random and ground-truth
  rows, Kendall's tau and pairwise accuracy of the reward on the held-out test demos, labels
  consumed, reward-learning and RL minutes, the command), the plots, and the seeds-so-far list;
* ``index.html``: the same tables, sortable by any column, the plots embedded (no network needed);
* first, per config, the aggregate over all held-out embodiments (``overall``): each run normalised
  against its own embodiment's reference rows, IQM with a stratified-bootstrap interval, mean,
  median, optimality gap, sample efficiency, mean tau, labels; methods missing runs listed, not
  ranked; a plain-words reading of the intervals; probability of improvement and performance
  profiles (``plots/<config>__all__{improvement,profile}.png``);
* ``scores.csv``: the raw matrix, one row per (method, config, embodiment, seed), with each run's
  normalised final score and sample efficiency;
* ``plots/<config>__<embodiment>__{curves,final,improvement,tau}.png``: learning curves (mean
  +- standard error), final scores with intervals, probability of improvement between every
  pair of methods, and reward tau against final score (groups with a learned reward only);
  ``mqme_bench.leaderboard.plots`` draws them, one colour-blind-safe style per method;
* the label studies' figures, ``label-study/{budget,teacher}.png`` beside ``submissions``, shown
  (not written) after the groups when present (``label_figures``).

Submissions are data from people we do not know: every text they bring is validated
(``manifest``, ``results``) and escaped again where the README or the page shows it. ``out``
and ``out/plots`` must be real folders, never links; a build holds a lock on ``out`` (one
build at a time) and first removes the temporary files a killed build left there.

The modules: ``rows`` (submissions as rows, grouped and ranked), ``tables`` (the README's
Markdown and ``scores.csv``), ``page`` (``index.html``), ``plots`` (the PNGs), ``overall`` (the
aggregate over held-out embodiments); this one validates, writes the files and compares them
(``build``, ``differences`` for ``mqme-bench leaderboard build --check``).

Everything is sorted and seeded (``stats.BOOTSTRAP_SEED``) and no timestamp is written, so
building twice from the same submissions gives byte-identical files (the plots with the
matplotlib version ``constraints.txt`` pins).
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import re
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Final

from mqme_bench.leaderboard import overall, page, tables
from mqme_bench.leaderboard.plots import plot_board
from mqme_bench.leaderboard.rows import FIRST_HELD_OUT as FIRST_HELD_OUT
from mqme_bench.leaderboard.rows import REFERENCE_METHODS as REFERENCE_METHODS
from mqme_bench.leaderboard.rows import Group as Group
from mqme_bench.leaderboard.rows import Row as Row
from mqme_bench.leaderboard.rows import group_rows, load_rows
from mqme_bench.leaderboard.submission import SEEDS, SUBMISSIONS_DIR
from mqme_bench.leaderboard.tables import markdown_code as markdown_code
from mqme_bench.leaderboard.tables import markdown_text as markdown_text
from mqme_bench.results import write_atomic

# ``X as X``: the rows, groups and Markdown escapes stay reachable as ``build.X``, where they lived before.

OUT_DIR: Final = Path("leaderboard")


def build(
    submissions: str | os.PathLike = SUBMISSIONS_DIR, out: str | os.PathLike = OUT_DIR, *, rescore: bool = False
) -> list[Path]:
    """Validate every submission and write the leaderboard files into ``out``; the paths written (sorted).

    ``rescore`` also recomputes each artefact's reward metrics (``validate``'s slow check).
    Plots of groups that no longer exist are removed, so ``out/plots`` holds exactly this build's;
    so are the temporary files of a build killed mid-write. ``ValueError`` if ``out`` or
    ``out/plots`` is a symbolic link (nothing is written or removed through one).
    """
    out = Path(out)
    rows = load_rows(submissions, rescore=rescore)
    groups = group_rows(rows)
    overalls = [ov for config in sorted({r.config for r in rows}) if (ov := overall.overall(rows, config))]
    plots = plot_board(groups, overalls, SEEDS)
    figures = label_figures(submissions)
    files = {
        out / "README.md": tables.readme(groups, overalls, list(figures)).encode(),
        out / "index.html": page.index_html(groups, overalls, plots, figures).encode(),
        out / "scores.csv": tables.scores_csv([r for g in groups for r in g.rows], overalls).encode(),
    }
    files.update({out / "plots" / f"{name}.png": data for name, data in plots.items()})
    with _held(out) as folders:
        for folder, fd in folders.items():
            for name in os.listdir(fd):
                stale_plot = folder.name == "plots" and name.endswith(".png") and folder / name not in files
                if stale_plot or _TEMP.fullmatch(name):
                    os.unlink(name, dir_fd=fd)
        for path, data in files.items():
            if not path.is_file() or path.read_bytes() != data:
                write_atomic(path, data)
    return sorted(files)


def label_figures(submissions: str | os.PathLike = SUBMISSIONS_DIR) -> dict[str, bytes]:
    """The label studies' figures in ``label-study/`` beside ``submissions`` (``tables.LABEL_FIGURES``, those present).

    ``scripts/label_study.py --plot`` draws them from the label studies' cells; the build shows them
    (linked from the README, embedded in the page) and does not write them.
    """
    folder = Path(submissions).parent / "label-study"
    paths = {name: folder / f"{name}.png" for name in tables.LABEL_FIGURES}
    return {name: path.read_bytes() for name, path in paths.items() if path.is_file() and not path.is_symlink()}


_TEMP: Final = re.compile(r"\.(?:README\.md|index\.html|scores\.csv|[^/]+\.png)\.[a-z0-9_]{8}\.tmp")
"""A temporary file ``write_atomic`` makes beside a leaderboard file: left behind only by a build killed mid-write."""


@contextlib.contextmanager
def _held(out: Path) -> Iterator[dict[Path, int]]:
    """Lock ``out`` (made if absent) for one build; yield it and ``out/plots`` (if present) as open folders.

    The folders are opened without following links (``ValueError`` for a link), so what is
    removed through their descriptors is removed in them; the lock (``flock`` on ``out``
    itself, no lock file) makes a second build wait, so a temporary file found is a dead build's.
    """
    folders: dict[Path, int] = {}
    try:
        out.mkdir(parents=True, exist_ok=True)
        for folder in (out, out / "plots"):
            try:
                folders[folder] = os.open(folder, os.O_RDONLY | os.O_DIRECTORY | os.O_NOFOLLOW)
            except FileNotFoundError:
                continue
            except OSError:
                if os.path.islink(folder):
                    raise ValueError(f"{folder} is a symbolic link: the leaderboard is written into real folders "
                                     "only") from None  # fmt: skip
                raise
        fcntl.flock(folders[out], fcntl.LOCK_EX)
        yield folders
    finally:
        for fd in folders.values():
            os.close(fd)


def stale_temps(out: str | os.PathLike = OUT_DIR) -> list[Path]:
    """The temporary files a killed build left in ``out`` and ``out/plots`` (the next build removes them)."""
    out = Path(out)
    return sorted(p for folder in (out, out / "plots") if folder.is_dir() and not folder.is_symlink()
                  for p in folder.iterdir() if _TEMP.fullmatch(p.name))  # fmt: skip


def differences(
    submissions: str | os.PathLike = SUBMISSIONS_DIR, out: str | os.PathLike = OUT_DIR, *, rescore: bool = False
) -> list[str]:
    """The files of ``out`` that ``build`` would write differently, add or remove (relative paths; [] if none).

    Stale plots and the temporary files of a killed build (``stale_temps``) are listed as such.
    """
    out = Path(out)
    with tempfile.TemporaryDirectory() as tmp:
        made = {p.relative_to(tmp): p.read_bytes() for p in build(submissions, tmp, rescore=rescore)}
    plots = {p.relative_to(out) for p in (out / "plots").glob("*.png")} if (out / "plots").is_dir() else set()
    differ = [str(rel) for rel, data in made.items() if not (out / rel).is_file() or (out / rel).read_bytes() != data]
    temps = [f"{p.relative_to(out)} (temporary file of a killed build)" for p in stale_temps(out)]
    return sorted(differ + [f"{rel} (stale)" for rel in plots - set(made)] + temps)

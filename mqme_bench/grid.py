"""The run grid: methods x held-out embodiments x seeds, run resumably, each finished run filed as a submission.

A grid is a list of cells ``(method, held-out embodiment, seed)``. Each cell runs its method
file (``algorithms/<file>.py``, the same command a user types, ``--stage all``) in its own
process with one torch thread, in the method's default run folder
``<runs>/<method>__<embodiment>__<config>__seed<k>``, so that

* a cell whose submission already holds a finished result is skipped (the grid continues
  where the files on disk stop);
* a killed cell resumes from its run folder's checkpoints when the sweep runs again;
* a failed cell is retried once (resuming), then reported with the end of its stderr;
* a cell is run by one process at a time: the sweep locks the cell's run folder itself, so a
  cell that another sweep (or a method file started by hand) is running is skipped and left to
  it, never run twice or reported failed;
* the method processes die with the sweep (Linux: ``PR_SET_PDEATHSIG``), also when the sweep
  alone is killed, so a rerun never finds its cells in use by an orphan;
* a cell whose submission already holds seeds made by another version of its method file is
  refused before anything runs (the seeds of one submission share one file, by sha256).

Each finished cell is copied into its submission folder
``<submissions>/<method>__<embodiment>__<config>/seed<k>/`` (``result.json``, plus the reward
artefact ``reward.onnx`` of a learned reward) beside the folder's ``manifest.json``, the layout
``mqme-bench leaderboard validate`` checks (``mqme_bench.leaderboard.submission``).

Backends: ``"local"`` (a pool of worker processes, ``jobs`` at once, default one per core) and
``"ray"`` (one Ray task per cell, ``num_cpus=1``; ``address=None`` starts a local Ray, which
behaves as a cluster does). On a cluster the checkout and the run folders must be on a
filesystem every node sees; the finished files come back to the driver, which writes the
submissions.

The command that runs a grid is ``mqme-bench sweep`` (``cells`` makes the grid, ``run`` runs it):

    mqme-bench sweep --methods gt_sac,xirl,xrlhf --seeds 0-4 --holdout mediumstick --config quick
    mqme-bench sweep --methods random,gt_sac --holdout all --jobs 2
    mqme-bench sweep --methods my_reward --seeds 0-4   # algorithms/my_reward.py, a method of your own
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import os
import subprocess
import sys
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Final, Literal

from mqme_bench.envs.embodiments import EMBODIMENTS
from mqme_bench.leaderboard import build, submission
from mqme_bench.leaderboard.manifest import read_manifest
from mqme_bench.method_specs import ALGORITHMS_DIR as ALGORITHMS_DIR
from mqme_bench.method_specs import METHODS as METHODS
from mqme_bench.method_specs import NULL_ROWS as NULL_ROWS
from mqme_bench.method_specs import OWN_METHOD
from mqme_bench.method_specs import MethodSpec as MethodSpec
from mqme_bench.method_specs import learned_methods as learned_methods
from mqme_bench.method_specs import method_spec as method_spec
from mqme_bench.results import ResultsError, read_bytes, read_result, write_atomic
from mqme_bench.run_key import RUNS_DIR, RunKey

Backend = Literal["local", "ray"]
MAX_SEED: Final = 1000
"""Seeds are below this: the method files' bound (``protocol.MAX_SEED``; a test keeps them equal)."""


def parse_seeds(text: str) -> list[int]:
    """``"0-4"`` -> [0, 1, 2, 3, 4]; ``"0,3"`` -> [0, 3]; ``"0-2,7"`` -> [0, 1, 2, 7] (``ValueError`` otherwise).

    Seeds lie in ``[0, MAX_SEED)``, as the method files accept them.
    """
    out: list[int] = []
    try:
        for part in text.split(","):
            lo, dash, hi = part.strip().partition("-")
            first, last = int(lo), int(hi) if dash else int(lo)
            if first < 0 or last < first or last >= MAX_SEED:
                raise ValueError
            out += range(first, last + 1)
    except ValueError:
        raise ValueError(
            f"--seeds {text!r}: give seeds as 0-4, 0,3 or 0-2,7 (increasing, in 0-{MAX_SEED - 1})"
        ) from None
    if len(set(out)) != len(out):
        raise ValueError(f"--seeds {text!r} names a seed twice")
    return out


def parse_methods(text: str, repo: str | os.PathLike = ".") -> list[str]:
    """``"gt_sac,xrlhf"`` -> the names; ``"all"``: every shipped method but the null rows.

    A name is a shipped method (``METHODS``) or a method file of one's own, ``algorithms/<name>.py``
    in the checkout ``repo``; anything else is a ``ValueError`` that lists the choices.
    """
    if text == "all":
        return [m for m in METHODS if m not in NULL_ROWS]
    names = [m.strip() for m in text.split(",") if m.strip()]
    own = Path(repo) / ALGORITHMS_DIR

    def known(name: str) -> bool:
        return name in METHODS or (OWN_METHOD.fullmatch(name) is not None and (own / f"{name}.py").is_file())

    unknown = [m for m in names if not known(m)]
    if unknown or not names:
        raise ValueError(
            f"--methods: unknown {unknown or text!r}; choose from {', '.join(METHODS)} (or all), or name a method "
            f"file of your own, {own}/<name>.py (lower-case letters, digits and single underscores)"
        )
    return list(dict.fromkeys(names))


def parse_holdout(text: str) -> list[str]:
    """``"mediumstick"`` -> [it]; ``"all"`` -> the four embodiments (leave-one-embodiment-out); commas allowed."""
    if text == "all":
        return list(EMBODIMENTS)
    names = [e.strip() for e in text.split(",") if e.strip()]
    unknown = [e for e in names if e not in EMBODIMENTS]
    if unknown or not names:
        raise ValueError(f"--holdout: unknown {unknown or text!r}; choose from {', '.join(EMBODIMENTS)} or all")
    return names


@dataclass(frozen=True)
class Cell:
    """One run of the grid."""

    method: str
    embodiment: str
    seed: int
    config: str
    extra: tuple[str, ...] = ()
    """more flags for the method file: ``--protocol.total-steps 2000``, ``--iterations 3``"""

    @property
    def label(self) -> str:
        """The config's name in the results: ``config``, or ``<config>-custom`` when ``extra`` sets a protocol flag."""
        custom = any(a.startswith("--protocol.") for a in self.extra)
        return f"{self.config}-custom" if custom else self.config

    @property
    def key(self) -> RunKey:
        """The run this cell makes: its folders in ``runs/``, the submissions and the reward grid."""
        return RunKey(self.method, self.embodiment, self.label, self.seed)

    @property
    def name(self) -> str:
        """``<method>__<embodiment>__<config label>__seed<k>``: the run folder's name."""
        return self.key.name

    def command(self, seed: str | None = None) -> list[str]:
        """The command line a user types to run this cell (``seed`` replaces the seed, e.g. ``"{seed}"``)."""
        spec = method_spec(self.method)
        return [
            "python", f"{ALGORITHMS_DIR}/{spec.file}", *spec.args, "--config", self.config,
            "--embodiment", self.embodiment, "--seed", str(self.seed) if seed is None else seed, *self.extra,
        ]  # fmt: skip

    def files(self) -> tuple[str, ...]:
        """The files a finished run hands to its submission."""
        if method_spec(self.method).reward == "learned":
            return (submission.RESULT_FILE, submission.ARTEFACT_FILE)
        return (submission.RESULT_FILE,)


def cells(
    methods: Sequence[str], holdouts: Sequence[str], seeds: Sequence[int], config: str, extra: Sequence[str] = ()
) -> list[Cell]:
    """The cells in the order they run: method by method (so rows complete early), then embodiment, then seed."""
    return [Cell(m, e, s, config, tuple(extra)) for m in methods for e in holdouts for s in seeds]


@dataclass
class Outcome:
    """What running one cell gave: ``status`` ``"done"`` / ``"skipped"`` / ``"failed"``, its files, a note."""

    cell: Cell
    status: Literal["done", "skipped", "failed"]
    files: dict[str, bytes] = field(default_factory=dict)
    note: str = ""
    seconds: float = 0.0


def _finished(path: Path) -> bool:
    try:
        result = read_result(path)
    except (OSError, ResultsError):
        return False
    return result.status == "finished" and result.stage == "rl"


def run_cell(cell: Cell, repo: str, runs: str, retries: int = 1) -> Outcome:
    """Run ``cell`` in ``repo`` (its method file, run folder ``runs/<cell.name>``); retry a failure ``retries`` times.

    Runs in a worker (a local thread or a Ray task): everything it needs is in its arguments,
    and what it produces comes back in the ``Outcome`` (the finished files' bytes). The cell's
    run folder is held (``cell_lock``) from the first look at it to the last file read; a cell
    another process holds is ``"skipped"``, its note naming the holder; a run folder that cannot
    be held (a link, a disk error) fails the cell, not the sweep.
    """
    started = time.perf_counter()
    out = Path(runs) / cell.name
    try:
        with cell_lock(out) as holder:
            if holder is None:
                outcome = _run_held(cell, repo, out, retries)
            else:
                note = f"in use by {holder}: left to it (rerun the sweep to file it once it has finished)"
                outcome = Outcome(cell, "skipped", note=note)
    except OSError as err:
        why = "a symbolic link, not a folder" if out.is_symlink() else err.strerror or str(err)
        outcome = Outcome(cell, "failed", note=f"cannot hold its run folder {out}: {why}")
    outcome.seconds = time.perf_counter() - started
    return outcome


def _run_held(cell: Cell, repo: str, out: Path, retries: int) -> Outcome:
    """``run_cell``'s work, its run folder ``out`` held."""
    argv = [sys.executable, *cell.command()[1:], "--out-dir", str(out), "--no-progress", "--torch-threads", "1"]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "NUMBA_NUM_THREADS": "1"}
    note = ""
    for attempt in range(1 + retries):
        if _finished(out / submission.RESULT_FILE):
            break
        done = subprocess.run(_dying_with_this_process(argv), cwd=repo, env=env, capture_output=True, text=True)
        if done.returncode == 0:
            break
        note = f"attempt {attempt + 1} failed (exit {done.returncode}): {done.stderr.strip()[-1500:]}"
    if not _finished(out / submission.RESULT_FILE):
        return Outcome(cell, "failed", note=note or "no finished result")
    missing = [name for name in cell.files() if not (out / name).is_file()]
    if missing:  # a method file of one's own that learns no reward
        note = f"finished without {', '.join(missing)} in {out}: a method of your own learns a reward"
        return Outcome(cell, "failed", note=note + " (see docs/adding-a-method.md)")
    files = {name: (out / name).read_bytes() for name in cell.files()}
    return Outcome(cell, "done", files, note="finished (after a retry)" if note else "finished")


@contextlib.contextmanager
def cell_lock(out: Path) -> Iterator[str | None]:
    """Hold the run folder ``out`` (made if absent) for one sweep's cell; yield None, or who holds it instead.

    Two locks say a cell is in use. The sweep's own, an exclusive ``flock`` on the run folder
    itself, is taken here and held until the cell's files are read (no method file takes it,
    so a method file of one's own that takes no lock of its own is covered too). The run's,
    ``<out>/.lock``, is taken by the method process itself while it runs; it is only probed
    here, and ``"process N"`` (what it records) is yielded while another process holds it.
    """
    out.mkdir(parents=True, exist_ok=True)
    fd = os.open(out, os.O_RDONLY | os.O_DIRECTORY | os.O_NOFOLLOW)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            holder = _run_lock_holder(out / ".lock")
        except BlockingIOError:
            holder = "another sweep"
        yield holder
    finally:
        os.close(fd)  # releases the flock


def _run_lock_holder(path: Path) -> str | None:
    """Who holds a run folder's ``.lock`` (what it records, e.g. ``"process 123"``), or None if no process does."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW)
    except OSError:  # absent (never run), or a link (the method's own lock refuses it)
        return None
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except BlockingIOError:
        return os.read(fd, 200).decode(errors="replace").strip() or "another process"
    finally:
        os.close(fd)
    return None


_DIE_WITH_PARENT: Final = """\
import ctypes, os, signal, sys
ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
if os.getppid() != int(sys.argv[1]):  # the sweep died before the line above
    sys.exit(1)
os.execv(sys.argv[2], sys.argv[2:])
"""
"""Run before a method file on Linux: the kernel kills it when the thread of the sweep that started it ends."""


def _dying_with_this_process(argv: list[str]) -> list[str]:
    """``argv`` run so that it dies with this process, even when this process is killed (Linux; else ``argv``)."""
    if not sys.platform.startswith("linux"):
        return argv
    return [sys.executable, "-c", _DIE_WITH_PARENT, str(os.getpid()), *argv]


def _local(cells: Sequence[Cell], repo: Path, runs: Path, jobs: int) -> Iterable[Outcome]:
    with ThreadPoolExecutor(jobs) as pool:  # each thread waits on one method process
        futures = [pool.submit(run_cell, c, str(repo), str(runs)) for c in cells]
        for future in as_completed(futures):
            yield future.result()


_RAY_NICENESS: Final = "RAY_worker_niceness"
"""The environment variable a Ray node reads its workers' niceness from when it starts."""


def _ray(cells: Sequence[Cell], repo: Path, runs: Path, address: str | None) -> Iterable[Outcome]:
    try:
        import ray
    except ImportError as err:
        raise RuntimeError("--backend ray needs Ray: pip install 'mqme-bench[ray]'") from err
    started_here = not ray.is_initialized()
    if started_here:
        # A local Ray runs its workers at niceness 15 unless told otherwise: a cell there would get a
        # thirtieth of a core beside any other process, where the local backend's cells run at the
        # user's own priority. A cluster (``address``) keeps its own setting.
        before = os.environ.get(_RAY_NICENESS)
        if address is None and before is None:
            os.environ[_RAY_NICENESS] = "0"
        try:
            ray.init(address=address, include_dashboard=False, log_to_driver=False)
        finally:
            if before is None:
                os.environ.pop(_RAY_NICENESS, None)
    try:
        task = ray.remote(num_cpus=1, max_retries=0)(run_cell)
        pending = [task.remote(c, str(repo), str(runs)) for c in cells]
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            yield ray.get(ready[0])
    finally:
        if started_here:
            ray.shutdown()


def run(
    cells: Sequence[Cell],
    *,
    submissions: str | os.PathLike = submission.SUBMISSIONS_DIR,
    runs: str | os.PathLike = RUNS_DIR,
    repo: str | os.PathLike = ".",
    backend: Backend = "local",
    jobs: int | None = None,
    address: str | None = None,
    reuse_rewards: str | os.PathLike | None = None,
    on_filed: Callable[[Cell, list[Path]], None] | None = None,
    progress: bool = True,
) -> list[Outcome]:
    """Run ``cells`` not yet in ``submissions``; file each finished one there; return every cell's outcome.

    ``repo`` is the checkout holding ``algorithms/`` (the method files run from it);
    ``reuse_rewards`` a folder laid out as ``<method>/<embodiment>/<config>/seed<k>/`` holding
    ``reward.json`` and ``reward.onnx`` (the reward-quality grid, ``leaderboard/results``): a
    learned cell whose run folder has no reward yet starts from that one instead of relearning
    it. ``on_filed(cell, paths)`` is called after each cell is filed (to commit it, say).
    """
    from tqdm import tqdm

    repo, runs, root = Path(repo).resolve(), Path(runs), Path(submissions)
    if not (repo / ALGORITHMS_DIR).is_dir():
        raise ValueError(f"{repo} has no {ALGORITHMS_DIR}/ folder: run the sweep from a mqme-bench checkout")
    runs = runs if runs.is_absolute() else repo / runs
    outcomes: list[Outcome] = []
    todo: list[Cell] = []
    for cell in cells:
        if submission.seed_finished(root, cell.key):
            outcomes.append(Outcome(cell, "skipped", note="already in its submission"))
        else:
            todo.append(cell)
    check_method_files(todo, root, repo)
    if reuse_rewards is not None:
        for cell in todo:
            seed_reward(cell, Path(reuse_rewards), runs / cell.name)
    jobs = jobs or os.cpu_count() or 1
    bar = tqdm(total=len(cells), initial=len(outcomes), desc="sweep", unit="run", disable=not progress)
    bar.set_postfix(failed=0)
    ran = _ray(todo, repo, runs, address) if backend == "ray" else _local(todo, repo, runs, jobs)
    failed = 0
    for outcome in ran:
        cell = outcome.cell
        if outcome.status == "done" and submission.seed_finished(root, cell.key):
            outcome = replace(outcome, status="skipped", note="filed meanwhile by another sweep")
        outcomes.append(outcome)
        if outcome.status == "done":
            paths = submission.file_seed(root, cell.key, outcome.files, command=cell.command(seed="{seed}"), repo=repo)
            if on_filed is not None:
                on_filed(cell, paths)
        elif outcome.status == "skipped":
            bar.write(f"{cell.name}: skipped: {outcome.note}")
        else:
            failed += 1
            bar.write(f"{cell.name}: FAILED: {outcome.note}")
        bar.update()
        bar.set_postfix(failed=failed, last=f"{outcome.cell.name} {outcome.seconds / 60:.1f} min")
    bar.close()
    return outcomes


def check_method_files(cells: Sequence[Cell], submissions: Path, repo: Path) -> None:
    """``ValueError`` if a cell's submission holds seeds of a method file other than ``repo``'s (path or sha256).

    The message names each such submission, the file its seeds were made with and the commit of
    ``repo`` that has it, so the grid can be finished there (or the folder moved aside and rerun).
    """
    stale = []
    for method, embodiment, label in sorted({(c.method, c.embodiment, c.label) for c in cells}):
        path = submissions / RunKey(method, embodiment, label, 0).submission_name / submission.MANIFEST_FILE
        if not path.is_file():
            continue
        made_with = read_manifest(path).method_file
        file = (ALGORITHMS_DIR / method_spec(method).file).as_posix()
        here = hashlib.sha256((repo / file).read_bytes()).hexdigest()
        if (made_with["path"], made_with["sha256"]) != (file, here):
            commit = _commit_with(repo, made_with["path"], made_with["sha256"])
            where = f"commit {commit[:12]} has it" if commit else "no commit of this checkout has it"
            made = f"{made_with['path']} with sha256 {made_with['sha256'][:12]}..."
            stale.append(f"{path.parent}: its seeds were made by {made} ({where}); this checkout's is {here[:12]}...")
    if stale:
        raise ValueError(
            "the seeds of one submission must come from one method file; run these cells from a checkout "
            "of the commit named (git worktree add DIR COMMIT; mqme-bench sweep --repo DIR ...), or move "
            "the folder aside to rerun all its seeds:\n  " + "\n  ".join(stale)
        )


def _commit_with(repo: Path, path: str, sha256: str) -> str | None:
    """The newest commit of ``repo`` that wrote ``path`` with this sha256, or ``None`` (no git, no such commit)."""
    log = subprocess.run(["git", "-C", str(repo), "log", "--format=%H", "--", path], capture_output=True, text=True)
    for commit in log.stdout.split() if log.returncode == 0 else []:
        blob = subprocess.run(["git", "-C", str(repo), "show", f"{commit}:{path}"], capture_output=True)
        if blob.returncode == 0 and hashlib.sha256(blob.stdout).hexdigest() == sha256:
            return commit
    return None


def seed_reward(cell: Cell, source: Path, out: Path) -> None:
    """Copy the cell's reward from the reward grid ``source`` into its run folder ``out``, unless it has one.

    The files are read without following links (``ValueError`` naming a link) and written
    atomically, so a link in ``out`` is replaced, never written through.
    """
    if method_spec(cell.method).reward != "learned" or os.path.lexists(out / "reward.json"):
        return
    cell_dir = cell.key.results_dir(source)
    names = ("reward.json", submission.ARTEFACT_FILE)
    if not all(os.path.lexists(cell_dir / n) for n in names):
        return
    try:
        data = {n: read_bytes(cell_dir / n, submission.MAX_ARTEFACT_BYTES, follow=False) for n in names}
    except ResultsError as err:
        raise ValueError(f"--reuse-rewards: {err}") from None
    for name, raw in data.items():
        write_atomic(out / name, raw)


def after_filing(
    submissions: str | os.PathLike, *, rebuild: str | os.PathLike | None = None, commit: bool = False
) -> Callable[[Cell, list[Path]], None]:
    """An ``on_filed``: rebuild the leaderboard into ``rebuild`` and/or git-commit the cell's files (and the rebuild).

    The commit (``git commit --only`` those paths, so nothing else staged goes with it) is made in
    the repository holding ``submissions``; a build that fails (an invalid submission) is reported
    and the cell is still committed.
    """
    folder = Path(submissions).resolve()
    folder.mkdir(parents=True, exist_ok=True)
    repo = None
    if commit:
        top = subprocess.run(["git", "-C", str(folder), "rev-parse", "--show-toplevel"], capture_output=True, text=True)
        if top.returncode != 0:
            raise ValueError(f"--commit: {folder} is not inside a git repository")
        repo = Path(top.stdout.strip())

    def hook(cell: Cell, paths: list[Path]) -> None:
        paths = list(paths)
        if rebuild is not None:
            out = Path(rebuild)
            try:
                written = build.build(folder, out)
                paths += [*written, *_tracked(out / "plots")]  # written files, and plots the build removed
            except ValueError as err:
                print(f"leaderboard not rebuilt: {err}", file=sys.stderr)
        if repo is not None:
            message = f"Leaderboard sweep: {cell.method} seed {cell.seed} ({cell.label}, held-out {cell.embodiment})"
            commit_paths(repo, paths, message)

    return hook


def _tracked(folder: Path) -> list[Path]:
    """The files git tracks under ``folder`` (a removed file is still to be committed as removed)."""
    done = subprocess.run(["git", "-C", str(folder.parent), "ls-files", "--full-name", "--", folder.name],
                          capture_output=True, text=True)  # fmt: skip
    if done.returncode != 0:
        return []
    top = subprocess.run(["git", "-C", str(folder.parent), "rev-parse", "--show-toplevel"], capture_output=True,
                         text=True).stdout.strip()  # fmt: skip
    return [Path(top) / line for line in done.stdout.splitlines()]


def commit_paths(repo: Path, paths: list[Path], message: str) -> None:
    """Commit only ``paths`` (added, changed or removed) in the git checkout ``repo``, nothing else staged there,
    retrying for five minutes while another git process holds the index; a warning on stderr if it never can."""
    rel = sorted({str(p.resolve().relative_to(repo)) for p in paths})
    for _ in range(60):  # another git process may hold the index for a moment
        if subprocess.run(["git", "-C", str(repo), "add", "-A", "--", *rel], capture_output=True).returncode == 0:
            done = subprocess.run(["git", "-C", str(repo), "commit", "-q", "-m", message, "--only", "--", *rel],
                                  capture_output=True, text=True)  # fmt: skip
            if done.returncode == 0:
                return
        time.sleep(5)
    print(f"could not commit {rel}", file=sys.stderr)

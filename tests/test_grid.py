"""The sweep: finished runs are skipped, a killed run resumes from its checkpoint, and the Ray backend runs a grid.

A test whose sweep runs a method file is ``slow``: every cell is a process of its own, as in a real grid.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from mqme_bench import grid
from mqme_bench.leaderboard import build, submission
from mqme_bench.leaderboard.submission import validate
from mqme_bench.results import read_result

ROOT = Path(__file__).resolve().parent.parent
TINY = (
    "--protocol.learning-starts", "50", "--protocol.batch-size", "16", "--protocol.hidden-sizes", "16", "16",
    "--protocol.eval-episodes", "2",
)  # fmt: skip


def _short(total: int, every: int) -> tuple[str, ...]:
    return (*TINY, "--protocol.total-steps", str(total), "--protocol.eval-every", str(every),
            "--protocol.checkpoint-every", str(every))  # fmt: skip


def test_the_grid_runs_method_by_method_and_reads_its_arguments():
    assert grid.parse_seeds("0-2,7") == [0, 1, 2, 7]
    assert grid.parse_holdout("all") == ["gripper", "shortstick", "mediumstick", "longstick"]
    cells = grid.cells(["gt_sac", "xrlhf"], ["longstick"], [0, 1], "quick")
    assert [(c.method, c.seed) for c in cells] == [("gt_sac", 0), ("gt_sac", 1), ("xrlhf", 0), ("xrlhf", 1)]
    assert cells[2].command() == ["python", "algorithms/xrlhf.py", "--config", "quick", "--embodiment",
                                  "longstick", "--seed", "0"]  # fmt: skip
    for bad, call in (("3-1", grid.parse_seeds), ("0,0", grid.parse_seeds), ("x", grid.parse_seeds),
                      ("sac", grid.parse_methods), ("arm", grid.parse_holdout)):  # fmt: skip
        with pytest.raises(ValueError, match="--"):
            call(bad)


def test_a_dry_run_lists_the_grid_with_what_is_filed(tmp_path):
    # one committed submission, copied: what is filed does not move as the grid fills the committed folder
    shutil.copytree(ROOT / "leaderboard" / "submissions" / "random__mediumstick__quick",
                    tmp_path / "random__mediumstick__quick")  # fmt: skip
    done = subprocess.run(["mqme-bench", "sweep", "--methods", "random,xrlhf", "--seeds", "0-1", "--holdout", "all",
                           "--submissions", str(tmp_path), "--dry-run"],
                          capture_output=True, text=True, cwd=ROOT)  # fmt: skip
    lines = done.stdout.splitlines()
    assert done.returncode == 0 and len(lines) == 2 * 2 * 4
    assert sum(line.startswith("filed ") for line in lines) == 2  # random on held-out mediumstick, seeds 0 and 1
    assert (
        "filed   random__mediumstick__quick__seed0: python algorithms/random_policy.py --config quick --embodiment "
        "mediumstick --seed 0" in lines
    )
    assert (
        "to run  xrlhf__gripper__quick__seed1: python algorithms/xrlhf.py --config quick --embodiment gripper --seed 1"
        in lines
    )


@pytest.mark.slow
def test_finished_runs_are_skipped_and_a_failure_is_retried_once_then_reported(tmp_path):
    common = {"submissions": tmp_path / "subs", "runs": tmp_path / "runs", "repo": ROOT, "progress": False}
    cells = grid.cells(["gt_sac"], ["longstick"], [0], "quick", _short(100, 50))
    assert [o.status for o in grid.run(cells, **common)] == ["done"]
    before = (tmp_path / "subs" / "gt_sac__longstick__quick-custom" / "seed0" / "result.json").read_bytes()
    again = grid.run(cells, **common)
    assert [o.status for o in again] == ["skipped"]
    assert (tmp_path / "subs" / "gt_sac__longstick__quick-custom" / "seed0" / "result.json").read_bytes() == before
    bad = grid.cells(["gt_sac"], ["longstick"], [1], "quick", (*_short(100, 50), "--no-such-flag"))
    outcome = grid.run(bad, **common)[0]
    assert outcome.status == "failed" and "attempt 2 failed" in outcome.note and "no-such-flag" in outcome.note


def test_a_submission_is_never_continued_with_another_version_of_its_method_file(tmp_path):
    repo, subs = tmp_path / "repo", tmp_path / "subs"
    (repo / "algorithms").mkdir(parents=True)
    method_file = repo / "algorithms" / "gt_sac.py"
    method_file.write_bytes((ROOT / "algorithms" / "gt_sac.py").read_bytes())
    git = ["git", "-C", str(repo), "-c", "user.name=t", "-c", "user.email=t@t"]
    subprocess.run([*git, "init", "-q"], check=True)
    subprocess.run([*git, "add", "."], check=True)
    subprocess.run([*git, "commit", "-qm", "the file seeds 0-2 were made with"], check=True)
    first = subprocess.run([*git, "rev-parse", "HEAD"], capture_output=True, text=True, check=True).stdout.strip()
    cells = grid.cells(["gt_sac"], ["longstick"], [3, 4], "quick", _short(100, 50))
    manifest = submission.manifest_for("gt_sac", method_file, " ".join(cells[0].command("{seed}")), repo)
    folder = subs / "gt_sac__longstick__quick-custom"
    folder.mkdir(parents=True)
    (folder / "manifest.json").write_bytes(submission.manifest_json(manifest))
    grid.check_method_files(cells, subs, repo)  # the same file: the grid continues

    method_file.write_text(method_file.read_text() + "# an edit\n")
    subprocess.run([*git, "commit", "-qam", "an edit"], check=True)
    made = rf"algorithms/gt_sac.py with sha256 {manifest.method_file['sha256'][:12]}\.\.\."
    with pytest.raises(ValueError, match=rf"quick-custom: its seeds were made by {made} \(commit {first[:12]} has it"):
        grid.run(cells, submissions=subs, runs=tmp_path / "runs", repo=repo, progress=False)
    assert not (tmp_path / "runs").exists()  # refused before anything ran
    dry = subprocess.run(["mqme-bench", "sweep", "--methods", "gt_sac", "--seeds", "3-4", "--holdout", "longstick",
                          "--repo", str(repo), "--submissions", str(subs), "--dry-run",
                          "--method-args", *_short(100, 50)], capture_output=True, text=True)  # fmt: skip
    assert dry.returncode != 0 and f"(commit {first[:12]} has it)" in dry.stderr and "Traceback" not in dry.stderr


def _children(pid: int) -> list[int]:
    """The processes ``pid``'s threads started (Linux ``/proc``)."""
    return [int(c) for task in Path(f"/proc/{pid}/task").iterdir() for c in (task / "children").read_text().split()]


def _alive(pid: int) -> bool:
    """Whether any thread of ``pid`` still runs: a killed process's leader turns zombie before its other
    threads have exited, and its files (the run's ``.lock`` among them) are closed only when the last has."""
    try:
        tasks = list(Path(f"/proc/{pid}/task").iterdir())
    except OSError:
        return False
    return any(_thread_runs(task / "stat") for task in tasks)


def _thread_runs(stat: Path) -> bool:
    try:
        state = stat.read_text().rsplit(")", 1)[1].split()[0]
    except OSError:  # the thread has gone meanwhile
        return False
    return state not in ("Z", "X")  # a zombie has died, only its exit status is left


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="reads processes from Linux /proc")
def test_a_killed_sweep_takes_its_cell_with_it_and_a_rerun_resumes_the_run_from_the_checkpoint(tmp_path):
    subs, runs = tmp_path / "subs", tmp_path / "runs"
    args = ["--methods", "gt_sac", "--seeds", "0", "--holdout", "longstick", "--submissions", str(subs),
            "--runs", str(runs), "--repo", str(ROOT), "--method-args", *_short(300, 100)]  # fmt: skip
    proc = subprocess.Popen([sys.executable, "-m", "mqme_bench", "sweep", *args], cwd=ROOT,
                            start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip
    checkpoints = runs / "gt_sac__longstick__quick-custom__seed0" / "checkpoints"
    complete = "step-" + "?" * 10  # not step-<steps>.tmp, a checkpoint still being written
    deadline = time.monotonic() + 300
    while not any(checkpoints.glob(complete)) and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.05)
    children = _children(proc.pid)
    assert any(checkpoints.glob(complete)), "no checkpoint was complete before the kill"
    os.kill(proc.pid, signal.SIGKILL)  # the sweep alone, mid-run: its method process must die with it
    proc.wait()
    deadline = time.monotonic() + 10
    while any(map(_alive, children)) and time.monotonic() < deadline:
        time.sleep(0.05)
    orphans = [c for c in children if _alive(c)]
    with contextlib.suppress(ProcessLookupError):
        os.killpg(proc.pid, signal.SIGKILL)  # whatever the test itself left
    assert children and not orphans, f"the method processes {orphans} outlived their sweep"
    run = checkpoints.parent / "result.json"
    assert not run.exists() or read_result(run).status == "running", "an orphan finished the run"
    assert not (subs / "gt_sac__longstick__quick-custom" / "seed0").exists()
    cells = grid.cells(["gt_sac"], ["longstick"], [0], "quick", _short(300, 100))
    outcomes = grid.run(cells, submissions=subs, runs=runs, repo=ROOT, progress=False)
    assert [o.status for o in outcomes] == ["done"], [o.note for o in outcomes]
    result = read_result(subs / "gt_sac__longstick__quick-custom" / "seed0" / "result.json")
    assert result.status == "finished" and result.resumed_at and [p.step for p in result.curve][-1] == 300


@pytest.mark.slow
def test_the_ray_backend_runs_a_two_run_grid_on_a_local_ray(tmp_path):
    pytest.importorskip("ray")
    cells = grid.cells(["gt_sac"], ["longstick"], [0, 1], "quick", _short(100, 50))
    outcomes = grid.run(cells, submissions=tmp_path / "subs", runs=tmp_path / "runs", repo=ROOT,
                           backend="ray", progress=False)  # fmt: skip
    assert sorted(o.status for o in outcomes) == ["done", "done"], [o.note for o in outcomes]
    sub = validate(tmp_path / "subs" / "gt_sac__longstick__quick-custom", seeds=2)
    assert sorted(sub.results) == [0, 1]


def test_filing_a_run_commits_it_with_the_rebuilt_table_even_when_plots_go(tmp_path, tiny_board):
    repo = tmp_path / "repo"
    subs, out = repo / "leaderboard" / "submissions", repo / "leaderboard"
    shutil.copytree(tiny_board / "random__longstick__quick-custom", subs / "random__longstick__quick-custom")
    git = ["git", "-C", str(repo), "-c", "user.name=t", "-c", "user.email=t@t"]
    subprocess.run(["git", "init", "-q", str(repo)], check=True)
    build.build(subs, out)
    subprocess.run([*git, "add", "-A"], check=True)
    subprocess.run([*git, "commit", "-qm", "board"], check=True)
    assert any((out / "plots").iterdir())
    shutil.rmtree(subs / "random__longstick__quick-custom" / "seed4")  # no ranked row left: the plots go
    hook = grid.after_filing(subs, rebuild=out, commit=True)
    cell = grid.Cell("random", "longstick", 3, "quick", ("--protocol.total-steps", "100"))
    hook(cell, [subs / "random__longstick__quick-custom" / "seed3" / "result.json"])
    log = subprocess.run([*git, "log", "--oneline"], capture_output=True, text=True, check=True).stdout
    assert "Leaderboard sweep: random seed 3" in log.splitlines()[0]
    left = subprocess.run([*git, "status", "--porcelain", "--", "leaderboard/plots", "leaderboard/README.md"],
                          capture_output=True, text=True, check=True).stdout  # fmt: skip
    assert left == "" and not list(out.glob("plots/*.png"))


@pytest.mark.slow
def test_the_sweep_reproduces_the_committed_random_row_from_scratch(tmp_path):
    committed = ROOT / "leaderboard" / "submissions" / "random__mediumstick__quick"
    cells = grid.cells(["random"], ["mediumstick"], range(5), "quick")
    outcomes = grid.run(cells, submissions=tmp_path / "subs", runs=tmp_path / "runs", repo=ROOT, progress=False)
    assert [o.status for o in outcomes] == ["done"] * 5
    again = tmp_path / "subs" / "random__mediumstick__quick"
    assert (again / "manifest.json").read_bytes() == (committed / "manifest.json").read_bytes()
    for seed in range(5):
        old, new = (read_result(f / f"seed{seed}" / "result.json") for f in (committed, again))
        same = ("curve", "config", "embodiment", "reward", "method")
        assert [getattr(new, k) for k in same] == [getattr(old, k) for k in same]


@pytest.mark.slow
def test_a_method_file_of_ones_own_is_swept_and_filed_as_a_submission(tmp_path):
    repo, subs = tmp_path / "repo", tmp_path / "subs"
    (repo / "algorithms").mkdir(parents=True)
    shutil.copyfile(ROOT / "algorithms" / "pixel_distance.py", repo / "algorithms" / "my_pixels.py")
    assert grid.parse_methods("gt_sac,my_pixels", repo) == ["gt_sac", "my_pixels"]
    for bad in ("my_pixel", "My_Pixels", "my__pixels"):
        with pytest.raises(ValueError, match=r"--methods: unknown \['.*'\].*algorithms/<name>\.py"):
            grid.parse_methods(bad, repo)
    cells = grid.cells(["my_pixels"], ["longstick"], [0], "quick", _short(100, 50))
    assert cells[0].command()[:2] == ["python", "algorithms/my_pixels.py"]
    outcomes = grid.run(cells, submissions=subs, runs=tmp_path / "runs", repo=repo, progress=False)
    assert [o.status for o in outcomes] == ["done"], [o.note for o in outcomes]
    sub = validate(subs / "my_pixels__longstick__quick-custom", seeds=1)
    assert sub.manifest.method == "my_pixels" and sub.manifest.method_file["path"] == "algorithms/my_pixels.py"
    assert sub.manifest.description.startswith("Raw-pixel distance to the goal set")
    assert sub.results[0].method == "my_pixels"


@pytest.mark.slow
def test_a_method_file_of_ones_own_that_learns_no_reward_fails_with_what_is_missing(tmp_path):
    repo = tmp_path / "repo"
    (repo / "algorithms").mkdir(parents=True)
    shutil.copyfile(ROOT / "algorithms" / "gt_sac.py", repo / "algorithms" / "my_sac.py")
    cells = grid.cells(["my_sac"], ["longstick"], [0], "quick", _short(100, 50))
    [outcome] = grid.run(cells, submissions=tmp_path / "subs", runs=tmp_path / "runs", repo=repo, progress=False)
    assert outcome.status == "failed" and "finished without reward.onnx" in outcome.note
    assert not (tmp_path / "subs").exists() or not any((tmp_path / "subs").iterdir())


def test_seeds_stay_below_the_method_files_bound():
    from mqme_bench import protocol

    assert grid.MAX_SEED == protocol.MAX_SEED
    assert grid.parse_seeds("998-999") == [998, 999]
    for bad in ("0-100000000", "1000", "0-4,1000"):
        with pytest.raises(ValueError, match=r"in 0-999"):
            grid.parse_seeds(bad)


def test_a_cell_in_use_elsewhere_is_skipped_never_run_twice_or_failed(tmp_path, tiny_board):
    import fcntl

    runs, subs = tmp_path / "runs", tmp_path / "subs"
    common = {"submissions": subs, "runs": runs, "repo": ROOT, "progress": False}
    [cell] = grid.cells(["random"], ["longstick"], [0], "quick", _short(100, 50))
    with grid.cell_lock(runs / cell.name) as holder:  # another sweep is running the cell
        assert holder is None
        [outcome] = grid.run([cell], **common)
    assert outcome.status == "skipped" and outcome.note.startswith("in use by another sweep")
    with open(runs / cell.name / ".lock", "w") as lock:  # the method file, started by hand, is running it
        fcntl.flock(lock, fcntl.LOCK_EX)
        lock.write("process 4242")
        lock.flush()
        [outcome] = grid.run([cell], **common)
    assert outcome.status == "skipped" and outcome.note.startswith("in use by process 4242")
    assert not (runs / cell.name / "result.json").exists() and not subs.exists()  # nothing ran, nothing filed
    finished = tiny_board / "random__longstick__quick-custom" / "seed0" / "result.json"
    shutil.copyfile(finished, runs / cell.name / "result.json")  # the other process finished it
    [outcome] = grid.run([cell], **common)
    assert outcome.status == "done" and outcome.files["result.json"] == finished.read_bytes()


def test_reused_rewards_are_never_read_or_written_through_a_link(tmp_path):
    [cell] = grid.cells(["xrlhf"], ["longstick"], [0], "quick")
    rewards = tmp_path / "rewards"
    source = rewards / "xrlhf" / "longstick" / "quick" / "seed0"
    source.mkdir(parents=True)
    (source / "reward.json").write_text("{}")
    secret = tmp_path / "id_rsa"
    secret.write_text("not a reward")
    (source / "reward.onnx").symlink_to(secret)
    with pytest.raises(ValueError, match=r"--reuse-rewards: .*reward\.onnx: is a symbolic link"):
        grid.run([cell], submissions=tmp_path / "subs", runs=tmp_path / "runs", repo=ROOT,
                    reuse_rewards=rewards, progress=False)  # fmt: skip
    (source / "reward.onnx").unlink()
    (source / "reward.onnx").write_bytes(b"an artefact")
    out = tmp_path / "runs" / cell.name
    out.mkdir(parents=True)
    (out / "reward.onnx").symlink_to(tmp_path / "made-through-a-dangling-link")
    grid.seed_reward(cell, rewards, out)
    assert not (tmp_path / "made-through-a-dangling-link").exists()
    assert (out / "reward.onnx").read_bytes() == b"an artefact" and not (out / "reward.onnx").is_symlink()


def test_a_run_folder_that_is_a_link_fails_its_cell_not_the_sweep(tmp_path):
    (tmp_path / "runs").mkdir()
    (tmp_path / "elsewhere").mkdir()
    cells = grid.cells(["random"], ["longstick"], [0], "quick")
    (tmp_path / "runs" / cells[0].name).symlink_to(tmp_path / "elsewhere")
    [outcome] = grid.run(cells, submissions=tmp_path / "subs", runs=tmp_path / "runs", repo=ROOT, progress=False)
    assert outcome.status == "failed" and "a symbolic link, not a folder" in outcome.note
    assert not any((tmp_path / "elsewhere").iterdir())

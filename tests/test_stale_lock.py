"""A killed run's ``.lock`` in a finished seed folder: validate ignores it and says so; submit never packs it."""

from __future__ import annotations

import shutil
import tarfile
from pathlib import Path

import pytest

from mqme_bench.leaderboard.submission import RUN_LOCK, SubmissionError, pack, validate

ROOT = Path(__file__).resolve().parent.parent
COMMITTED = ROOT / "leaderboard" / "submissions" / "gt_sac__mediumstick__quick"


@pytest.fixture
def submission(tmp_path: Path) -> Path:
    out = tmp_path / COMMITTED.name
    shutil.copytree(COMMITTED, out)
    return out


def test_the_lock_name_is_the_one_runs_take():
    pytest.importorskip("torch")
    from mqme_bench.protocol.checkpoints import LOCK_FILE

    assert RUN_LOCK == LOCK_FILE


@pytest.mark.parametrize("held", [b"", b"process 4242"], ids=["killed-before-writing", "killed-while-running"])
def test_a_killed_runs_lock_is_ignored_and_said_to_be(submission, capsys, held):
    (submission / "seed2" / RUN_LOCK).write_bytes(held)
    sub = validate(submission, rescore=False)
    assert sorted(sub.results) == [0, 1, 2, 3, 4] and "seed2/.lock" not in sub.files
    assert len(sub.ignored) == 1 and sub.ignored[0].startswith("seed2/.lock: ignored, not packed")
    assert f"rm {submission / 'seed2' / RUN_LOCK}" in sub.ignored[0]
    assert "seed2/.lock: ignored" in capsys.readouterr().err


def test_submit_never_packs_a_lock(submission, tmp_path):
    (submission / "seed0" / RUN_LOCK).write_bytes(b"process 7")
    with tarfile.open(pack(submission, tmp_path / "s.tar.gz", rescore=False)) as tar:
        names = tar.getnames()
    assert f"{submission.name}/seed0/result.json" in names
    assert not [n for n in names if n.endswith(RUN_LOCK)]


@pytest.mark.parametrize("held", [b"my notes", b"process 1" + b" " * 100], ids=["other-text", "too-big"])
def test_a_lock_holding_anything_else_is_refused_saying_what_a_lock_is_and_how_to_remove_it(submission, held):
    (submission / "seed1" / RUN_LOCK).write_bytes(held)
    with pytest.raises(SubmissionError) as err:
        validate(submission, rescore=False)
    (problem,) = err.value.problems
    assert problem.startswith("seed1/.lock: unexpected file: .lock is a run's lock, holding 'process <pid>' or nothing")
    assert f"(`rm {submission / 'seed1' / RUN_LOCK}`)" in problem


def test_a_lock_beside_the_manifest_is_still_an_unexpected_file(submission):
    (submission / RUN_LOCK).write_bytes(b"")  # runs write in their seed folders only
    with pytest.raises(SubmissionError, match=r"\.lock: unexpected file: a submission holds seed<k>/ folders"):
        validate(submission, rescore=False)


def test_a_linked_lock_is_refused_as_a_link(submission, tmp_path):
    (tmp_path / "elsewhere").write_bytes(b"")
    (submission / "seed3" / RUN_LOCK).symlink_to(tmp_path / "elsewhere")
    with pytest.raises(SubmissionError, match=r"seed3/\.lock: is a symbolic link"):
        validate(submission, rescore=False)

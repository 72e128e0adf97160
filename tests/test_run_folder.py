"""A run folder is the run's own: links never redirect its writes, no lock outlives the run, disk errors are named."""

from __future__ import annotations

import errno
import os
import re
from pathlib import Path

import pytest
import torch
from conftest import TINY_PROTOCOL as TINY

from mqme_bench import protocol


@pytest.fixture(autouse=True, scope="module")
def one_torch_thread():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def _run(out: Path, **kwargs):
    return protocol.run("test", None, config=TINY, out_dir=out, embodiment="longstick", device="cpu", progress=False,
                        **kwargs)  # fmt: skip


def _tree(folder: Path) -> list[tuple[str, bytes | None]]:
    """Every path under ``folder`` with its bytes (None for a folder)."""
    return sorted((str(p.relative_to(folder)), None if p.is_dir() else p.read_bytes()) for p in folder.rglob("*"))


def test_a_lock_that_is_a_symbolic_link_is_refused_and_its_target_never_truncated(tmp_path):
    target = tmp_path / "precious.txt"
    target.write_text("not to be truncated")
    out = tmp_path / "run"
    out.mkdir()
    (out / ".lock").symlink_to(target)
    with pytest.raises(ValueError, match=re.escape(f"{out / '.lock'} is a symbolic link")):
        _run(out)
    assert target.read_text() == "not to be truncated" and not (out / "result.json").exists()


def test_a_lock_that_is_a_hard_link_is_refused_and_its_other_name_never_truncated(tmp_path):
    target = tmp_path / "precious.txt"
    target.write_text("not to be truncated")
    out = tmp_path / "run"
    out.mkdir()
    os.link(target, out / ".lock")
    with pytest.raises(ValueError, match=re.escape(f"{out / '.lock'} is a hard link")):
        _run(out)
    assert target.read_text() == "not to be truncated"


@pytest.mark.parametrize("name", ["checkpoints", "tb", "videos", "wandb"])
def test_an_output_folder_that_is_a_symbolic_link_is_refused_and_its_target_left_as_it_was(tmp_path, name):
    target = tmp_path / "elsewhere"
    (target / "step-0000000100").mkdir(parents=True)
    (target / "step-0000000100" / "state.json").write_text("{}")
    (target / "step-0000000200.tmp").mkdir()  # what a run removes as an interrupted checkpoint write
    (target / ".eval.tmp.mp4").write_bytes(b"what a run removes as an interrupted video")
    before = _tree(target)
    out = tmp_path / "run"
    out.mkdir()
    (out / name).symlink_to(target, target_is_directory=True)
    with pytest.raises(ValueError, match=re.escape(f"{out / name} is a symbolic link")):
        _run(out, capture_video=True)
    assert _tree(target) == before and not (out / "result.json").exists()


def test_no_lock_is_left_in_the_folder_of_a_finished_or_failed_run(tmp_path):
    _run(tmp_path / "finished")
    assert not (tmp_path / "finished" / ".lock").exists()

    def crash(step: int) -> None:
        raise RuntimeError("killed")

    with pytest.raises(RuntimeError, match="killed"):
        _run(tmp_path / "failed", on_step=crash)
    assert not (tmp_path / "failed" / ".lock").exists()


def test_a_lock_left_by_a_killed_run_is_taken_over(tmp_path):
    (tmp_path / ".lock").write_text("process 999999999")  # the operating system dropped its hold
    assert _run(tmp_path).status == "finished" and not (tmp_path / ".lock").exists()


@pytest.mark.skipif(not Path("/proc/self/mem").is_file(), reason="reading /proc/self/mem at 0 is an EIO on Linux")
def test_a_disk_error_reading_result_json_is_reported_as_one_naming_the_file(tmp_path):
    (tmp_path / "result.json").symlink_to("/proc/self/mem")  # a regular file whose read fails with EIO
    (tmp_path / "checkpoints" / "step-0000000100").mkdir(parents=True)
    with pytest.raises(OSError) as raised:
        _run(tmp_path)
    assert raised.value.errno == errno.EIO
    assert str(tmp_path / "result.json") in str(raised.value) and "overwrite" not in str(raised.value)
    assert (tmp_path / "checkpoints" / "step-0000000100").is_dir()  # nothing was changed

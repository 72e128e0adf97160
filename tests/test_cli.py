"""The command line: listing envs, recording a rollout, dataset commands' errors.

Commands run through ``mqme_bench.cli.main`` in this process; ``python -m mqme_bench`` is run once as a
subprocess, as a user types it.
"""

from __future__ import annotations

import os
import subprocess
import sys
from dataclasses import dataclass

import imageio.v3 as iio
import pytest

from mqme_bench.cli import main


@dataclass
class Done:
    """What a command left: its exit status and what it printed."""

    returncode: int
    stdout: str
    stderr: str


@pytest.fixture
def cli(capsys: pytest.CaptureFixture[str]):
    """``cli(*args)``: ``mqme-bench *args`` in this process (an exit through ``SystemExit`` is its status)."""

    def run(*args: str) -> Done:
        capsys.readouterr()
        code, message = 0, ""
        try:
            code = main(list(args))
        except SystemExit as exit_:  # as the interpreter exits: a message is printed, with status 1
            code, message = (exit_.code, "") if exit_.code is None or isinstance(exit_.code, int) else (1, exit_.code)
        out = capsys.readouterr()
        return Done(code or 0, out.out, out.err + (f"{message}\n" if message else ""))

    return run


def test_envs_lists_the_four_environments(cli):
    out = cli("envs")
    assert out.returncode == 0
    assert [line.split()[0] for line in out.stdout.splitlines()] == [
        "MQME-Sweep-Gripper-v0",
        "MQME-Sweep-ShortStick-v0",
        "MQME-Sweep-MediumStick-v0",
        "MQME-Sweep-LongStick-v0",
    ]


def test_render_records_a_rollout_and_prints_its_return(tmp_path, cli):
    out_path = tmp_path / "rollout.gif"
    out = cli(
        "render",
        "MQME-Sweep-LongStick-v0",
        "--out",
        str(out_path),
        "--policy",
        "forward",
        "--layout",
        "demo",
        "--size",
        "64",
    )
    assert out.returncode == 0, out.stderr
    assert "over 50 steps" in out.stdout
    assert "blocks in goal at the end: 3/3" in out.stdout  # the long stick sweeps all three demo blocks in
    frames = iio.imread(out_path)  # (GIF writers merge identical consecutive frames)
    assert frames.shape[1:] == (64, 64, 3) and len(frames) > 10


def test_render_rejects_an_unknown_video_format(tmp_path, cli):
    out = cli("render", "MQME-Sweep-LongStick-v0", "--out", str(tmp_path / "x.avi"))
    assert out.returncode != 0 and ".mp4 or .gif" in out.stderr


def test_dataset_commands_explain_missing_data(tmp_path, cli, monkeypatch):
    monkeypatch.setenv("MQME_DATA_DIR", str(tmp_path))
    out = cli("dataset", "verify", "mqme-sweep-v0")
    assert out.returncode == 2
    assert str(tmp_path) in out.stderr and "mqme-bench dataset build mqme-sweep-v0" in out.stderr
    out = cli("dataset", "verify", "nope-v0")
    assert out.returncode == 2 and "known datasets" in out.stderr


def test_the_readme_rollout_shows_the_expert_sweeping_all_three_blocks(tmp_path, cli):
    out = cli("render", "MQME-Sweep-MediumStick-v0", "--out", str(tmp_path / "rollout.gif"), "--size", "64")
    assert out.returncode == 0, out.stderr
    assert "blocks in goal at the end: 3/3" in out.stdout


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["experts", "--episodes", "0"], "must be >= 1, got 0"),
        (["experts", "--episodes", "-3"], "must be >= 1, got -3"),
        (["render", "MQME-Sweep-LongStick-v0", "--seed", "-1"], "must be >= 0, got -1"),
    ],
)
def test_bad_counts_and_seeds_get_one_line_errors(argv, message, capsys):
    with pytest.raises(SystemExit):
        main(argv)
    assert message in capsys.readouterr().err


def test_an_unwritable_output_fails_before_the_rollout(tmp_path):
    folder = tmp_path / "looks-like.gif"
    folder.mkdir()
    with pytest.raises(SystemExit, match="is a folder"):
        main(["render", "MQME-Sweep-LongStick-v0", "--out", str(folder)])
    with pytest.raises(SystemExit, match="cannot be written"):
        main(["render", "MQME-Sweep-LongStick-v0", "--out", str(tmp_path / ("x" * 300 + ".gif"))])


def test_python_dash_m_runs_the_command_line():
    top = subprocess.run([sys.executable, "-m", "mqme_bench", "--help"], capture_output=True, text=True)
    assert top.returncode == 0 and "usage: mqme-bench" in top.stdout


def test_every_help_shows_its_defaults(cli):
    sweep = cli("sweep", "--help")
    assert sweep.returncode == 0 and "(default: 0-4)" in sweep.stdout and "(default: quick)" in sweep.stdout
    render = cli("render", "--help")
    assert "(default: rollout.gif)" in render.stdout and "(default: 0)" in render.stdout


def test_reward_metrics_takes_no_progress_like_every_other_command():
    from mqme_bench.cli import build_parser

    args = build_parser().parse_args(["reward-metrics", "reward.onnx", "--no-progress"])
    assert args.no_progress is True


def test_an_mp4_without_the_video_extra_is_a_one_line_error_before_the_rollout(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "imageio_ffmpeg", None)  # makes `import imageio_ffmpeg` raise ImportError
    monkeypatch.setitem(sys.modules, "av", None)
    with pytest.raises(SystemExit, match=r'pip install "mqme-bench\[video\]"'):
        main(["render", "MQME-Sweep-LongStick-v0", "--out", str(tmp_path / "r.mp4")])
    assert not list(tmp_path.iterdir())


def test_a_rollout_video_is_written_with_the_umasks_permissions(tmp_path):
    old = os.umask(0o027)
    try:
        main(["render", "MQME-Sweep-LongStick-v0", "--out", str(tmp_path / "r.gif"), "--size", "32"])
    finally:
        os.umask(old)
    assert (tmp_path / "r.gif").stat().st_mode & 0o777 == 0o640

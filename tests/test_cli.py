"""The command line: listing envs, recording a rollout, dataset commands' errors."""

from __future__ import annotations

import os
import subprocess
import sys

import imageio.v3 as iio
import pytest


def _cli(*args: str, env: dict | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "mqme_bench.cli", *args], capture_output=True, text=True, env=env)


def test_envs_lists_the_four_environments():
    out = _cli("envs")
    assert out.returncode == 0
    assert [line.split()[0] for line in out.stdout.splitlines()] == [
        "MQME-Sweep-Gripper-v0",
        "MQME-Sweep-ShortStick-v0",
        "MQME-Sweep-MediumStick-v0",
        "MQME-Sweep-LongStick-v0",
    ]


def test_render_records_a_rollout_and_prints_its_return(tmp_path):
    out_path = tmp_path / "rollout.gif"
    out = _cli(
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


def test_render_rejects_an_unknown_video_format(tmp_path):
    out = _cli("render", "MQME-Sweep-LongStick-v0", "--out", str(tmp_path / "x.avi"))
    assert out.returncode != 0 and ".mp4 or .gif" in out.stderr


def test_dataset_commands_explain_missing_data(tmp_path):
    import os

    env = {**os.environ, "MQME_DATA_DIR": str(tmp_path)}
    out = _cli("dataset", "verify", "mqme-sweep-v0", env=env)
    assert out.returncode == 2
    assert str(tmp_path) in out.stderr and "mqme-bench dataset build mqme-sweep-v0" in out.stderr
    out = _cli("dataset", "verify", "nope-v0", env=env)
    assert out.returncode == 2 and "known datasets" in out.stderr


def test_the_readme_rollout_shows_the_expert_sweeping_all_three_blocks(tmp_path):
    out = _cli("render", "MQME-Sweep-MediumStick-v0", "--out", str(tmp_path / "rollout.gif"), "--size", "64")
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
    from mqme_bench.cli import main

    with pytest.raises(SystemExit):
        main(argv)
    assert message in capsys.readouterr().err


def test_an_unwritable_output_fails_before_the_rollout(tmp_path):
    from mqme_bench.cli import main

    folder = tmp_path / "looks-like.gif"
    folder.mkdir()
    with pytest.raises(SystemExit, match="is a folder"):
        main(["render", "MQME-Sweep-LongStick-v0", "--out", str(folder)])
    with pytest.raises(SystemExit, match="cannot be written"):
        main(["render", "MQME-Sweep-LongStick-v0", "--out", str(tmp_path / ("x" * 300 + ".gif"))])


def test_python_dash_m_runs_the_command_line_and_every_help_shows_its_defaults():
    top = subprocess.run([sys.executable, "-m", "mqme_bench", "--help"], capture_output=True, text=True)
    assert top.returncode == 0 and "usage: mqme-bench" in top.stdout
    sweep = subprocess.run([sys.executable, "-m", "mqme_bench", "sweep", "--help"], capture_output=True, text=True)
    assert "(default: 0-4)" in sweep.stdout and "(default: quick)" in sweep.stdout
    render = _cli("render", "--help")
    assert "(default: rollout.gif)" in render.stdout and "(default: 0)" in render.stdout


def test_reward_metrics_takes_no_progress_like_every_other_command():
    from mqme_bench.cli import build_parser

    args = build_parser().parse_args(["reward-metrics", "reward.onnx", "--no-progress"])
    assert args.no_progress is True


def test_an_mp4_without_the_video_extra_is_a_one_line_error_before_the_rollout(tmp_path, monkeypatch):
    from mqme_bench.cli import main

    monkeypatch.setitem(sys.modules, "imageio_ffmpeg", None)  # makes `import imageio_ffmpeg` raise ImportError
    monkeypatch.setitem(sys.modules, "av", None)
    with pytest.raises(SystemExit, match=r'pip install "mqme-bench\[video\]"'):
        main(["render", "MQME-Sweep-LongStick-v0", "--out", str(tmp_path / "r.mp4")])
    assert not list(tmp_path.iterdir())


def test_a_rollout_video_is_written_with_the_umasks_permissions(tmp_path):
    from mqme_bench.cli import main

    old = os.umask(0o027)
    try:
        main(["render", "MQME-Sweep-LongStick-v0", "--out", str(tmp_path / "r.gif"), "--size", "32"])
    finally:
        os.umask(old)
    assert (tmp_path / "r.gif").stat().st_mode & 0o777 == 0o640

"""The command line: listing envs, recording a rollout, dataset commands' errors."""

from __future__ import annotations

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

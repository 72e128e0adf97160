"""The flags every method file shares: bad values get tyro's error, the device must exist, bars only where asked."""

from __future__ import annotations

import io
from dataclasses import dataclass, field, replace

import pytest
import torch

from mqme_bench import method, protocol
from mqme_bench.protocol import PAPER, ProtocolConfig

TINY = replace(
    PAPER,
    name="tiny",
    total_steps=100,
    learning_starts=50,
    buffer_size=1000,
    batch_size=16,
    hidden_sizes=(16, 16),
    learning_rate=1e-3,
    eval_every=100,
    eval_episodes=2,
    checkpoint_every=100,
)
MISSING_GPU = f"cuda:{torch.cuda.device_count() if torch.cuda.is_available() else 0}"
"""A CUDA device this machine lacks."""


@dataclass
class Args:
    """A method file's ``Args`` with no arguments of its own."""

    run: method.Run = field(default_factory=method.RunArgs)
    protocol: ProtocolConfig = protocol.QUICK


class Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--seed", "5000"], "--seed must lie in [0, 1000), got 5000"),
        (["--seed", "-1"], "--seed must lie in [0, 1000), got -1"),
        (["--exp-name", ""], "--exp-name '' must be letters, digits and _ . + -"),
        (["--exp-name", "a/b"], "--exp-name 'a/b' must be letters, digits and _ . + -"),
        (["--torch-threads", "0"], "--torch-threads must be >= 1, got 0"),
    ],
)
def test_a_bad_shared_flag_gets_tyros_error_and_exit_status_2_as_any_bad_flag(argv, message, capsys):
    with pytest.raises(SystemExit) as exited:
        method.parse_args(Args, argv=argv)
    assert exited.value.code == 2
    flat = " ".join(capsys.readouterr().err.replace("│", " ").split())
    assert "Error parsing run:" in flat and message in flat


def test_an_empty_exp_name_is_refused_not_replaced_by_the_default():
    with pytest.raises(ValueError, match="--exp-name '' must be"):
        method.RunArgs(exp_name="")


def test_a_device_this_machine_lacks_is_refused_by_name_before_anything_runs(tmp_path):
    with pytest.raises(ValueError, match=rf"device '{MISSING_GPU}' is not available: this machine has \d+ CUDA"):
        protocol.run("test", None, config=TINY, out_dir=tmp_path / "run", embodiment="longstick",
                     device=MISSING_GPU, progress=False)  # fmt: skip
    args = Args(run=method.RunArgs(device=MISSING_GPU, out_dir=tmp_path / "method", progress=False), protocol=TINY)
    with pytest.raises(ValueError, match=rf"device '{MISSING_GPU}' is not available"):
        method.run_method(args, None, file="gt_sac.py")
    assert not (tmp_path / "run").exists() and not (tmp_path / "method").exists()


@pytest.mark.parametrize("device", ["gpu", "meta", "cuda:x"])
def test_a_device_the_protocol_cannot_run_on_is_refused_by_name(device):
    with pytest.raises(ValueError, match=f"device '{device}'"):
        protocol.resolve_device(device)


def test_auto_and_cpu_are_devices_everywhere():
    assert protocol.resolve_device("cpu") == "cpu"
    assert protocol.resolve_device("auto") == ("cuda" if torch.cuda.is_available() else "cpu")


@pytest.mark.parametrize(
    ("argv", "terminal", "env", "shown"),
    [
        ([], False, None, False),  # a log file or a pipe: no bars
        ([], True, None, True),
        ([], False, "1", True),
        ([], True, "0", False),
        (["--progress"], False, None, True),  # asked for on the command line
        (["--no-progress"], True, "1", False),
    ],
)
def test_progress_bars_are_drawn_on_a_terminal_or_when_asked(argv, terminal, env, shown, monkeypatch):
    monkeypatch.setattr("sys.stderr", Terminal() if terminal else io.StringIO())
    if env is None:
        monkeypatch.delenv("MQME_PROGRESS", raising=False)
    else:
        monkeypatch.setenv("MQME_PROGRESS", env)
    assert method.parse_args(Args, argv=argv).run.progress is shown

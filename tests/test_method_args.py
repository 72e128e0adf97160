"""The flags every method file shares: bad values get tyro's error, the device must exist, bars only where asked;
the presets (``paper``, ``smoke``) and the folder a reward lives in."""

from __future__ import annotations

import importlib.util
import io
import shutil
import sys
from dataclasses import dataclass, field, replace
from pathlib import Path

import pytest
import torch
from conftest import TINY_PROTOCOL as TINY
from torch import nn

from mqme_bench import data, method, protocol
from mqme_bench.protocol import SMOKE, ProtocolConfig
from mqme_bench.results import DatasetUsed, LabelsUsed, read_result, write_result

MISSING_GPU = f"cuda:{torch.cuda.device_count() if torch.cuda.is_available() else 0}"
"""A CUDA device this machine lacks."""


@dataclass
class Args:
    """A method file's ``Args`` with no arguments of its own."""

    run: method.Run = field(default_factory=method.RunArgs)
    protocol: ProtocolConfig = protocol.QUICK


@dataclass
class Learned:
    """A method file's ``Args`` with a reward to learn and budget fields of the usual names."""

    run: method.Run = field(default_factory=method.RunArgs)
    protocol: ProtocolConfig = protocol.QUICK
    stage: method.Stage = "all"
    iterations: int = 800
    n_pairs: int = 5000
    lr: float = 1e-3


class Brightness(nn.Module):
    """A reward learned from nothing: the mean pixel value of each frame."""

    def forward(self, frames: torch.Tensor) -> torch.Tensor:
        return frames.float().mean(dim=(1, 2, 3)) / 255.0


def learn_brightness(args: Learned, device: str) -> method.LearnedReward:
    held_out = args.run.embodiment
    params = {"held_out": held_out, "embodiments": list(data.training_embodiments(held_out))}
    return method.LearnedReward(
        module=Brightness(),
        frame_size=16,
        kind="scalar",
        datasets=[DatasetUsed(data.MQME_DATASET, "train")],
        labels=[LabelsUsed("preferences", args.n_pairs, params)],
        images=args.iterations,
    )


def run_brightness(*argv: str) -> method.Result:
    args = method.parse_args(Learned, argv=["--embodiment", "longstick", "--no-progress", *argv])
    return method.run_method(args, learn_brightness, file=__file__, name="brightness")


ALGORITHMS = Path(__file__).resolve().parent.parent / "algorithms"
PRESET_FOLDER = Path("runs") / "brightness__longstick__smoke__seed0"


@pytest.fixture(scope="module")
def smoke_reward(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A checkout-like folder whose ``runs/`` holds brightness's reward, learned with ``--config smoke``."""
    root = tmp_path_factory.mktemp("checkout")
    with pytest.MonkeyPatch.context() as patch:
        patch.chdir(root)
        run_brightness("--config", "smoke", "--stage", "reward")
    return root


@pytest.fixture
def checkout(smoke_reward: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A copy of ``smoke_reward``, the working directory of the test."""
    shutil.copytree(smoke_reward, tmp_path, dirs_exist_ok=True)
    monkeypatch.chdir(tmp_path)
    return tmp_path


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


def test_the_smoke_preset_cuts_sac_and_the_reward_fields_a_method_has():
    args = method.parse_args(Learned, argv=["--config", "smoke"])
    assert args.protocol == SMOKE and args.run.config == "smoke"
    assert (args.iterations, args.n_pairs, args.lr) == (3, 50, 1e-3)
    assert method.parse_args(Args, argv=["--config", "smoke"]).protocol == SMOKE  # no fields of its own: SAC only
    quick = method.parse_args(Learned, argv=[])
    assert quick.protocol == protocol.QUICK and (quick.iterations, quick.n_pairs) == (800, 5000)


def test_a_methods_own_smoke_overrides_come_after_the_librarys_and_flags_beat_every_preset():
    args = method.parse_args(Learned, smoke={"iterations": 2, "lr": 0.5}, argv=["--config", "smoke"])
    assert (args.iterations, args.n_pairs, args.lr) == (2, 50, 0.5)
    args = method.parse_args(Learned, smoke={"iterations": 2}, argv=["--config", "smoke", "--iterations", "7"])
    assert args.iterations == 7
    assert method.parse_args(Learned, smoke={"iterations": 2}, argv=["--config", "paper"]).iterations == 800


@pytest.mark.parametrize("preset", ["paper", "smoke"])
def test_preset_overrides_naming_no_field_are_refused_under_every_config(preset):
    with pytest.raises(TypeError, match=rf"{preset} overrides name no field of Learned: \['epochs'\]"):
        method.parse_args(Learned, **{preset: {"epochs": 1}}, argv=[])


@pytest.mark.parametrize("file", sorted(ALGORITHMS.glob("*.py")), ids=lambda p: p.stem)
def test_every_method_file_takes_the_smoke_preset(file, monkeypatch):
    spec = importlib.util.spec_from_file_location(f"method_file_{file.stem}", file)
    module = importlib.util.module_from_spec(spec)
    monkeypatch.setitem(sys.modules, spec.name, module)  # tyro resolves the annotations through it
    spec.loader.exec_module(module)
    args_type = module.Args
    args = method.parse_args(args_type, argv=["--config", "smoke"])
    assert args.protocol == SMOKE
    for name, value in method.SMOKE_METHOD_ARGS.items():
        assert getattr(args, name, value) == value


def test_a_reward_is_learned_in_its_presets_folder_and_records_the_presets_config(smoke_reward):
    record = read_result(smoke_reward / PRESET_FOLDER / method.REWARD_RESULT_FILE)
    assert ProtocolConfig.from_dict(record.config) == SMOKE
    assert record.method_args == {"iterations": 3, "n_pairs": 50, "lr": 1e-3}
    assert sorted(p.name for p in (smoke_reward / PRESET_FOLDER).iterdir()) == ["reward.json", "reward.onnx"]


def test_an_rl_stage_with_protocol_flags_trains_on_the_reward_of_its_preset(checkout):
    result = run_brightness("--config", "smoke", "--stage", "rl", "--protocol.total-steps", "150")
    record = read_result(PRESET_FOLDER / method.REWARD_RESULT_FILE)
    assert result.config["name"] == "smoke-custom" and result.reward == record.reward
    assert read_result(Path("runs") / "brightness__longstick__smoke-custom__seed0" / "result.json") == result
    assert not (PRESET_FOLDER / "result.json").exists()


def test_an_rl_stage_without_a_reward_names_the_folder_holding_one_and_out_dir(checkout):
    with pytest.raises(ValueError, match="elsewhere holds no learned reward") as err:
        run_brightness("--config", "smoke", "--stage", "rl", "--out-dir", "elsewhere")
    assert f"a reward learned for this run is in {PRESET_FOLDER}: use it with --out-dir {PRESET_FOLDER}" in str(
        err.value
    )
    with pytest.raises(ValueError, match="brightness__longstick__quick__seed0 holds no learned reward") as err:
        run_brightness("--stage", "rl")  # quick's reward: smoke's is another preset's, not offered
    assert "use it with" not in str(err.value) and "--out-dir" in str(err.value)


@pytest.mark.parametrize(
    ("argv", "differ"),
    [
        (["--config", "smoke", "--iterations", "5"], "--iterations 3 (this run: 5)"),
        (["--config", "smoke", "--seed", "1"], "--seed 0 (this run: 1)"),
        (["--config", "quick", "--iterations", "3", "--n-pairs", "50"], "--config 'smoke' (this run: 'quick')"),
    ],
)
def test_the_rl_stage_refuses_a_reward_learned_with_other_reward_settings(checkout, argv, differ):
    with pytest.raises(ValueError, match="holds the reward of another run") as err:
        run_brightness(*argv, "--stage", "rl", "--out-dir", str(PRESET_FOLDER))
    assert f"(learned with {differ})" in str(err.value)


def test_a_reward_recorded_under_a_custom_config_serves_its_preset(checkout):
    """The rule for folders made before rewards were keyed on the preset: ``smoke-custom`` is ``smoke``."""
    path = PRESET_FOLDER / method.REWARD_RESULT_FILE
    record = read_result(path)
    write_result(replace(record, config={**record.config, "name": "smoke-custom", "total_steps": 200}), path, True)
    result = run_brightness("--config", "smoke", "--stage", "rl", "--out-dir", str(PRESET_FOLDER))
    assert result.config["name"] == "smoke" and result.reward == record.reward

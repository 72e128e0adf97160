"""The RL stage records the metrics ``reward.json`` holds for its artefact instead of scoring the reward again.

Reused only for the very artefact (its sha256, else the stage refuses to train) scored on the same
test demos (their dataset id, else the artefact is scored on the RL stage's own).
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass, field, replace
from pathlib import Path

import pytest
import torch
from torch import nn

from mqme_bench import data, method, protocol
from mqme_bench.protocol import ProtocolConfig
from mqme_bench.results import DatasetUsed, LabelsUsed, read_result, write_result
from mqme_bench.rewards import ArtefactError

FOLDER = Path("runs") / "brightness__longstick__smoke__seed0"


@dataclass
class Args:
    run: method.Run = field(default_factory=method.RunArgs)
    protocol: ProtocolConfig = protocol.QUICK
    stage: method.Stage = "all"
    iterations: int = 800
    n_pairs: int = 5000


class Brightness(nn.Module):
    """A reward learned from nothing: the mean pixel value of each frame."""

    def forward(self, frames: torch.Tensor) -> torch.Tensor:
        return frames.float().mean(dim=(1, 2, 3)) / 255.0


def learn_brightness(args: Args, device: str) -> method.LearnedReward:
    return method.LearnedReward(
        module=Brightness(),
        frame_size=16,
        kind="scalar",
        datasets=[DatasetUsed(data.MQME_DATASET, "train")],
        labels=[LabelsUsed("preferences", args.n_pairs, {"held_out": args.run.embodiment})],
        images=args.iterations,
    )


def run_brightness(stage: str) -> method.Result:
    argv = ["--config", "smoke", "--embodiment", "longstick", "--no-progress", "--stage", stage]
    return method.run_method(method.parse_args(Args, argv=argv), learn_brightness, file=__file__, name="brightness")


@pytest.fixture(scope="module")
def learned(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A checkout-like folder whose ``runs/`` holds brightness's reward and its ``reward.json``."""
    root = tmp_path_factory.mktemp("checkout")
    with pytest.MonkeyPatch.context() as patch:
        patch.chdir(root)
        run_brightness("reward")
    return root


@pytest.fixture
def checkout(learned: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    shutil.copytree(learned, tmp_path, dirs_exist_ok=True)
    monkeypatch.chdir(tmp_path)
    return tmp_path


def no_scoring(*args, **kwargs):
    raise AssertionError("the reward was scored again")


def test_the_rl_stage_records_the_metrics_of_reward_json_without_scoring_the_artefact_again(checkout, monkeypatch):
    record = read_result(FOLDER / method.REWARD_RESULT_FILE)
    assert record.reward_metrics is not None
    monkeypatch.setattr("mqme_bench.protocol.runs.score_reward", no_scoring)
    monkeypatch.setattr("mqme_bench.method.reward_metrics", no_scoring)
    result = run_brightness("rl")
    assert result.reward_metrics == record.reward_metrics
    assert result.reward == record.reward and read_result(FOLDER / "result.json") == result


def test_an_artefact_that_is_not_the_one_reward_json_scored_is_refused_not_trained_on(checkout, monkeypatch):
    path = FOLDER / method.REWARD_RESULT_FILE
    record = read_result(path)
    write_result(replace(record, reward=replace(record.reward, artefact_sha256="0" * 64)), path, overwrite=True)
    monkeypatch.setattr("mqme_bench.protocol.runs.score_reward", no_scoring)
    with pytest.raises(ArtefactError, match=r"reward.onnx is not the artefact reward.json describes \(sha256\)"):
        run_brightness("rl")
    assert not (FOLDER / "result.json").exists()


def test_metrics_recorded_for_other_test_demos_are_not_taken_for_these(checkout):
    path = FOLDER / method.REWARD_RESULT_FILE
    record = read_result(path)
    other = tuple(d if d.role != "test_demos" else replace(d, id="mqme-other-v0") for d in record.datasets)
    forged = replace(record.reward_metrics, kendall_tau=-1.0)
    write_result(replace(record, datasets=other, reward_metrics=forged), path, overwrite=True)
    result = run_brightness("rl")
    assert result.reward_metrics == record.reward_metrics

"""Subprocess smoke runs of every ``algorithms/*.py`` with a tiny budget, from the command line a user types."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mqme_bench import data
from mqme_bench.metrics import reward_metrics
from mqme_bench.results import read_result
from mqme_bench.rewards import load_reward

ALGORITHMS = Path(__file__).resolve().parent.parent / "algorithms"
TINY_SAC = [
    "--embodiment", "longstick",
    "--protocol.total-steps", "100",
    "--protocol.learning-starts", "50",
    "--protocol.batch-size", "16",
    "--protocol.hidden-sizes", "16", "16",
    "--protocol.eval-every", "50",
    "--protocol.eval-episodes", "2",
    "--protocol.checkpoint-every", "50",
    "--torch-threads", "1",
    "--no-progress",
]  # fmt: skip
LEARNED = {
    "xirl": ("xirl.py", []),
    "xirl_mixed": ("xirl.py", ["--data", "mqme"]),
    "goal_classifier": ("goal_classifier.py", []),
    "xrlhf": ("xrlhf.py", ["--n-pairs", "50"]),
    "xprefs": ("xprefs.py", ["--n-pairs", "50", "--goal", "goalset"]),
    "xtriplets": ("xtriplets.py", []),
    "xirl_buckets": ("xirl_buckets.py", []),
    "pixel_distance": ("pixel_distance.py", []),
    "nearest_goal": ("null_rewards.py", ["--kind", "nearest_goal"]),
    "untrained_distance": ("null_rewards.py", ["--kind", "untrained_distance"]),
    "untrained_scalar": ("null_rewards.py", ["--kind", "untrained_scalar"]),
}
NO_ITERATIONS = {"pixel_distance", "nearest_goal", "untrained_distance", "untrained_scalar"}


def _run(script: str, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, str(ALGORITHMS / script), *args], capture_output=True, text=True, timeout=600, check=False
    )


@pytest.fixture(scope="session")
def built() -> None:
    """Both datasets, built once (a lock file keeps parallel workers from building twice)."""
    data.load_or_build(data.MQME_DATASET, split="test", embodiments=["longstick"], progress=False)
    data.load_or_build(data.EXPERT_DATASET, split="test", embodiments=["longstick"], progress=False)


def test_gt_sac_trains_with_a_tiny_budget_and_writes_its_result(tmp_path):
    done = _run("gt_sac.py", *TINY_SAC, "--seed", "1", "--out-dir", str(tmp_path))
    assert done.returncode == 0, done.stderr
    result = read_result(tmp_path / "result.json")
    assert result.method == "gt_sac" and result.seed == 1 and result.reward.kind == "ground_truth"
    assert result.config["name"] == "quick-custom" and [p.step for p in result.curve] == [0, 50, 100]
    assert result.method_file is not None and result.method_file.path.endswith("gt_sac.py")
    assert "eval_score" in done.stdout


def test_every_protocol_field_is_a_flag_with_its_docstring():
    done = _run("gt_sac.py", "--help")
    assert done.returncode == 0 and "the held-out embodiment" in done.stdout
    from dataclasses import fields

    from mqme_bench.protocol import ProtocolConfig

    for f in fields(ProtocolConfig):
        flag = f"--protocol.{f.name.replace('_', '-')}"
        assert (flag in done.stdout) == (f.name != "name"), flag
    assert "Adam learning rate of the actor" in done.stdout


def test_paper_preset_shows_the_paper_defaults_for_the_embodiment():
    done = _run("gt_sac.py", "--config", "paper", "--embodiment", "longstick", "--help")
    assert done.returncode == 0
    flat = " ".join(done.stdout.split())
    assert "(default: 75000)" in flat and "(default: 1024 1024)" in flat


def test_a_config_the_protocol_refuses_exits_with_the_flag_to_change(tmp_path):
    done = _run("gt_sac.py", "--protocol.eval-every", "300", "--out-dir", str(tmp_path))
    assert done.returncode != 0 and "Traceback" not in done.stderr
    flat = " ".join(done.stderr.replace("│", " ").split())
    assert "Error parsing protocol: total_steps (50000) must be a multiple of eval_every (300)" in flat


def test_random_policy_writes_the_reference_result(tmp_path):
    done = _run("random_policy.py", "--embodiment", "longstick", "--out-dir", str(tmp_path))
    assert done.returncode == 0, done.stderr
    result = read_result(tmp_path / "result.json")
    assert result.method == "random" and result.reward.kind == "none" and len(result.curve) == 1


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(LEARNED))
def test_each_method_learns_a_portable_reward_then_trains_sac_with_it(name, built, tmp_path):
    script, extra = LEARNED[name]
    budget = [] if name in NO_ITERATIONS else ["--iterations", "3"]
    common = [*TINY_SAC, *budget, "--out-dir", str(tmp_path), *extra]
    done = _run(script, *common, "--stage", "reward")
    assert done.returncode == 0, done.stderr
    record = read_result(tmp_path / "reward.json")
    assert record.method == name and record.stage == "reward" and record.curve == ()
    assert record.embodiment == "longstick" and record.dataset("train") and record.dataset("test_demos")
    assert record.labels and all(lb.params.get("held_out", "longstick") == "longstick" for lb in record.labels)
    assert record.reward.learning_images > 0 and record.reward_metrics.n_episodes == 400
    # The artefact rescored in this process (no method code) gives the stored tau.
    reward = load_reward(tmp_path / "reward.onnx")
    again = reward_metrics(reward, data.test_demos("longstick", progress=False))
    assert again.kendall_tau == pytest.approx(record.reward_metrics.kendall_tau, abs=1e-9)
    assert reward.sha256 == record.reward.artefact_sha256 and reward.frame_size == record.reward.frame_size

    done = _run(script, *common, "--stage", "rl")
    assert done.returncode == 0, done.stderr
    result = read_result(tmp_path / "result.json")
    assert result.stage == "rl" and result.reward == record.reward and [p.step for p in result.curve] == [0, 50, 100]
    assert result.reward_metrics == record.reward_metrics and result.labels == record.labels


def test_the_rl_stage_needs_a_learned_reward(tmp_path):
    done = _run("xrlhf.py", *TINY_SAC, "--stage", "rl", "--out-dir", str(tmp_path))
    assert done.returncode != 0 and "holds no learned reward" in done.stderr and "Traceback" not in done.stderr


def test_results_record_the_methods_own_arguments(built, tmp_path):
    done = _run("xrlhf.py", *TINY_SAC, "--iterations", "2", "--n-pairs", "20", "--stage", "reward",
                "--out-dir", str(tmp_path))  # fmt: skip
    assert done.returncode == 0, done.stderr
    doc = json.loads((tmp_path / "reward.json").read_text())
    assert doc["method_args"]["n_pairs"] == 20 and doc["method_args"]["iterations"] == 2
    assert doc["labels"][0]["count"] == 20 and np.isfinite(doc["reward"]["learning_wall_time_s"])

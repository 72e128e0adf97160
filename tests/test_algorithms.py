"""Subprocess smoke runs of every ``algorithms/*.py`` with a tiny budget."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from mqme_bench.results import read_result

ALGORITHMS = Path(__file__).resolve().parent.parent / "algorithms"
TINY_BUDGET = [
    "--embodiment", "longstick",
    "--total-steps", "100",
    "--learning-starts", "50",
    "--batch-size", "16",
    "--hidden-sizes", "16", "16",
    "--eval-every", "50",
    "--eval-episodes", "2",
    "--checkpoint-every", "50",
    "--torch-threads", "1",
    "--no-progress",
]  # fmt: skip


def _run(script: str, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, str(ALGORITHMS / script), *args], capture_output=True, text=True, timeout=300, check=False
    )


def test_gt_sac_trains_with_a_tiny_budget_and_writes_its_result(tmp_path):
    done = _run("gt_sac.py", *TINY_BUDGET, "--seed", "1", "--out-dir", str(tmp_path))
    assert done.returncode == 0, done.stderr
    result = read_result(tmp_path / "result.json")
    assert result.method == "gt_sac" and result.seed == 1 and result.reward_kind == "ground_truth"
    assert result.config["name"] == "quick-custom" and [p.step for p in result.curve] == [0, 50, 100]
    assert "eval_score" in done.stdout


def test_gt_sac_documents_its_arguments():
    done = _run("gt_sac.py", "--help")
    assert done.returncode == 0 and "the held-out embodiment the policy is trained on" in done.stdout


def test_random_policy_writes_the_reference_result(tmp_path):
    done = _run("random_policy.py", "--embodiment", "longstick", "--out-dir", str(tmp_path))
    assert done.returncode == 0, done.stderr
    result = read_result(tmp_path / "result.json")
    assert result.method == "random" and result.reward_kind == "none" and len(result.curve) == 1

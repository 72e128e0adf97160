"""Every ``algorithms/*.py`` with a tiny budget: the reward stage, then SAC with the saved reward.

The method tests are parametrised over the benchmark's own registry (``grid.learned_methods``,
the shipped methods plus every method file of one's own in ``algorithms/``, and the null rows), so
a new ``algorithms/<name>.py`` is tested without being listed here. They run each file as its
``__main__`` in this process (``conftest.run_script``: the same arguments, the same code path, no
fresh interpreter); one file is run as a subprocess, from the command line a user types.
"""

from __future__ import annotations

import subprocess
import sys
from dataclasses import fields

import numpy as np
import pytest
from conftest import ALGORITHMS, run_script

from mqme_bench import data, grid
from mqme_bench.method import SMOKE_METHOD_ARGS
from mqme_bench.metrics import reward_metrics
from mqme_bench.protocol import ProtocolConfig
from mqme_bench.results import read_result
from mqme_bench.rewards import load_reward

ROOT = ALGORITHMS.parent
SMOKE_RUN = ("--config", "smoke", "--embodiment", "longstick", "--torch-threads", "1", "--no-progress")
"""A seed of ``--config smoke`` (``protocol.SMOKE`` and ``method.SMOKE_METHOD_ARGS``) on held-out LongStick."""
METHODS = [*grid.learned_methods(ROOT), *grid.NULL_ROWS]
"""Every method that makes a reward: the shipped ones, one's own in ``algorithms/``, the null rows."""
BRANCHES = {"xprefs": ("--goal", "goalset")}
"""Flags that take a method down the branch the grid does not run (xprefs' goal from G*, not the origin)."""


@pytest.fixture(scope="session")
def built() -> None:
    """Both datasets, built once (a lock file keeps parallel workers from building twice)."""
    data.load_or_build(data.MQME_DATASET, split="test", embodiments=["longstick"], progress=False)
    data.load_or_build(data.EXPERT_DATASET, split="test", embodiments=["longstick"], progress=False)


def test_gt_sac_runs_as_a_script_with_a_tiny_budget_and_writes_its_result(tmp_path):
    done = subprocess.run(
        [sys.executable, str(ALGORITHMS / "gt_sac.py"), *SMOKE_RUN, "--seed", "1", "--out-dir", str(tmp_path)],
        capture_output=True, text=True, timeout=600, check=False,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    result = read_result(tmp_path / "result.json")
    assert result.method == "gt_sac" and result.seed == 1 and result.reward.kind == "ground_truth"
    assert result.config["name"] == "smoke" and [p.step for p in result.curve] == [0, 50, 100]
    assert result.method_file is not None and result.method_file.path.endswith("gt_sac.py")
    assert "eval_score" in done.stdout


def test_every_protocol_field_is_a_flag_with_its_docstring(capsys):
    run_script(ALGORITHMS / "gt_sac.py", "--help")
    shown = capsys.readouterr().out
    assert "the held-out embodiment" in shown
    for f in fields(ProtocolConfig):
        flag = f"--protocol.{f.name.replace('_', '-')}"
        assert (flag in shown) == (f.name != "name"), flag
    assert "Adam learning rate of the actor" in shown


def test_paper_preset_shows_the_paper_defaults_for_the_embodiment(capsys):
    run_script(ALGORITHMS / "gt_sac.py", "--config", "paper", "--embodiment", "longstick", "--help")
    flat = " ".join(capsys.readouterr().out.split())
    assert "(default: 75000)" in flat and "(default: 1024 1024)" in flat


def test_a_config_the_protocol_refuses_exits_with_the_flag_to_change(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_:
        run_script(ALGORITHMS / "gt_sac.py", "--protocol.eval-every", "300", "--out-dir", str(tmp_path))
    err = capsys.readouterr().err
    assert exit_.value.code != 0 and "Traceback" not in err
    flat = " ".join(err.replace("│", " ").split())
    assert "Error parsing protocol: total_steps (50000) must be a multiple of eval_every (300)" in flat


def test_random_policy_writes_the_reference_result(tmp_path):
    run_script(ALGORITHMS / "random_policy.py", "--embodiment", "longstick", "--out-dir", str(tmp_path))
    result = read_result(tmp_path / "result.json")
    assert result.method == "random" and result.reward.kind == "none" and len(result.curve) == 1


def test_the_rl_stage_needs_a_learned_reward(tmp_path):
    with pytest.raises(SystemExit, match="holds no learned reward"):
        run_script(ALGORITHMS / "xrlhf.py", *SMOKE_RUN, "--stage", "rl", "--out-dir", str(tmp_path))


def test_every_method_file_is_tested_here():
    """Every file in ``algorithms/`` is one of the methods below or a reference row (ground truth, random)."""
    files = {grid.method_spec(m).file for m in METHODS}
    references = {spec.file for spec in grid.METHODS.values() if spec.reward != "learned"}
    assert {p.name for p in ALGORITHMS.glob("*.py")} == files | references


@pytest.mark.slow
@pytest.mark.parametrize("name", METHODS)
def test_each_method_learns_a_portable_reward_then_trains_sac_with_it(name, built, tmp_path):
    spec = grid.method_spec(name)
    common = [*spec.args, *BRANCHES.get(name, ()), *SMOKE_RUN, "--out-dir", str(tmp_path)]
    run_script(ALGORITHMS / spec.file, *common, "--stage", "reward")
    record = read_result(tmp_path / "reward.json")
    assert record.method == name and record.stage == "reward" and record.curve == ()
    assert record.embodiment == "longstick" and record.dataset("train") and record.dataset("test_demos")
    assert record.labels and all(lb.params.get("held_out", "longstick") == "longstick" for lb in record.labels)
    assert record.reward.learning_images > 0 and record.reward_metrics.n_episodes == 400
    assert np.isfinite(record.reward.learning_wall_time_s)
    # The method's own arguments are recorded: --config smoke's budget, unless a flag of the method's spec beats it.
    given = {flag.removeprefix("--").replace("-", "_") for flag in spec.args if flag.startswith("--")}
    for key, value in SMOKE_METHOD_ARGS.items():
        if key in record.method_args and key not in given:
            assert record.method_args[key] == value, key
    if "n_pairs" in record.method_args:
        assert record.labels[0].count == record.method_args["n_pairs"]
    # The saved artefact rescored with no method code gives the stored tau.
    reward = load_reward(tmp_path / "reward.onnx")
    again = reward_metrics(reward, data.test_demos("longstick", progress=False))
    assert again.kendall_tau == pytest.approx(record.reward_metrics.kendall_tau, abs=1e-9)
    assert reward.sha256 == record.reward.artefact_sha256 and reward.frame_size == record.reward.frame_size

    run_script(ALGORITHMS / spec.file, *common, "--stage", "rl")
    result = read_result(tmp_path / "result.json")
    assert result.stage == "rl" and result.reward == record.reward and [p.step for p in result.curve] == [0, 50, 100]
    assert result.reward_metrics == record.reward_metrics and result.labels == record.labels
    assert result.config["name"] == "smoke"

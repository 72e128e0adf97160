"""The shaped oracle: SAC trained on the environment's dense shaping, evaluated on the sparse ground truth."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import ALGORITHMS, run_script

from mqme_bench import protocol
from mqme_bench.results import read_result

TINY = protocol.SMOKE


def rewards_of(dense: bool) -> np.ndarray:
    venv = protocol.make_training_env("mediumstick", TINY, seed=0, dense_reward=dense)
    venv.reset()
    rng = np.random.default_rng(0)
    out = [venv.step(rng.uniform(-1, 1, (venv.num_envs, 2)).astype(np.float32))[1] for _ in range(30)]
    venv.close()
    return np.concatenate(out)


def test_the_training_env_rewards_the_dense_shaping_only_when_asked():
    sparse, dense = rewards_of(False), rewards_of(True)
    assert set(np.unique(sparse)) <= {0.0, 1 / 3, 2 / 3, 1.0}
    assert not set(np.unique(dense)) & {0.0, 1 / 3, 2 / 3, 1.0}  # shaped: minus the blocks' distances to the goal


def test_a_learned_reward_cannot_be_dense(tmp_path):
    with pytest.raises(ValueError, match="takes no learned reward"):
        protocol.make_training_env("mediumstick", TINY, 0, reward=lambda f: np.zeros(len(f)), frame_size=16,
                                   dense_reward=True)  # fmt: skip


def test_gt_dense_sac_runs_as_a_ground_truth_row_scored_on_the_sparse_ground_truth(tmp_path):
    run_script(ALGORITHMS / "gt_dense_sac.py", "--config", "smoke", "--embodiment", "longstick", "--seed", "2",
               "--out-dir", str(tmp_path), "--no-progress", "--torch-threads", "1")  # fmt: skip
    result = read_result(tmp_path / "result.json")
    assert result.method == "gt_dense_sac" and result.reward.kind == "ground_truth" and result.config["name"] == "smoke"
    assert all(0.0 <= p.eval_score <= 1.0 and p.eval_score * 3 == round(p.eval_score * 3) for p in result.curve)

"""The grid's cost: the wall times the committed files record, summed, and what is left costed at the same rates."""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

import pytest
from conftest import load_module

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def cost():
    return load_module(ROOT / "scripts" / "grid_cost.py", "grid_cost")


def test_sac_time_is_summed_the_random_policy_aside_and_what_is_left_costed_at_the_mean(cost, tmp_path):
    with (tmp_path / "scores.csv").open("w", newline="") as f:
        writer = csv.DictWriter(f, ["method", "config", "rl_wall_time_s"])
        writer.writeheader()
        writer.writerows([{"method": "gt_sac", "config": "quick", "rl_wall_time_s": s} for s in (1200, 2400)])
        writer.writerow({"method": "random", "config": "quick", "rl_wall_time_s": 6})
        writer.writerow({"method": "gt_sac", "config": "paper", "rl_wall_time_s": 99999})  # another config
    text = cost.paragraph(tmp_path)
    assert text.startswith("The committed runs took 1.0 core-hours of SAC (2 runs, 30.0 min each on average) and "
                           "0.0 core-hours of reward learning (0 reward stages, 0.0 min each)")  # fmt: skip
    left = cost.GRID["rl"] - 3  # at 30 min each, two at a time
    assert f"still needs {left} SAC runs and {cost.GRID['reward']} reward stages: about {left / 4:.1f} more" in text


def test_a_grid_one_run_short_says_so_in_the_singular_and_a_full_one_says_it_is_complete(cost, tmp_path, monkeypatch):
    monkeypatch.setattr(cost, "GRID", {"rl": 3, "reward": 0})
    with (tmp_path / "scores.csv").open("w", newline="") as f:
        writer = csv.DictWriter(f, ["method", "config", "rl_wall_time_s"])
        writer.writeheader()
        writer.writerows([{"method": "gt_sac", "config": "quick", "rl_wall_time_s": 600}] * 2)
    assert "still needs 1 SAC run and 0 reward stages: about 0.1 more hours" in cost.paragraph(tmp_path)
    monkeypatch.setattr(cost, "GRID", {"rl": 2, "reward": 0})
    text = cost.paragraph(tmp_path)
    assert "still needs" not in text
    assert text.endswith(" The all-embodiment grid is complete: its 2 runs (the random policy's among them) and "
                         "0 reward stages are committed.\n")  # fmt: skip


def test_the_grid_counts_every_row_of_every_held_out_embodiment_and_the_mediumstick_rows(cost):
    assert cost.GRID["rl"] == (10 * 4 + 3) * 5
    assert cost.GRID["reward"] == (12 * 4 * 5 - 2 * 4) + 5 * 5 + 13 * 5  # two nulls run once on mediumstick


def test_reward_stages_are_counted_in_every_folder_the_label_studys_too(cost, tmp_path):
    board = ROOT / "leaderboard"
    cells = ["results/xirl/gripper/quick/seed0", "ablation/consistency-0.1/mediumstick/quick/seed0",
             "label-study/budget/xrlhf/n250/seed0"]  # fmt: skip
    for cell in cells:
        (tmp_path / cell).mkdir(parents=True)
        shutil.copy(board / cell / "reward.json", tmp_path / cell / "reward.json")
    (tmp_path / "scores.csv").write_text("method,config,rl_wall_time_s\n")
    seconds = [json.loads((board / c / "reward.json").read_text())["reward"]["learning_wall_time_s"] for c in cells]
    assert f"of reward learning (3 reward stages, {sum(seconds) / 180:.1f} min each)" in cost.paragraph(tmp_path)

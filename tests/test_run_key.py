"""One key names a run's folder in all three trees: the run folders, the submissions and the reward grid."""

from __future__ import annotations

from pathlib import Path

from mqme_bench import grid, method
from mqme_bench.run_key import RunKey

KEY = RunKey("xrlhf", "mediumstick", "quick", 3)


def test_the_three_layouts_of_one_run():
    assert KEY.run_dir() == Path("runs/xrlhf__mediumstick__quick__seed3")
    assert KEY.submission_dir("subs") == Path("subs/xrlhf__mediumstick__quick/seed3")
    assert KEY.results_dir("grid") == Path("grid/xrlhf/mediumstick/quick/seed3")


def test_the_grid_and_the_method_files_name_a_run_by_the_same_key():
    cell = grid.Cell("xrlhf", "mediumstick", 3, "quick", ("--protocol.total-steps", "100"))
    assert cell.key == RunKey("xrlhf", "mediumstick", "quick-custom", 3)
    run = method.RunArgs(embodiment="mediumstick", seed=3, config="quick")
    assert method.reward_dir(run, "xrlhf") == KEY.run_dir()

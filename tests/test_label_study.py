"""The label-budget and teacher studies: every cell, the grid's own where they are the same, the teacher recorded."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
from conftest import load_module, run_script

from mqme_bench.results import read_result

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def study():
    return load_module(ROOT / "scripts" / "label_study.py", "label_study")


def test_the_studies_cover_every_setting_and_seed_seed_major(study):
    budget = study.cells("budget")
    assert len(budget) == 2 * 5 * 5 and budget[0][2] == 0 and budget[-1][2] == 4
    assert {s for _, s, _ in budget} == {"n250", "n500", "n1000", "n2500", "n5000"}
    teacher = study.cells("teacher")
    assert {m for m, _, _ in teacher} == {"xrlhf"} and len(teacher) == len(study.TEACHERS) * 5


def test_the_default_cells_are_the_reward_grids_own(study):
    assert study.grid_cell("xprefs", "n5000", 3) == ROOT / "leaderboard/results/xprefs/mediumstick/quick/seed3"
    assert study.grid_cell("xrlhf", "oracle", 0) == ROOT / "leaderboard/results/xrlhf/mediumstick/quick/seed0"
    assert study.grid_cell("xrlhf", "n250", 0) is None and study.grid_cell("xrlhf", "mistake-0.1", 0) is None


@pytest.mark.slow
def test_the_committed_figures_are_what_plot_draws_from_the_committed_cells(study, tmp_path):
    committed = ROOT / "leaderboard" / "label-study"
    drawn = study.plot(committed, tmp_path)
    assert [p.name for p in drawn] == ["budget.png", "teacher.png"]
    for path in drawn:
        assert path.read_bytes() == (committed / path.name).read_bytes(), (
            f"leaderboard/label-study/{path.name}: rerun python scripts/label_study.py --plot"
        )


def test_the_table_lists_every_setting_with_the_seeds_in(study, tmp_path):
    text = study.table(tmp_path)  # no cells of its own: only the reward-quality grid's 5,000-pair oracle cells
    rows = [line.split(" | ") for line in text.splitlines()[2:]]
    assert len(rows) == len(study.BUDGETS) * len(study.BUDGET_METHODS) + len(study.TEACHERS)
    assert rows[0][:3] == ["| budget", "xrlhf", "250 pairs"] and rows[0][-1] == "0 |"
    five_thousand = [r for r in rows if r[2] in ("5,000 pairs", "oracle")]
    assert len(five_thousand) == 3 and all(r[-1] == "5 |" for r in five_thousand)


@pytest.mark.slow
def test_a_teacher_cell_runs_xrlhf_unchanged_with_the_teacher_in_its_labels(study, tmp_path, monkeypatch):
    out = tmp_path / "cell"
    python, script, *command = study.argv("xrlhf", "myopic-0.9", 0, out)
    assert python == sys.executable
    command[command.index("mediumstick")] = "longstick"  # scored on LongStick's 50-step test demos: quicker
    monkeypatch.chdir(ROOT)
    run_script(Path(script), *command, "--iterations", "2")  # the cell's process, run in this one
    result = read_result(out / "reward.json")
    assert result.method == "xrlhf" and result.method_file.path == "algorithms/xrlhf.py"
    assert result.labels[0].params["teacher"]["gamma"] == 0.9 and result.labels[0].count == 5000

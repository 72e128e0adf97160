"""xrlhf_robust's targets: each judged only with all its seeds in, the RL ones from ``scores.csv``."""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

import pytest
from conftest import load_module

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def targets():
    return load_module(ROOT / "scripts" / "robust_targets.py", "robust_targets")


def write_scores(path: Path, runs: dict[tuple[str, str], list[tuple[float, float]]]) -> Path:
    """A ``scores.csv`` with the columns the targets read: (method, embodiment) -> [(final, efficiency)] per seed."""
    with path.open("w", newline="") as f:
        writer = csv.DictWriter(f, ["method", "config", "embodiment", "seed", "normalised_final",
                                    "normalised_efficiency"])  # fmt: skip
        writer.writeheader()
        for (method, emb), seeds in runs.items():
            for seed, (final, eff) in enumerate(seeds):
                writer.writerow({"method": method, "config": "quick", "embodiment": emb, "seed": seed,
                                 "normalised_final": final, "normalised_efficiency": eff})  # fmt: skip
    return path


def rows_of(text: str, column: int = 0) -> dict[str, list[str]]:
    """target -> [measured, met] of the file's defaults (``column`` 0) or of its ablation (1)."""
    lines = [line.strip("|").split(" | ") for line in text.splitlines()[2:]]
    return {cells[0].strip(): [c.strip() for c in cells[1 + 2 * column : 3 + 2 * column]] for cells in lines}


def test_rl_targets_wait_for_five_seeds_then_need_the_mean_and_the_interval(targets, tmp_path):
    few = write_scores(tmp_path / "few.csv", {("xrlhf_robust", "mediumstick"): [(140.0, 210.0)] * 2})
    got = rows_of(targets.table(tmp_path / "results", few, tmp_path / "ablation"))
    rl = got["RL: normalised final score >= 130, the 95 % interval's lower end above 100"]
    assert rl == ["140.0 [140.0, 140.0] (2 seeds)", "not yet (2 of 5 seeds)"]
    assert got["Kendall's tau on the clean test demos >= 0.93"] == ["–", "not yet (0 of 5 seeds)"]

    wide = [(300.0, 210.0), (40.0, 220.0), (60.0, 230.0), (150.0, 200.0), (110.0, 190.0)]  # mean 132, wide interval
    scores = write_scores(tmp_path / "wide.csv", {("xrlhf_robust", "mediumstick"): wide})
    got = rows_of(targets.table(tmp_path / "results", scores, tmp_path / "ablation"))
    measured, met = got["RL: normalised final score >= 130, the 95 % interval's lower end above 100"]
    assert measured.startswith("132.0 [") and met == "no"  # the mean is there, the interval's lower end is not
    assert got["RL: normalised sample efficiency >= 200"] == ["210.0 ± 15.8 (5 seeds)", "yes"]


def test_the_aggregate_ranks_only_methods_with_every_run(targets, tmp_path):
    embodiments = ("gripper", "shortstick", "mediumstick", "longstick")
    scores = {"xrlhf_robust": 120.0, "xirl": 110.0}
    runs = {(m, e): [(score, 100.0)] * 5 for m, score in scores.items() for e in embodiments}
    runs["better_but_partial", "gripper"] = [(500.0, 100.0)] * 5
    got = rows_of(targets.table(tmp_path / "results", write_scores(tmp_path / "s.csv", runs), tmp_path / "ablation"))
    assert got["ranks first by IQM over all four held-out embodiments"] == ["rank 1 of 2, IQM 120.0", "yes"]
    del runs["xrlhf_robust", "longstick"]
    got = rows_of(targets.table(tmp_path / "results", write_scores(tmp_path / "s.csv", runs), tmp_path / "ablation"))
    aggregate = got["ranks first by IQM over all four held-out embodiments"]
    assert aggregate == ["15 of 20 runs in", "not yet (15 of 20 runs)"]


def test_the_ablation_column_reads_its_own_rl_row_and_has_no_aggregate(targets, tmp_path):
    runs = {("xrlhf_robust", "mediumstick"): [(100.0, 150.0)] * 5,
            ("xrlhf_robust_no_restyle", "mediumstick"): [(131.0, 150.0)] * 5}  # fmt: skip
    text = targets.table(tmp_path / "results", write_scores(tmp_path / "s.csv", runs), tmp_path / "ablation")
    defaults, ablation = rows_of(text, 0), rows_of(text, 1)
    rl = "RL: normalised final score >= 130, the 95 % interval's lower end above 100"
    assert defaults[rl] == ["100.0 [100.0, 100.0] (5 seeds)", "no"]
    assert ablation[rl] == ["131.0 [131.0, 131.0] (5 seeds)", "yes"]
    assert ablation["ranks first by IQM over all four held-out embodiments"] == ["MediumStick only", "–"]
    assert ablation["recoloured tau >= 0.85"] == ["–", "not yet (0 of 5 seeds)"]  # no ablation cells here


def test_reward_time_is_judged_on_the_fastest_mediumstick_seed_with_the_other_held_out_cells_beside_it(
    targets, tmp_path
):
    committed = ROOT / "leaderboard" / "results" / "xrlhf_robust"
    shutil.copytree(committed, tmp_path / "results" / "xrlhf_robust")

    def minutes_of(emb: str) -> list[float]:
        cells = [committed / emb / "quick" / f"seed{k}" / "reward.json" for k in range(5)]
        return [json.loads(cell.read_text())["reward"]["learning_wall_time_s"] / 60 for cell in cells]

    minutes = {emb: minutes_of(emb) for emb in ("gripper", "shortstick", "mediumstick", "longstick")}
    target = "reward learning <= 5 min per seed (the fastest seed)"
    scores = write_scores(tmp_path / "s.csv", {})
    measured, met = rows_of(targets.table(tmp_path / "results", scores, tmp_path / "ablation"))[target]
    others = [m for emb in ("gripper", "shortstick", "longstick") for m in minutes[emb]]
    assert measured.startswith(f"fastest {min(minutes['mediumstick']):.1f} min, ")
    assert measured.endswith(f"holding out the other embodiments {min(others):.1f}-{max(others):.1f} min (15 seeds)")
    assert met == ("yes" if min(minutes["mediumstick"]) <= 5.0 else "no")  # the verdict reads MediumStick alone

    shutil.rmtree(tmp_path / "results" / "xrlhf_robust" / "mediumstick")
    measured, met = rows_of(targets.table(tmp_path / "results", scores, tmp_path / "ablation"))[target]
    assert measured.startswith("–; holding out the other embodiments") and met == "not yet"

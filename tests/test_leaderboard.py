"""The leaderboard: validation refuses every malformed or inconsistent submission, statistics, a deterministic build."""

from __future__ import annotations

import itertools
import json
import os
import pickle
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from conftest import edit, set_scores

from mqme_bench.leaderboard import build, stats
from mqme_bench.leaderboard.schema import schema_files
from mqme_bench.leaderboard.submission import SubmissionError, discover, pack, validate
from mqme_bench.metrics import normalized_score

ROOT = Path(__file__).resolve().parent.parent
HELD_OUT = "longstick"  # the tiny_board fixture's (conftest.py)


def folder(board: Path, method: str) -> Path:
    return board / f"{method}__{HELD_OUT}__quick-custom"


def copy(board: Path, method: str, tmp_path: Path) -> Path:
    out = tmp_path / folder(board, method).name
    shutil.copytree(folder(board, method), out)
    return out


# ---- validation --------------------------------------------------------------------------------


def test_every_sweep_made_submission_is_valid_and_its_metrics_rescore(tiny_board):
    for method in ("random", "gt_sac", "xrlhf"):
        sub = validate(folder(tiny_board, method), rescore=True)
        assert sub.method == method and sorted(sub.results) == [0, 1, 2, 3, 4]
    assert sub.first.reward.kind == "learned" and sub.manifest.method_file["path"] == "algorithms/xrlhf.py"


def _final_off_the_curve(sub: Path) -> None:
    edit(sub / "seed0/result.json", lambda d: d["final"].update(eval_score=0.99))


def _metrics_that_the_artefact_does_not_give(sub: Path) -> None:
    edit(sub / "seed1/result.json", lambda d: d["reward_metrics"].update(kendall_tau=0.5))


def _duplicate_seed(sub: Path) -> None:
    shutil.copyfile(sub / "seed0/result.json", sub / "seed1/result.json")


def _four_seeds(sub: Path) -> None:
    shutil.rmtree(sub / "seed4")


def _mixed_configs(sub: Path) -> None:
    edit(sub / "seed2/result.json", lambda d: d["config"].update(eval_episodes=3))


def _mixed_dataset_versions(sub: Path) -> None:
    edit(sub / "seed3/result.json", lambda d: d["datasets"][0].update(id="mqme-sweep-v1", version=1))


def _held_out_label(sub: Path) -> None:
    edit(sub / "seed0/result.json", lambda d: d["labels"][0]["params"]["embodiments"].append(HELD_OUT))


def _fifty_megabytes(sub: Path) -> None:
    text = (sub / "seed0/result.json").read_text()
    (sub / "seed0/result.json").write_text(text + " " * 50 * 2**20)


def _pickle_renamed_json(sub: Path) -> None:
    (sub / "seed0/result.json").write_bytes(pickle.dumps({"schema_version": 2}))


def _symlink_out_of_the_folder(sub: Path) -> None:
    outside = sub.parent / "elsewhere.onnx"
    shutil.copyfile(sub / "seed0/reward.onnx", outside)
    (sub / "seed0/reward.onnx").unlink()
    (sub / "seed0/reward.onnx").symlink_to(outside)


def _another_seeds_artefact(sub: Path) -> None:
    shutil.copyfile(sub / "seed1/reward.onnx", sub / "seed0/reward.onnx")


def _truncated_curve(sub: Path) -> None:
    def drop(d: dict) -> None:
        d["curve"] = d["curve"][:-1]
        d["final"] = d["curve"][-1]

    edit(sub / "seed0/result.json", drop)


def _manifest_of_another_file(sub: Path) -> None:
    edit(sub / "manifest.json", lambda d: d["method_file"].update(sha256="0" * 64))


def _no_manifest(sub: Path) -> None:
    (sub / "manifest.json").unlink()


@pytest.mark.parametrize(
    ("tamper", "message"),
    [
        (_final_off_the_curve, "final: must be the last curve point"),
        (_metrics_that_the_artefact_does_not_give, "seed1/result.json: reward_metrics disagree with the artefact"),
        (_duplicate_seed, "seed 0 is already in seed0"),
        (_four_seeds, "holds 4 distinct seeds in 4 seed folders; a submission has 5"),
        (_mixed_configs, "mixes 2 protocol configs"),
        (_mixed_dataset_versions, "mixes 2 sets of dataset versions"),
        (_held_out_label, f"used the held-out embodiment {HELD_OUT}"),
        (_fifty_megabytes, "seed0/result.json: 52,"),
        (_pickle_renamed_json, "seed0/result.json: "),
        (_symlink_out_of_the_folder, "seed0/reward.onnx: is a symbolic link"),
        (_another_seeds_artefact, "seed0/reward.onnx: sha256"),
        (_truncated_curve, "the config asks for [0, 50, 100]"),
        (_manifest_of_another_file, "not the manifest's 000000000000"),
        (_no_manifest, "manifest.json: missing"),
    ],
)
def test_a_tampered_submission_is_refused_naming_the_file_and_the_problem(tiny_board, tmp_path, tamper, message):
    sub = copy(tiny_board, "xrlhf", tmp_path)
    tamper(sub)
    with pytest.raises(SubmissionError) as info:
        validate(sub, rescore=True)
    assert message in str(info.value), str(info.value)


def test_a_pickle_in_a_submission_is_never_unpickled(tiny_board, tmp_path):
    sub = copy(tiny_board, "gt_sac", tmp_path)
    marker = tmp_path / "executed"

    class Boom:
        def __reduce__(self):
            return (os.system, (f"touch {marker}",))

    (sub / "seed0/result.json").write_bytes(pickle.dumps(Boom()))
    with pytest.raises(SubmissionError, match=r"seed0/result\.json"):
        validate(sub)
    assert not marker.exists()


def test_submit_packs_a_valid_folder_deterministically_and_refuses_an_invalid_one(tiny_board, tmp_path):
    sub = copy(tiny_board, "gt_sac", tmp_path)
    first = pack(sub, tmp_path / "a.tar.gz").read_bytes()
    assert pack(sub, tmp_path / "b.tar.gz").read_bytes() == first
    _four_seeds(sub)
    with pytest.raises(SubmissionError):
        pack(sub, tmp_path / "c.tar.gz")
    assert not (tmp_path / "c.tar.gz").exists()


def test_the_cli_prints_one_line_per_problem(tiny_board, tmp_path):
    sub = copy(tiny_board, "gt_sac", tmp_path)
    _four_seeds(sub)
    done = subprocess.run(["mqme-bench", "leaderboard", "validate", str(sub)], capture_output=True, text=True)
    assert done.returncode == 2 and "holds 4 distinct seeds" in done.stderr and "Traceback" not in done.stderr


# ---- statistics --------------------------------------------------------------------------------


def test_the_statistics_match_a_hand_computed_example():
    x = [0.1, 0.2, 0.3, 0.4, 1.0]
    mean, se = stats.mean_se(x)
    assert mean == pytest.approx(0.4) and se == pytest.approx(np.sqrt(0.5 / 4) / np.sqrt(5))  # squares sum to 0.5
    assert stats.iqm(x) == pytest.approx(0.3)  # 25 % of 5 runs trimmed from each end: (0.2 + 0.3 + 0.4) / 3
    assert stats.probability_of_improvement([1, 2, 3], [2, 2, 2]) == pytest.approx(0.5)  # 0 + 1/2 + 1, over 3
    assert stats.probability_of_improvement([3, 4], [1, 2]) == 1.0
    assert normalized_score(0.3, random_score=0.1, oracle_score=0.5) == pytest.approx(50.0)
    assert stats.bootstrap_ci([0.7] * 5) == pytest.approx((0.7, 0.7))


def test_the_bootstrap_resamples_runs_within_each_task_from_a_fixed_seed():
    scores = np.array([[0.1, 0.5], [0.2, 0.6], [0.3, 0.7], [0.4, 0.8], [0.9, 0.2]])  # 5 runs x 2 tasks
    rng = np.random.default_rng(stats.BOOTSTRAP_SEED)
    index = rng.integers(0, 5, size=(200, 5, 2))
    by_hand = [stats.iqm(np.stack([scores[index[r, :, t], t] for t in range(2)], axis=1)) for r in range(200)]
    want = tuple(np.quantile(by_hand, [0.025, 0.975]))
    assert stats.bootstrap_ci(scores, reps=200) == pytest.approx(want)
    assert stats.bootstrap_ci(scores, stats.iqm) == stats.bootstrap_ci(scores, lambda s: stats.iqm(s))


# ---- the build ---------------------------------------------------------------------------------


def test_the_build_is_deterministic_and_normalises_against_its_own_reference_rows(tiny_board, tmp_path):
    a = build.build(tiny_board, tmp_path / "a")
    b = build.build(tiny_board, tmp_path / "b")
    assert [p.relative_to(tmp_path / "a") for p in a] == [p.relative_to(tmp_path / "b") for p in b]
    assert all(x.read_bytes() == y.read_bytes() for x, y in zip(a, b))
    rows = _table(tmp_path / "a" / "README.md")
    assert rows["xrlhf"]["labels"] == "20 preferences" and rows["gt_sac"]["labels"] == "none"
    assert rows["xrlhf"]["held-out"] == HELD_OUT and rows["xrlhf"]["config"] == "quick-custom"
    assert rows["xrlhf"]["datasets"] == "mqme-sweep-v0" and rows["random"]["datasets"] == "–"
    csv_rows = (tmp_path / "a" / "scores.csv").read_text().splitlines()
    assert len(csv_rows) == 1 + 15
    assert {p.name for p in (tmp_path / "a" / "plots").iterdir()} == {
        f"quick-custom__{HELD_OUT}__{k}.png" for k in build.PLOT_KINDS
    }


def _table(readme: Path) -> dict[str, dict[str, str]]:
    """The first table of a built README: method -> column header -> cell."""
    text = readme.read_text().splitlines()
    start = next(i for i, line in enumerate(text) if line.startswith("| "))
    lines = [line for line in itertools.takewhile(lambda x: x.startswith("|"), text[start:]) if line.startswith("| ")]
    headers = [c.strip() for c in lines[0].strip("|").split("|")]
    rows = [[c.strip() for c in line.strip("|").split("|")] for line in lines[1:]]
    return {r[0]: dict(zip(headers, r)) for r in rows}


def test_scores_are_normalised_against_the_groups_random_and_ground_truth_rows(tiny_board, tmp_path):
    board = tmp_path / "submissions"
    shutil.copytree(tiny_board, board)
    set_scores(board / f"random__{HELD_OUT}__quick-custom", [0.0, 0.0, 0.1, 0.0, 0.0])  # mean 0.02
    set_scores(board / f"gt_sac__{HELD_OUT}__quick-custom", [0.4, 0.5, 0.6, 0.5, 0.5])  # mean 0.5
    set_scores(board / f"xrlhf__{HELD_OUT}__quick-custom", [0.1, 0.2, 0.3, 0.4, 1.0])  # mean 0.4, IQM 0.3
    build.build(board, tmp_path / "out")
    rows = _table(tmp_path / "out" / "README.md")
    assert list(rows) == ["gt_sac", "xrlhf", "random"]  # ranked by mean final score
    assert rows["gt_sac"]["normalised"] == "100.0" and rows["random"]["normalised"] == "0.0"
    assert rows["xrlhf"]["normalised"] == f"{100 * (0.4 - 0.02) / (0.5 - 0.02):.1f}"
    assert rows["xrlhf"]["final eval_score (mean ± SE)"] == "0.400 ± 0.158"
    assert rows["xrlhf"]["IQM [95 % CI]"].startswith("0.300 [")
    # the reference scores: SE = sd (ddof 1) / sqrt(5) = 0.0447 / 2.236 and 0.0707 / 2.236
    readme = (tmp_path / "out" / "README.md").read_text()
    assert f"| quick-custom | {HELD_OUT} | 0.020 ± 0.020 | 0.500 ± 0.032 |" in readme.split("## Reference scores")[1]


def test_an_incomplete_submission_is_listed_with_its_seeds_so_far_not_ranked(tiny_board, tmp_path):
    board = tmp_path / "submissions"
    shutil.copytree(tiny_board, board)
    _four_seeds(board / f"xrlhf__{HELD_OUT}__quick-custom")
    build.build(board, tmp_path / "out")
    readme = (tmp_path / "out" / "README.md").read_text()
    assert "**Seeds so far**" in readme and "- `xrlhf`: seeds 0, 1, 2, 3 (4 of 5); final eval_score" in readme
    assert not any(line.startswith("| xrlhf ") for line in readme.splitlines())


def test_a_single_seed_so_far_is_shown_without_a_standard_error(tiny_board, tmp_path):
    board = tmp_path / "submissions"
    shutil.copytree(tiny_board, board)
    for k in (1, 2, 3, 4):
        shutil.rmtree(board / f"xrlhf__{HELD_OUT}__quick-custom" / f"seed{k}")
    build.build(board, tmp_path / "out")
    line = next(x for x in (tmp_path / "out" / "README.md").read_text().splitlines() if x.startswith("- `xrlhf`"))
    assert line.startswith("- `xrlhf`: seed 0 (1 of 5); final eval_score ") and "±" not in line
    assert "one seed: no standard error yet" in (tmp_path / "out" / "index.html").read_text()


def test_a_method_keeps_its_colour_in_every_group_as_rows_and_methods_are_added():
    references = build.method_colors(["gt_sac", "random"])  # a held-out embodiment with only its reference rows
    full = build.method_colors(["gt_sac", "random", "xirl", "my_method", "goal_classifier", "zzz_method"])
    assert references["gt_sac"] == full["gt_sac"] and full["random"] == (0.5, 0.5, 0.5, 1.0)
    assert build.method_colors(["xirl", "goal_classifier"]).items() <= full.items()
    assert len(set(full.values())) == len(full)  # distinct within a plot


def test_the_papers_held_out_embodiment_leads_the_committed_table():
    groups = build.group_rows(build.load_rows(ROOT / "leaderboard" / "submissions"))
    quick = [g.embodiment for g in groups if g.config == "quick"]
    assert quick[0] == build.FIRST_HELD_OUT == "mediumstick" and quick[1:] == sorted(quick[1:])


def test_the_committed_leaderboard_is_what_build_makes_from_the_committed_submissions():
    assert build.differences(ROOT / "leaderboard" / "submissions", ROOT / "leaderboard") == []


def test_every_committed_submission_validates():
    folders = discover(ROOT / "leaderboard" / "submissions")
    assert folders, "no committed submissions"
    for sub in folders:  # in full: each artefact rescored (about 3 s per seed)
        n = sum(1 for p in sub.iterdir() if p.is_dir())
        validate(sub, rescore=True, seeds=min(n, 5))


def test_the_committed_json_schemas_are_current_and_accept_committed_files():
    import jsonschema

    committed = ROOT / "leaderboard" / "schemas"
    files = schema_files()
    assert {p.name: p.read_text() for p in committed.iterdir()} == files
    result_schema = json.loads(files["result-v2.schema.json"])
    manifest_schema = json.loads(files["manifest-v1.schema.json"])
    jsonschema.Draft202012Validator.check_schema(result_schema)
    for sub in discover(ROOT / "leaderboard" / "submissions"):
        jsonschema.validate(json.loads((sub / "manifest.json").read_text()), manifest_schema)
        for result in sub.glob("seed*/result.json"):
            jsonschema.validate(json.loads(result.read_text()), result_schema)
    bad = json.loads(next((ROOT / "leaderboard" / "submissions").glob("*/seed0/result.json")).read_text())
    bad["seed"] = -1
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(bad, result_schema)
